"""``voldist compare A B --out MAP.vtu``: an injective map of A's volume onto B's, and the upper estimates of
K(A, B), C(A, B) (Eq. 18–19). ``voldist compare A B C ... --out-dir DIR``: every pair, the matrices of K and C.

Each shape is a tet mesh or a closed triangle surface (meshed as ``parametrize`` meshes it). The pair mode
writes MAP.vtu (the image of A's mesh as used) and MAP.source.vtu (that mesh); exit 0 only if the map is
injective, else 1. The many-shapes mode caches each shape's ball map in ``DIR/balls/``, each pair's report in
``DIR/pairs/`` (a repeated run resumes where it stopped; ``--shard I/N`` runs every N-th pair from the I-th),
and, once every pair is there, writes ``DIR/matrix.json`` (names, labels, K and C matrices, the ball maps' own
figures, the separation of the labels by the direct and the via-ball distances), ``DIR/K_max.csv``,
``DIR/C_mean.csv``, ``DIR/distances.png`` (log max K) and ``DIR/distances_C_mean.png`` (log C̄).
:func:`compare_shapes` is that mode as a function (the ``fig6_pairs`` experiment runs through it).
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

from .._errors import VoldistError
from ..optim import OptimizeOptions
from ..parametrization import PARAMETRIZE_OPTIMIZE, BetweenOptions, ParametrizeOptions
from ._cli_options import add_option_arguments, options_from_args
from ._volumes import load_volume, shape_names

#: The matrices of the many-shapes mode: (JSON key, what of a pair's report).
MATRICES = ("K_max", "K_mean", "C_max", "C_mean")


def _options(args):
    return (
        options_from_args(BetweenOptions, args),
        options_from_args(OptimizeOptions, args, base=PARAMETRIZE_OPTIMIZE),
        options_from_args(ParametrizeOptions, args),
    )


def _cmd_compare(args) -> int:
    if len(args.shapes) < 2:
        raise VoldistError(f"compare needs at least two shapes, got {len(args.shapes)}")
    if (args.out is None) == (args.out_dir is None):
        raise VoldistError("compare: give --out MAP.vtu (two shapes) or --out-dir DIR (any number of shapes)")
    if args.out is not None:
        if len(args.shapes) != 2:
            raise VoldistError(f"compare --out maps one pair: got {len(args.shapes)} shapes (use --out-dir)")
        return _compare_pair(args)
    return _compare_many(args)


def _compare_pair(args) -> int:
    from rich.console import Console

    from ..geometry import WRITE_EXTS, write_mesh
    from ..parametrization import map_between
    from ._paths import OutputSet
    from ._report import print_summary, write_json

    outs = OutputSet(inputs=args.shapes)
    out = outs.plan(args.out, "--out", exts=WRITE_EXTS)
    src_out = outs.plan(out.with_name(out.stem + ".source" + out.suffix), "source mesh (from --out)")
    if args.json:
        outs.plan(args.json, "--json")
    bopt, oopt, popt = _options(args)
    con = Console()
    log = (lambda s: None) if args.quiet else con.print
    (a, made_a), (b, made_b) = (load_volume(s, args.edge_length, log) for s in args.shapes)
    res = map_between(a, b, bopt, oopt, parametrize_options=popt, progress=log)
    print_summary(res.summary_start, title="composed start g2⁻¹∘R∘g1", console=con)
    print_summary(res.summary, title="map A → B", console=con)
    outs.stage(src_out, lambda tmp: write_mesh(tmp, res.mesh.points, res.mesh.tets))
    outs.stage(out, lambda tmp: write_mesh(tmp, res.points, res.mesh.tets))
    s = res.summary
    con.print(
        f"{'injective' if res.injective else 'NOT injective'}: {res.n_inverted} inverted tets, "
        f"{res.folded_boundary} folded boundary triangles; K(A,B) ≤ {s['K_max']:.4g} (K̄ {s['K_mean']:.4g}), "
        f"C(A,B) ≤ {s['C_max']:.4g} (C̄ {s['C_mean']:.4g}); via the balls K ≤ {res.via_ball['bound']:.4g}; "
        f"{res.seconds:.1f} s"
    )
    if args.json:
        report = res.as_dict() | {
            "sources": [str(p) for p in args.shapes],
            "source_meshes": [made_a, made_b],
            "source_out": str(src_out),
            "options": {"between": bopt.as_dict(), "optimize": oopt.as_dict(), "parametrize": popt.as_dict()},
        }
        outs.stage(args.json, lambda tmp: write_json(tmp, report))
    outs.commit()
    con.print(f"wrote {out} and its source mesh {src_out}" + (f" and {args.json}" if args.json else ""))
    return 0 if res.injective else 1


def pair_list(n: int, shard: tuple[int, int] | None = None) -> list[tuple[int, int]]:
    """The pairs i < j of ``n`` shapes, every N-th from the I-th for ``shard=(I, N)``.

    **Arguments:**

    - `n`: the number of shapes.
    - `shard`: `(I, N)` with 1 ≤ I ≤ N, to take only this shard's share (None: every pair).

    **Returns:** a list of `(i, j)` index pairs, in :func:`itertools.combinations` order.

    >>> pair_list(4, (2, 3))
    [(0, 2), (1, 3)]
    """
    pairs = list(itertools.combinations(range(n), 2))
    return pairs if shard is None else pairs[shard[0] - 1 :: shard[1]]


def label_separation(labels, d: np.ndarray) -> dict:
    """Mean inter-label over mean intra-label distance, and the leave-one-out 1-NN accuracy of the label.

    **Arguments:**

    - `labels`: one label per shape, `k` of them.
    - `d`: the distances between the shapes, shape `(k, k)`, float (the diagonal is ignored).

    **Returns:** a dict of floats: `intra_mean` (over pairs with the same label), `inter_mean` (different
    labels), `ratio_inter_intra`, and `nn_accuracy` (the fraction of shapes whose nearest other shape has
    their label); nan where a mean has no pairs.

    >>> d = np.array([[0, 1, 5, 5], [1, 0, 5, 5], [5, 5, 0, 1], [5, 5, 1, 0.0]])
    >>> label_separation(["a", "a", "b", "b"], d)
    {'intra_mean': 1.0, 'inter_mean': 5.0, 'ratio_inter_intra': 5.0, 'nn_accuracy': 1.0}
    """
    lab = np.asarray(labels)
    same, off = np.equal.outer(lab, lab), ~np.eye(len(lab), dtype=bool)
    intra = float(d[same & off].mean()) if (same & off).any() else float("nan")
    inter = float(d[~same].mean()) if (~same).any() else float("nan")
    nn = np.where(off, d, np.inf).argmin(1)
    return {
        "intra_mean": intra,
        "inter_mean": inter,
        "ratio_inter_intra": inter / intra if intra > 0 else float("nan"),
        "nn_accuracy": float(np.mean(lab[nn] == lab)),
    }


def _compare_many(args) -> int:
    from rich.console import Console

    names = shape_names(args.shapes, "compare --out-dir")
    labels = args.labels.split(",") if args.labels else None
    bopt, oopt, popt = _options(args)
    from ._runner import parse_shard

    con = Console(stderr=True, quiet=args.quiet)
    report, failed = compare_shapes(
        args.shapes, args.out_dir, names=names, labels=labels, between=bopt, optimize=oopt, parametrize=popt,
        edge_length=args.edge_length, shard=parse_shard(args.shard), console=con, verbose=args.verbose,
        bar=not args.quiet,
    )  # fmt: skip
    if report is not None and not math.isfinite(float(np.sum(report["K_max"]))):
        raise VoldistError("compare: a pair's max K is not finite (a map is not injective); see matrix.json")
    return 1 if failed else 0


def compare_shapes(
    shapes,
    out_dir,
    *,
    names=None,
    labels=None,
    between: BetweenOptions | None = None,
    optimize: OptimizeOptions | None = None,
    parametrize: ParametrizeOptions | None = None,
    edge_length: float = 0.05,
    shard: tuple[int, int] | None = None,
    console=None,
    verbose: bool = False,
    bar: bool = True,
) -> tuple[dict | None, int]:
    """The many-shapes mode of ``voldist compare``: every pair's map, resumable, then the matrices.

    Each shape's ball map is cached in ``out_dir/balls/NAME.npz`` and each pair's report in
    ``out_dir/pairs/A__B.json``; a pair whose report is there is not computed again. Once every pair is
    there, ``matrix.json`` (the K and C matrices, the via-ball bound, the ball maps' own figures and the
    separation of the labels by each distance), ``K_max.csv``, ``C_mean.csv``, ``distances.png`` (log max K)
    and ``distances_C_mean.png`` (log C̄) are written.

    **Arguments:**

    - `shapes`: the shapes' files (tet meshes or closed surfaces; ``data:`` paths too), at least two.
    - `out_dir`: the folder (created; it must not hold an input).
    - `names`: one distinct name per shape (default: the file stems).
    - `labels`: one class label per shape (default: each name before its first ``-`` or ``_``).
    - `between`, `optimize`, `parametrize`: the options of :func:`~voldist_jax.parametrization.map_between`,
      of the optimizer (default :data:`~voldist_jax.parametrization.PARAMETRIZE_OPTIMIZE`) and of the ball maps.
    - `edge_length`: a surface input is meshed with this edge length (relative to its bounding-box diagonal).
    - `shard`: `(I, N)`: only every N-th pair from the I-th (job arrays; None: every pair).
    - `console`: a `rich` console for the progress lines (default: one on stderr).
    - `verbose`: also print the stages' progress lines.
    - `bar`: show a progress bar over the pairs.

    **Returns:** `(report, failed)`: the ``matrix.json`` report (None while pairs are missing) and the number
    of this call's pairs whose map is not injective.

    **Raises:** :class:`~voldist_jax.VoldistError` for fewer than two shapes, repeated names, a wrong number
    of labels, or an `out_dir` that holds an input.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..parametrization import BallMap, ball_map_of, map_between
    from ._paths import OutputSet, check_folder
    from ._report import write_json

    shapes = [str(s) for s in shapes]
    if len(shapes) < 2:
        raise VoldistError(f"compare needs at least two shapes, got {len(shapes)}")
    names = list(names) if names is not None else shape_names(shapes, "compare --out-dir")
    if len(set(names)) != len(names) or len(names) != len(shapes):
        raise VoldistError(f"compare: expected {len(shapes)} distinct names, got {names}")
    labels = list(labels) if labels is not None else [n.split("-")[0].split("_")[0] for n in names]
    if len(labels) != len(names):
        raise VoldistError(f"--labels: expected {len(names)} comma-separated labels, got {len(labels)}")
    root = Path(out_dir)
    check_folder(root, "--out-dir")
    for p in shapes:
        if Path(p).resolve().is_relative_to(root.resolve()):
            raise VoldistError(f"--out-dir {root} holds the input {p}: give a folder of its own")
    bopt = between or BetweenOptions()
    oopt = optimize or PARAMETRIZE_OPTIMIZE
    popt = parametrize or ParametrizeOptions()
    pairs = pair_list(len(names), shard)
    con = console if console is not None else Console(stderr=True)
    log = con.print if verbose else (lambda s: None)
    balls: dict[int, BallMap] = {}

    def ball(i: int) -> BallMap:
        if i not in balls:
            path = root / "balls" / f"{names[i]}.npz"
            if path.exists():
                balls[i] = BallMap.load(path)
            else:
                mesh, _ = load_volume(shapes[i], edge_length, log)
                balls[i] = ball_map_of(mesh, popt, oopt, progress=log)
                outs = OutputSet(inputs=shapes)
                outs.stage(path, balls[i].save)
                outs.commit()
                con.print(
                    f"{names[i]}: ball map of {balls[i].mesh.n_tets} tets, max K {balls[i].summary['K_max']:.4g}; "
                    f"{balls[i].seconds:.1f} s"
                )
        return balls[i]

    def pair_file(i: int, j: int) -> Path:
        return root / "pairs" / f"{names[i]}__{names[j]}.json"

    todo = [(i, j) for i, j in pairs if not pair_file(i, j).exists()]
    con.print(f"{len(pairs)} pairs{f' (shard {shard[0]}/{shard[1]})' if shard else ''}, {len(pairs) - len(todo)} done")
    failed = 0
    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=con,
        disable=not bar,
    ) as progress:  # fmt: skip
        task = progress.add_task("pairs", total=len(todo))
        for i, j in todo:
            progress.update(task, description=f"{names[i]} → {names[j]}")
            res = map_between(ball(i), ball(j), bopt, oopt, progress=log)
            failed += not res.injective
            rep = res.as_dict() | {"a": names[i], "b": names[j], "sources": [shapes[i], shapes[j]]}
            rep["options"] = {"between": bopt.as_dict()}
            outs = OutputSet(inputs=shapes)
            outs.stage(pair_file(i, j), lambda tmp, rep=rep: write_json(tmp, rep))
            outs.commit()
            con.print(
                f"{names[i]} → {names[j]}: {'injective' if res.injective else 'NOT injective'}, "
                f"max K {res.summary['K_max']:.4g}, K̄ {res.summary['K_mean']:.4g}, C̄ {res.summary['C_mean']:.4g}, "
                f"via the balls {res.via_ball['bound']:.4g}; {res.seconds:.1f} s"
            )
            progress.advance(task)
    every = pair_list(len(names))
    done = [p for p in every if pair_file(*p).exists()]
    if len(done) < len(every):
        con.print(f"{len(done)} of {len(every)} pairs done: the matrices wait for the rest")
        return None, failed
    report = _write_matrices(root, names, labels, shapes)
    con.print(f"wrote {root / 'matrix.json'}, K_max.csv, C_mean.csv, distances.png and distances_C_mean.png")
    return report, failed


