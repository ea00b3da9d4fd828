"""``voldist optimize``: minimize ΣK + λC (or another energy) from the ball map or a given start.

Its option flags are derived from :class:`~voldist_jax.OptimizeOptions` and its JSON from
:class:`~voldist_jax.OptimizeResult`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from ..optim._options import OptimizeOptions
from ._cli_options import add_option_arguments, options_from_args


def history_csv(history: list) -> str:
    """The optimizer history (rows with a ``step``) as CSV."""
    from ._report import rows_csv

    rows = [h for h in history if "step" in h]
    return rows_csv(rows) if rows else ""


def result_report(res, before: dict, after: dict, extra: dict | None = None) -> dict:
    """The JSON object of ``voldist optimize --json``: ``before``/``after`` measures and every result field."""
    return {"before": before, "after": after, **res.as_dict(), **(extra or {})}


def _cmd_optimize(args) -> int:
    from rich.console import Console

    from .._errors import MeshFormatError
    from ..core._mesh import OrientationNotice, TetMesh
    from ..core._stats import measure
    from ..geometry._io import read_pair, read_raw, write_mesh, write_text
    from ..geometry._maps import ball_map
    from ..optim._driver import optimize_map
    from ._paths import refuse_overwrite
    from ._report import print_summary, write_json

    opts = options_from_args(OptimizeOptions, args)
    for o in (args.out, args.json, args.csv):
        refuse_overwrite(o, args.source, args.init)
    con = Console()
    raw = read_raw(args.source)
    if raw.tets is None:
        raise MeshFormatError(f"{args.source}: holds only image points; give the _s.mat file as SOURCE")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OrientationNotice)
        mesh = TetMesh(raw.points, raw.tets, name=Path(args.source).name)
    for w in caught:
        con.print(f"[yellow]note:[/yellow] {w.message}")
    if args.init:
        _, init = read_pair(args.source, args.init)
        start = f"start map {args.init}"
    else:
        init, rep = ball_map(mesh, return_report=True)
        start = "start map: radial ball map (Eq. 24, a=1, centre origin, radius 1)"
        con.print(f"{start}: {rep}")
    res = optimize_map(mesh, init, opts, progress=None if args.quiet else con.print)
    before = measure(res.mesh, res.init).summary
    after = measure(res.mesh, res.points).summary
    print_summary(before, title="before (start map)", console=con)
    print_summary(after, title="after optimization", console=con)
    con.print(
        f"{res.message}: {res.steps} steps ({res.accepted_steps} accepted), {res.seconds:.1f} s, "
        f"energy {res.energy_before:.6g} → {res.energy_after:.6g}"
    )
    out = Path(args.out)
    if res.n_split:
        src_out = out.with_name(out.stem + ".source" + out.suffix)
        write_mesh(src_out, res.mesh.points, res.mesh.tets)
        write_mesh(out, res.points, res.mesh.tets)
        con.print(
            f"added {res.n_split} interior vertices to the {res.all_boundary_tets} all-boundary tets: "
            f"wrote the refined source mesh to {src_out}"
        )
    else:
        write_mesh(out, res.points, raw.tets)  # the tets exactly as in SOURCE
    con.print(f"wrote {out}")
    csv_path = Path(args.csv) if args.csv else out.with_name(out.stem + ".history.csv")
    write_text(csv_path, history_csv(res.history))
    con.print(f"wrote {csv_path}")
    if args.json:
        write_json(args.json, result_report(res, before, after, {"start": start, "history_csv": str(csv_path)}))
        con.print(f"wrote {args.json}")
    return 0 if res.untangled else 1


def register(sub):
    p = sub.add_parser("optimize", help="minimize ΣK+λC (Eq. 28) over interior vertices, inversion-free")
    p.add_argument("source", help="source tet mesh")
    p.add_argument("init", nargs="?", help="start map (same tets); default: the radial ball map of SOURCE")
    p.add_argument("--out", required=True, help="optimized image mesh (same tets as SOURCE)")
    p.add_argument("--json", metavar="PATH", help="report with before/after measures")
    p.add_argument("--csv", metavar="PATH", help="history CSV (default: OUT's stem + .history.csv)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    add_option_arguments(p, OptimizeOptions, "optimizer options")
    p.set_defaults(func=_cmd_optimize)
