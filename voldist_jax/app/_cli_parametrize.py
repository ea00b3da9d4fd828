"""``voldist parametrize SOURCE --out OUT``: an injective map of a genus-0 volume onto the ball.
``voldist parametrize A B C ... --out-dir DIR``: many shapes in one process (:mod:`._corpus`).

SOURCE is a tet mesh, or a closed triangle surface (.obj .off .stl .ply), which is repaired and
tetrahedralized on the topology-keeping path first. The flags come from ``ParametrizeOptions`` and
``OptimizeOptions``. Exit code 0 only if the map is injective, 1 if it is not.
"""

from __future__ import annotations

from .._errors import VoldistError
from ..optim import OptimizeOptions
from ..parametrization import PARAMETRIZE_OPTIMIZE, ParametrizeOptions
from ._cli_options import add_option_arguments, options_from_args
from ._cli_render import plan_before_after
from ._progress import StageProgress
from ._volumes import parametrize_one


def _cmd_parametrize(args) -> int:
    from rich.console import Console

    from ..geometry import WRITE_EXTS
    from ._paths import OutputSet
    from ._report import write_json

    popt = options_from_args(ParametrizeOptions, args)
    oopt = options_from_args(OptimizeOptions, args, base=PARAMETRIZE_OPTIMIZE)
    if args.out_dir is not None:
        from ._corpus import run_corpus

        return run_corpus(args, popt, oopt)
    if args.out is None:
        raise VoldistError("parametrize: give --out OUT (one shape) or --out-dir DIR (any number of shapes)")
    if len(args.sources) != 1:
        raise VoldistError(f"parametrize --out maps one shape: got {len(args.sources)} (use --out-dir DIR)")
    if args.shard or args.retry_failed:
        raise VoldistError("parametrize: --shard and --retry-failed go with --out-dir")
    source = args.sources[0]
    outs = OutputSet(inputs=[source])  # every output checked before any work
    out = outs.plan(args.out, "--out", exts=WRITE_EXTS)
    outs.plan(out.with_name(out.stem + ".source" + out.suffix), "source mesh (from --out)")
    if args.json:
        outs.plan(args.json, "--json")
    pngs = plan_before_after(outs, args.png) if args.png else None
    con = Console()
    log = StageProgress(con, quiet=args.quiet)  # bars on a terminal, plain lines elsewhere
    report = parametrize_one(source, out, outs, popt, oopt, log, args.edge_length, pngs, console=con)
    verdict = "injective" if report["injective"] else "NOT injective"
    con.print(
        f"{verdict}: {report['n_inverted_after']} inverted tets, {report['folded_boundary_after']} folded boundary "
        f"triangles; K̄ {report['K_mean']:.4g}, max K {report['K_max']:.4g}, "
        f"C̄ {report['C_mean']:.4g}; {report['seconds']:.1f} s"
    )
    if args.json:
        outs.stage(args.json, lambda tmp: write_json(tmp, report))
    outs.commit()  # all files or none
    src_out = report["source_out"]
    con.print(
        f"wrote {out}"
        + (f" and its source mesh {src_out}" if src_out else "")
        + (f" and {args.json}" if args.json else "")
    )
    return 0 if report["injective"] else 1


def register(sub):
    p = sub.add_parser("parametrize", help="injective map of a genus-0 volume onto the ball, then minimize ΣK+λC")
    p.add_argument(
        "sources",
        nargs="+",
        metavar="SOURCE",
        help="tet mesh, or a closed triangle surface (.obj .off .stl .ply); data:REL (the shared data folder) "
        "and shipped:NAME (the package's own files: shipped:ubend.obj) work too; several with --out-dir",
    )
    p.add_argument("--out", help="one shape: the image mesh (OUT.source.vtu holds the source when it was made)")
    p.add_argument("--json", metavar="PATH", help="one shape: report: measures, descriptors (Eq. 18–19), stages")
    p.add_argument(
        "--out-dir",
        metavar="DIR",
        help="any number of shapes in one process: DIR/NAME.vtu, NAME.json per shape, results.csv and results.json",
    )
    p.add_argument("--shard", metavar="I/N", help="--out-dir: only every N-th shape from the I-th (job arrays)")
    p.add_argument("--retry-failed", action="store_true", help="--out-dir: run the shapes that raised again")
    p.add_argument("--verbose", action="store_true", help="--out-dir: the stages' progress lines too")
    p.add_argument("--edge-length", type=float, default=0.05, help="surface input: edge length / bbox diagonal")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument(
        "--png", metavar="DIR", help="write before_/after_ figures (boundary, section, coloured by K) to DIR"
    )
    add_option_arguments(p, ParametrizeOptions, "start map")
    add_option_arguments(
        p,
        OptimizeOptions,
        "optimizer options (defaults here: solver newton, boundary sphere (held first, then sliding), "
        "split, 100 steps per stage)",
    )
    p.set_defaults(func=_cmd_parametrize)