def _ball_figures(path: Path) -> dict:
    """The figures of a cached ball map (its summary), without loading its meshes."""
    with np.load(path, allow_pickle=False) as z:
        s = json.loads(str(z["summary"]))
    return {k: float(s[k]) for k in ("K_max", "K_mean", "C_max", "C_mean")}


def _write_matrices(root: Path, names, labels, inputs) -> dict:
    from ._paths import OutputSet
    from ._plots import matrix_plot
    from ._report import write_json

    n = len(names)
    mats = {k: np.ones((n, n)) for k in MATRICES}
    injective = np.ones((n, n), bool)
    bound = np.ones((n, n))
    for i, j in itertools.combinations(range(n), 2):
        rep = json.loads((root / "pairs" / f"{names[i]}__{names[j]}.json").read_text())
        for k in MATRICES:
            mats[k][i, j] = mats[k][j, i] = rep[k]
        injective[i, j] = injective[j, i] = rep["injective"]
        bound[i, j] = bound[j, i] = rep["via_ball"]["bound"]
    balls = {nm: _ball_figures(root / "balls" / f"{nm}.npz") for nm in names}
    lk = np.log([balls[nm]["K_max"] for nm in names])
    lc = np.log([balls[nm]["C_max"] for nm in names])
    dists = {
        "log K_max": np.log(mats["K_max"]),
        "log C_mean": np.log(mats["C_mean"]),
        "log K_max, log C_mean": np.hypot(np.log(mats["K_max"]), np.log(mats["C_mean"])),
        "log via-ball bound": np.log(bound),
        # the via-ball descriptors (each shape's own ball map): distances between points, not maps
        "via-ball: log max K of the ball maps": np.abs(lk[:, None] - lk[None]),
        "via-ball: log max K, log max C of the ball maps": np.hypot(lk[:, None] - lk[None], lc[:, None] - lc[None]),
    }
    report = {
        "names": names,
        "labels": labels,
        **{k: v.tolist() for k, v in mats.items()},
        "via_ball_bound": bound.tolist(),
        "injective": injective.tolist(),
        "balls": balls,
        "separation": {k: label_separation(labels, d) for k, d in dists.items()},
    }
    outs = OutputSet(inputs=inputs)
    outs.stage(root / "matrix.json", lambda tmp: write_json(tmp, report))
    for k in ("K_max", "C_mean"):
        rows = [",".join(["shape", *names])] + [
            ",".join([names[i], *(f"{v:.6g}" for v in mats[k][i])]) for i in range(n)
        ]
        outs.stage(root / f"{k}.csv", lambda tmp, rows=rows: Path(tmp).write_text("\n".join(rows) + "\n"))
    for key, file, what, label in (
        ("log K_max", "distances.png", "log max K (upper estimate of log K(A,B))", "log max K"),
        ("log C_mean", "distances_C_mean.png", "log C̄", "log C̄"),
    ):
        sep = report["separation"][key]
        title = f"direct maps, {what}:\ninter/intra {sep['ratio_inter_intra']:.2f}, 1-NN {sep['nn_accuracy']:.2f}"
        outs.stage(root / file, lambda tmp, d=dists[key], t=title, lab=label: matrix_plot(tmp, names, d, t, lab))
    outs.commit()
    return report


