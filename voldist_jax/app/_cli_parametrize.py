"""``voldist parametrize SOURCE --out OUT``: an injective map of a genus-0 volume onto the ball.

SOURCE is a tet mesh, or a closed triangle surface (.obj .off .stl .ply), which is repaired and
tetrahedralized on the topology-keeping path first. The flags come from ``ParametrizeOptions`` and
``OptimizeOptions``. Exit code 0 only if the map is injective, 1 if it is not.
"""

from __future__ import annotations

import contextlib
import dataclasses

from ..optim import OptimizeOptions
from ..parametrization import PARAMETRIZE_OPTIMIZE, ParametrizeOptions
from ._cli_options import add_option_arguments, options_from_args
from ._cli_render import plan_before_after, stage_before_after
from ._progress import StageProgress

SURFACE_EXTS = (".obj", ".off", ".stl", ".ply")


def load_volume(source, edge_length: float, log) -> tuple:
    """The source tet mesh (and, for a surface file, how it was made: a dict, else None)."""
    from ..geometry import mesh_surface_keeping_topology, read_mesh
    from ._config import resolve_path

    p = resolve_path(str(source))  # data:REL and shipped:NAME too
    if p.suffix.lower() in SURFACE_EXTS:
        with log.spinner(f"meshing {p.name}") if isinstance(log, StageProgress) else contextlib.nullcontext():
            mesh, rep, trep = mesh_surface_keeping_topology(p, edge_length=edge_length)
        log(str(rep))
        log(str(trep))
        made = {"repair": dataclasses.asdict(rep) if rep else None, "tetrahedralization": dataclasses.asdict(trep)}
        return mesh, made
    return read_mesh(p), None


def _cmd_parametrize(args) -> int:
    from rich.console import Console

    from ..geometry import WRITE_EXTS, write_mesh
    from ..parametrization import parametrize
    from ._paths import OutputSet
    from ._report import print_summary, write_json

    outs = OutputSet(inputs=[args.source])  # every output checked before any work
    out = outs.plan(args.out, "--out", exts=WRITE_EXTS)
    src_out = outs.plan(out.with_name(out.stem + ".source" + out.suffix), "source mesh (from --out)")
    if args.json:
        outs.plan(args.json, "--json")
    pngs = plan_before_after(outs, args.png) if args.png else None
    popt = options_from_args(ParametrizeOptions, args)
    oopt = options_from_args(OptimizeOptions, args, base=PARAMETRIZE_OPTIMIZE)
    con = Console()
    log = StageProgress(con, quiet=args.quiet)  # bars on a terminal, plain lines elsewhere
    mesh, made = load_volume(args.source, args.edge_length, log)
    res = parametrize(mesh, popt, oopt, progress=log)
    print_summary(res.summary_start, title=f"start map ({popt.start})", console=con)
    print_summary(res.summary, title="parametrization", console=con)
    wrote_source = made is not None or res.mesh is not mesh
    if pngs:  # the start map and the parametrization, on the same section plane
        stage_before_after(outs, pngs, res.mesh, res.start_points, res.points, log, "parametrization")
    if wrote_source:  # a mesh we made or refined: write the source the map is defined on
        outs.stage(src_out, lambda tmp: write_mesh(tmp, res.mesh.points, res.mesh.tets))
    outs.stage(out, lambda tmp: write_mesh(tmp, res.points, res.mesh.tets))
    verdict = "injective" if res.injective else "NOT injective"
    con.print(
        f"{verdict}: {res.n_inverted_after} inverted tets, {res.folded_boundary_after} folded boundary "
        f"triangles; K̄ {res.summary['K_mean']:.4g}, max K {res.summary['K_max']:.4g}, "
        f"C̄ {res.summary['C_mean']:.4g}; {res.seconds:.1f} s"
    )
    if args.json:
        report = res.as_dict() | {
            "source": str(args.source),
            "source_mesh": made,
            "options": popt.as_dict(),
            "source_out": str(src_out) if wrote_source else None,
        }
        outs.stage(args.json, lambda tmp: write_json(tmp, report))
    outs.commit()  # all files or none
    con.print(
        f"wrote {out}"
        + (f" and its source mesh {src_out}" if wrote_source else "")
        + (f" and {args.json}" if args.json else "")
    )
    return 0 if res.injective else 1


def register(sub):
    p = sub.add_parser("parametrize", help="injective map of a genus-0 volume onto the ball, then minimize ΣK+λC")
    p.add_argument(
        "source",
        help="tet mesh, or a closed triangle surface (.obj .off .stl .ply); data:REL (the shared data folder) "
        "and shipped:NAME (the package's own files: shipped:ubend.obj) work too",
    )
    p.add_argument("--out", required=True, help="image mesh (OUT.source.vtu holds the source when it was made)")
    p.add_argument("--json", metavar="PATH", help="report: measures, descriptors (Eq. 18–19), stages")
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
