"""``voldist optimize``: minimize ΣK + λC (or another energy) from the ball map or a given start.

Its option flags are derived from :class:`~voldist_jax.OptimizeOptions` and its JSON from
:class:`~voldist_jax.OptimizeResult`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from ..optim import OptimizeOptions
from ._cli_options import add_option_arguments, options_from_args
from ._cli_render import plan_before_after, stage_before_after
from ._progress import StageProgress


def history_csv(history: list) -> str:
    """The optimizer history (rows with a ``step``) as CSV.

    **Arguments:**

    - `history`: :attr:`~voldist_jax.OptimizeResult.history`, a list of dicts.

    **Returns:** the CSV text (columns: the rows' keys, in first-seen order), or ``""`` when no row has a
    `step`.

    >>> history_csv([{"step": 1, "energy": 2.5}, {"note": "done"}]).splitlines()
    ['step,energy', '1,2.5']
    """
    from ._report import rows_csv

    rows = [h for h in history if "step" in h]
    return rows_csv(rows) if rows else ""


def result_report(res, before: dict, after: dict, extra: dict | None = None) -> dict:
    """The JSON object of ``voldist optimize --json``: ``before``/``after`` measures and every result field."""
    return {"before": before, "after": after, **res.as_dict(), **(extra or {})}


def _plan_outputs(args, opts):
    """Check every output (the derived ones too) before any work; returns (OutputSet, out, src_out, csv)."""
    from ..geometry import WRITE_EXTS
    from ._paths import OutputSet

    outs = OutputSet(inputs=[args.source, args.init, args.fixed])
    out = outs.plan(args.out, "--out", exts=WRITE_EXTS)
    src_out = None
    if opts.split_boundary_tets:
        src_out = outs.plan(out.with_name(out.stem + ".source" + out.suffix), "refined source mesh (from --out)")
    csv_path = outs.plan(Path(args.csv) if args.csv else out.with_name(out.stem + ".history.csv"), "history CSV")
    if args.json:
        outs.plan(args.json, "--json")
    return outs, out, src_out, csv_path


def _cmd_optimize(args) -> int:
    from rich.console import Console

    from .._errors import MeshFormatError, VoldistError
    from ..core import OrientationNotice, TetMesh, measure
    from ..geometry import ball_map, read_pair, read_raw, read_vertex_ids, write_mesh, write_text
    from ..optim import optimize_map
    from ._report import print_summary, write_json

    opts = options_from_args(OptimizeOptions, args)
    if args.fixed_base is not None and args.fixed is None:
        raise VoldistError("--fixed-base needs --fixed FILE")
    if args.fixed is not None and opts.boundary == "sphere":
        raise VoldistError("--fixed goes with --boundary fixed or free, not sphere")
    outs, out, src_out, csv_path = _plan_outputs(args, opts)
    pngs = plan_before_after(outs, args.png) if args.png else None
    con = Console()
    raw = read_raw(args.source)
    if raw.tets is None:
        raise MeshFormatError(f"{args.source}: holds only image points; give the _s.mat file as SOURCE")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OrientationNotice)
        mesh = TetMesh(raw.points, raw.tets, name=Path(args.source).name)
    for w in caught:
        con.print(f"[yellow]note:[/yellow] {w.message}")
    fixed = None
    if args.fixed:
        fixed = read_vertex_ids(args.fixed, args.fixed_base, mesh.n_vertices)
        con.print(f"fixed: {fixed.size} vertices from {args.fixed}; every other vertex moves")
    if args.init:
        _, init = read_pair(args.source, args.init)
        start = f"start map {args.init}"
    else:
        init, rep = ball_map(mesh, return_report=True)
        start = "start map: radial ball map (Eq. 24, a=1, center origin, radius 1)"
        con.print(f"{start}: {rep}")
    res = optimize_map(mesh, init, opts, progress=StageProgress(con, quiet=args.quiet), fixed=fixed)
    rest = res.rest  # the optimizer's rest geometry of res.mesh serves both measures
    before = measure(res.mesh, res.init, rest=rest).summary
    after = measure(res.mesh, res.points, rest=rest).summary
    print_summary(before, title="before (start map)", console=con)
    print_summary(after, title="after optimization", console=con)
    con.print(
        f"{res.message}: {res.steps} steps ({res.accepted_steps} accepted), {res.seconds:.1f} s, "
        f"energy {res.energy_before:.6g} → {res.energy_after:.6g}"
    )
    if pngs:  # before/after figures (rendered now, written with the other outputs)
        stage_before_after(outs, pngs, res.mesh, res.init, res.points, log=con.print)
    if res.n_split:
        assert src_out is not None
        outs.stage(src_out, lambda tmp: write_mesh(tmp, res.mesh.points, res.mesh.tets))
        outs.stage(out, lambda tmp: write_mesh(tmp, res.points, res.mesh.tets))
    else:
        outs.stage(out, lambda tmp: write_mesh(tmp, res.points, raw.tets))  # the tets exactly as in SOURCE
    outs.stage(csv_path, lambda tmp: write_text(tmp, history_csv(res.history)))
    if args.json:
        rep_json = result_report(res, before, after, {"start": start, "history_csv": str(csv_path)})
        outs.stage(args.json, lambda tmp: write_json(tmp, rep_json))
    outs.commit()
    if res.n_split:
        con.print(
            f"added {res.n_split} interior vertices to the {res.all_boundary_tets} all-boundary tets: "
            f"wrote the refined source mesh to {src_out}"
        )
    for p in [out, csv_path] + ([args.json] if args.json else []):
        con.print(f"wrote {p}")
    return 0 if res.untangled else 1


def register(sub):
    p = sub.add_parser("optimize", help="minimize ΣK+λC (Eq. 28) over interior vertices, inversion-free")
    p.add_argument("source", help="source tet mesh")
    p.add_argument("init", nargs="?", help="start map (same tets); default: the radial ball map of SOURCE")
    p.add_argument("--out", required=True, help="optimized image mesh (same tets as SOURCE)")
    p.add_argument("--json", metavar="PATH", help="report with before/after measures")
    p.add_argument("--csv", metavar="PATH", help="history CSV (default: OUT's stem + .history.csv)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument(
        "--png", metavar="DIR", help="write before_/after_ figures (boundary, section, coloured by K) to DIR"
    )
    p.add_argument(
        "--fixed",
        metavar="FILE",
        help="vertex ids to hold fixed (ABCD _anchors.mat, .npy or a text list); every other vertex, "
        "boundary included, moves",
    )
    p.add_argument(
        "--fixed-base",
        type=int,
        choices=(0, 1),
        help="number of the first vertex in --fixed: default 1 for .mat (ABCD), 0 for .npy and text",
    )
    add_option_arguments(p, OptimizeOptions, "optimizer options")
    p.set_defaults(func=_cmd_optimize)