def register(sub):
    p = sub.add_parser(
        "compare", help="injective maps between shapes: upper estimates of K(A,B), C(A,B) (Eq. 18–19), one pair or all"
    )
    p.add_argument("shapes", nargs="+", help="tet meshes or closed triangle surfaces (.obj .off .stl .ply)")
    p.add_argument("--out", help="two shapes: the image of A's mesh on B (OUT.source.vtu: A's mesh as used)")
    p.add_argument("--json", metavar="PATH", help="two shapes: the report (estimates, start, via-ball bound, stages)")
    p.add_argument("--out-dir", metavar="DIR", help="any number of shapes: ball maps, pair reports and the matrices")
    p.add_argument("--shard", metavar="I/N", help="--out-dir: only every N-th pair from the I-th (job arrays)")
    p.add_argument("--labels", help="--out-dir: comma-separated class labels (default: the names before '-' or '_')")
    p.add_argument("--edge-length", type=float, default=0.05, help="surface input: edge length / bbox diagonal")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--verbose", action="store_true", help="--out-dir: the stages' progress lines too")
    add_option_arguments(p, BetweenOptions, "map between the shapes")
    add_option_arguments(p, ParametrizeOptions, "ball maps (start map)")
    add_option_arguments(p, OptimizeOptions, "optimizer options (defaults: those of parametrize)")
    p.set_defaults(func=_cmd_compare)
