"""``voldist compare A B --out MAP.vtu``: an injective map of A's volume onto B's, and the upper estimates of
K(A, B), C(A, B) (Eq. 18–19). ``voldist compare A B C ... --out-dir DIR``: every pair, the matrices of K and C.

Each shape is a tet mesh or a closed triangle surface (meshed as ``parametrize`` meshes it). The pair mode
writes MAP.vtu (the image of A's mesh as used) and MAP.source.vtu (that mesh); exit 0 only if the map is
injective, else 1. The many-shapes mode caches each shape's ball map in ``DIR/balls/``, each pair's report in
``DIR/pairs/`` (a repeated run resumes where it stopped; ``--shard I/N`` runs every N-th pair from the I-th),
and, once every pair is there, writes ``DIR/matrix.json`` (names, labels, K and C matrices, the separation of
the labels), ``DIR/K_max.csv``, ``DIR/C_mean.csv`` and ``DIR/distances.png``.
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
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..parametrization import BallMap, ball_map_of, map_between
    from ._paths import OutputSet, check_folder
    from ._report import write_json
    from ._runner import parse_shard

    names = shape_names(args.shapes, "compare --out-dir")
    labels = args.labels.split(",") if args.labels else [n.split("-")[0].split("_")[0] for n in names]
    if len(labels) != len(names):
        raise VoldistError(f"--labels: expected {len(names)} comma-separated labels, got {len(labels)}")
    root = Path(args.out_dir)
    check_folder(root, "--out-dir")
    for p in args.shapes:
        if Path(p).resolve().is_relative_to(root.resolve()):
            raise VoldistError(f"--out-dir {root} holds the input {p}: give a folder of its own")
    bopt, oopt, popt = _options(args)
    shard = parse_shard(args.shard)
    pairs = pair_list(len(names), shard)
    con = Console(stderr=True, quiet=args.quiet)
    log = con.print if args.verbose else (lambda s: None)
    balls: dict[int, BallMap] = {}

    def ball(i: int) -> BallMap:
        if i not in balls:
            path = root / "balls" / f"{names[i]}.npz"
            if path.exists():
                balls[i] = BallMap.load(path)
            else:
                mesh, _ = load_volume(args.shapes[i], args.edge_length, log)
                balls[i] = ball_map_of(mesh, popt, oopt, progress=log)
                outs = OutputSet(inputs=args.shapes)
                outs.stage(path, balls[i].save)
                outs.commit()
        return balls[i]

    todo = [(i, j) for i, j in pairs if not (root / "pairs" / f"{names[i]}__{names[j]}.json").exists()]
    con.print(f"{len(pairs)} pairs{f' (shard {shard[0]}/{shard[1]})' if shard else ''}, {len(pairs) - len(todo)} done")
    failed = 0
    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=con,
        disable=args.quiet,
    ) as bar:  # fmt: skip
        task = bar.add_task("pairs", total=len(todo))
        for i, j in todo:
            bar.update(task, description=f"{names[i]} → {names[j]}")
            res = map_between(ball(i), ball(j), bopt, oopt, progress=log)
            failed += not res.injective
            rep = res.as_dict() | {"a": names[i], "b": names[j], "sources": [args.shapes[i], args.shapes[j]]}
            outs = OutputSet(inputs=args.shapes)
            outs.stage(root / "pairs" / f"{names[i]}__{names[j]}.json", lambda tmp, rep=rep: write_json(tmp, rep))
            outs.commit()
            con.print(
                f"{names[i]} → {names[j]}: {'injective' if res.injective else 'NOT injective'}, "
                f"max K {res.summary['K_max']:.4g}, K̄ {res.summary['K_mean']:.4g}, C̄ {res.summary['C_mean']:.4g}, "
                f"via the balls {res.via_ball['bound']:.4g}; {res.seconds:.1f} s"
            )
            bar.advance(task)
    done = [p for p in pair_list(len(names)) if (root / "pairs" / f"{names[p[0]]}__{names[p[1]]}.json").exists()]
    if len(done) < len(pair_list(len(names))):
        con.print(f"{len(done)} of {len(pair_list(len(names)))} pairs done: the matrices wait for the rest")
        return 1 if failed else 0
    _write_matrices(root, names, labels, args.shapes)
    con.print(f"wrote {root / 'matrix.json'}, K_max.csv, C_mean.csv and distances.png")
    return 1 if failed else 0


def _write_matrices(root: Path, names, labels, inputs) -> None:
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
    dists = {
        "log K_max": np.log(mats["K_max"]),
        "log C_mean": np.log(mats["C_mean"]),
        "log K_max, log C_mean": np.hypot(np.log(mats["K_max"]), np.log(mats["C_mean"])),
        "log via-ball bound": np.log(bound),
    }
    report = {
        "names": names,
        "labels": labels,
        **{k: v.tolist() for k, v in mats.items()},
        "via_ball_bound": bound.tolist(),
        "injective": injective.tolist(),
        "separation": {k: label_separation(labels, d) for k, d in dists.items()},
    }
    outs = OutputSet(inputs=inputs)
    outs.stage(root / "matrix.json", lambda tmp: write_json(tmp, report))
    for k in ("K_max", "C_mean"):
        rows = [",".join(["shape", *names])] + [
            ",".join([names[i], *(f"{v:.6g}" for v in mats[k][i])]) for i in range(n)
        ]
        outs.stage(root / f"{k}.csv", lambda tmp, rows=rows: Path(tmp).write_text("\n".join(rows) + "\n"))
    sep = report["separation"]["log K_max"]
    title = (
        f"log max K of the direct maps (upper estimate of log K(A,B)): inter/intra "
        f"{sep['ratio_inter_intra']:.2f}, 1-NN {sep['nn_accuracy']:.2f}"
    )
    outs.stage(root / "distances.png", lambda tmp: matrix_plot(tmp, names, dists["log K_max"], title, "log max K"))
    outs.commit()
    if not math.isfinite(float(np.sum(dists["log K_max"]))):
        raise VoldistError("compare: a pair's max K is not finite (a map is not injective); see matrix.json")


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
