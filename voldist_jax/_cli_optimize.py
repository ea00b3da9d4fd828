"""``voldist optimize``: minimize ΣK + λC (or another energy) from the ball map or a given start."""

from __future__ import annotations

import warnings
from pathlib import Path


def history_csv(history: list) -> str:
    """The optimizer history (rows with a ``step``) as CSV."""
    from ._report import rows_csv

    rows = [h for h in history if "step" in h]
    return rows_csv(rows) if rows else ""


def result_report(res, before: dict, after: dict, extra: dict | None = None) -> dict:
    """The JSON object of ``voldist optimize --json``."""
    return {
        "before": before,
        "after": after,
        "energy_before": res.energy_before,
        "energy_after": res.energy_after,
        "steps": res.steps,
        "accepted_steps": res.accepted_steps,
        "seconds": res.seconds,
        "solver": res.solver,
        "converged": res.converged,
        "n_inverted_after": res.n_inverted_after,
        "n_inverted_start": res.n_inverted_start,
        "untangled": res.untangled,
        "untangle_iterations": res.untangle_iterations,
        "all_boundary_tets": res.all_boundary_tets,
        "n_split": res.n_split,
        "n_pinned_vertices": res.n_pinned_vertices,
        "K_max_pinned": res.K_max_pinned,
        "sphere_repair": None if res.sphere_repair is None else res.sphere_repair.as_dict(),
        "message": res.message,
        **(extra or {}),
    }


def _cmd_optimize(args) -> int:
    from rich.console import Console

    from ._energies import get_energy
    from ._io import read_raw, write_mesh, write_text
    from ._mesh import OrientationNotice, TetMesh
    from ._optimize import optimize_map
    from ._report import print_summary, write_json
    from ._stats import measure
    from .cli import refuse_overwrite

    get_energy(args.energy)
    for o in (args.out, args.json, args.csv):
        refuse_overwrite(o, args.source, args.init)
    con = Console()
    raw = read_raw(args.source)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OrientationNotice)
        mesh = TetMesh(raw.points, raw.tets, name=Path(args.source).name)
    for w in caught:
        con.print(f"[yellow]note:[/yellow] {w.message}")
    if args.init:
        from ._io import read_pair

        _, init = read_pair(args.source, args.init)
        start = f"start map {args.init}"
    else:
        from ._maps import ball_map

        init, rep = ball_map(mesh, return_report=True)
        start = "start map: radial ball map (Eq. 24, a=1, centre origin, radius 1)"
        con.print(f"{start}: {rep}")
    res = optimize_map(
        mesh, init, energy=args.energy, lam=args.lam, solver=args.solver, max_steps=args.max_steps,
        level=args.level, boundary=args.boundary, split_boundary_tets=args.split_boundary_tets,
        progress=not args.quiet, rtol=args.rtol, atol=args.atol,
    )  # fmt: skip
    before = measure(res.mesh, res.init).summary
    after = measure(res.mesh, res.points).summary
    print_summary(before, title="before (start map)", console=con)
    print_summary(after, title="after optimization", console=con)
    con.print(f"{res.message}: {res.steps} steps ({res.accepted_steps} accepted), {res.seconds:.1f} s, "
              f"energy {res.energy_before:.6g} → {res.energy_after:.6g}")  # fmt: skip
    out = Path(args.out)
    if res.n_split:
        src_out = out.with_name(out.stem + ".source" + out.suffix)
        write_mesh(src_out, res.mesh.points, res.mesh.tets)
        write_mesh(out, res.points, res.mesh.tets)
        con.print(f"added {res.n_split} interior vertices to the {res.all_boundary_tets} all-boundary tets: "
                  f"wrote the refined source mesh to {src_out}")  # fmt: skip
    else:
        write_mesh(out, res.points, raw.tets)  # the tets exactly as in SOURCE
    con.print(f"wrote {out}")
    csv_path = Path(args.csv) if args.csv else out.with_name(out.stem + ".history.csv")
    write_text(csv_path, history_csv(res.history))
    con.print(f"wrote {csv_path}")
    if args.json:
        write_json(args.json, result_report(res, before, after, {"energy": args.energy, "lam": args.lam,
                                                                  "start": start, "history_csv": str(csv_path)}))  # fmt: skip
        con.print(f"wrote {args.json}")
    return 0 if res.untangled else 1


def register(sub):
    from ._optimize import SOLVERS

    p = sub.add_parser("optimize", help="minimize ΣK+λC (Eq. 28) over interior vertices, inversion-free")
    p.add_argument("source", help="source tet mesh")
    p.add_argument("init", nargs="?", help="start map (same tets); default: the radial ball map of SOURCE")
    p.add_argument("--out", required=True, help="optimized image mesh (same tets as SOURCE)")
    p.add_argument("--energy", default="K+lambda*C_smooth", help="energy name (default K+lambda*C_smooth)")
    p.add_argument("--lam", type=float, default=1.0, help="λ of Eq. 28")
    p.add_argument("--solver", choices=SOLVERS, default="lbfgs")
    p.add_argument("--max-steps", type=int, default=500)
    p.add_argument("--rtol", type=float, default=1e-7)
    p.add_argument("--atol", type=float, default=1e-9)
    p.add_argument("--level", choices=("vertex", "tet", "both"), default="both",
                   help="vertex: Eq. 15 Jacobians (the paper's Eq. 28); tet: per tet, volume-weighted; "
                        "both (default): their sum, the tet term a barrier that keeps single tets from flattening")
    p.add_argument("--boundary", choices=("fixed", "sphere"), default="fixed",
                   help="fixed (default): boundary vertices stay bitwise where the start put them; sphere: they "
                        "are projected onto the start's sphere, unfolded there, and slide on it")  # fmt: skip
    p.add_argument("--split-boundary-tets", action="store_true",
                   help="give tets whose 4 vertices are on the boundary an interior vertex (split their interior "
                        "edges) so that they, and the vertices pinned by them, can change")  # fmt: skip
    p.add_argument("--json", metavar="PATH", help="report with before/after measures")
    p.add_argument("--csv", metavar="PATH", help="history CSV (default: OUT's stem + .history.csv)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=_cmd_optimize)
