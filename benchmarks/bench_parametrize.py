"""``parametrize`` on the real shapes of issue 10: injective or not, distortion, time (not a timed test).

For each shape: tets (after chord splitting), the radial start (Eq. 24 from the centroid:
K̄ / max K / C̄ and inverted tets), the harmonic start's inverted tets, and the result of
:func:`voldist_jax.parametrize` (inverted tets, folded boundary triangles, K̄ / max K / C̄) with the
whole job's time (sphere map, start, untangling, optimization; compilation included).
Surfaces go through the topology-keeping path (repair, genus check, pytetwild or TetGen).

    python benchmarks/bench_parametrize.py [--max-steps 100] [--target-tets 20000] [--only hippo cat-02]

Data: ``$VOLDIST_DATA`` or ``../shared/data``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import sys
import time
import warnings
from pathlib import Path

from _results import add_write_results_flag, write_results

DATA = Path(os.environ.get("VOLDIST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
TETS = ["qc_tool/bunny_attributes.t", "qc_tool/lion_volume.t", "qc_tool/hippo.t"]
SURFACES = (
    [f"sumner-cat/cat-{k}.obj" for k in ("reference", "01", "02", "03")]
    + [f"sumner-lion/lion-{k}.obj" for k in ("reference", "01", "02", "03")]
    + ["misc/spot.obj", "misc/bunny_oded.obj"]
    + [f"camel-gallop/camel-gallop-{k}.off" for k in ("01", "02", "03")]
)


def format_value(s) -> str:
    return f"{s['K_mean']:.3g} / {s['K_max']:.3g} / {s['C_mean']:.3g}"


def _share(st) -> str:
    return "-" if not st else f"{st['area_share_min'][0]:.2g} → {st['area_share_min'][1]:.2g}"


def row(
    name: str,
    max_steps: int,
    target_tets: int | None,
    edge: float,
    solver=None,
    boundary=None,
    verbose=False,
    mesher="auto",
    newton_hessian=None,
) -> dict:
    import voldist_jax as vj
    from voldist_jax.app import MESHERS
    from voldist_jax.geometry import mesh_surface_keeping_topology
    from voldist_jax.parametrization import PARAMETRIZE_OPTIMIZE, parametrize

    t0 = time.perf_counter()
    try:
        if name.endswith(".t"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mesh = vj.read_mesh(DATA / "tets" / name)
            mesher = "given"
        else:
            mesh, _, trep = mesh_surface_keeping_topology(
                DATA / "surfaces" / name, edge, target_tets=target_tets, meshers=MESHERS[mesher]
            )
            mesher = trep.mesher + (f" ({trep.simplified})" if trep.simplified else "")
    except vj.VoldistError as e:
        return {"shape": name, "error": str(e).splitlines()[0][:160]}
    t_mesh = time.perf_counter() - t0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yr = vj.ball_map(mesh, center="centroid", radius=vj.smallest_enclosing_sphere(mesh.points)[1])
        radial = vj.measure(mesh, yr).summary
        radial_s = f"{format_value(radial)} ({radial['n_inverted']} inv)"
    except vj.VoldistError as e:
        radial_s = f"none: {str(e).splitlines()[0][:60]}"
    t1 = time.perf_counter()
    try:
        res = parametrize(
            mesh,
            optimize=dataclasses.replace(
                PARAMETRIZE_OPTIMIZE,
                max_steps=max_steps,
                solver=solver or PARAMETRIZE_OPTIMIZE.solver,
                boundary=boundary or PARAMETRIZE_OPTIMIZE.boundary,
                newton_hessian=newton_hessian or PARAMETRIZE_OPTIMIZE.newton_hessian,
            ),
            progress=(
                (lambda s: print(f"  {name} [{time.perf_counter() - t1:6.1f} s]: {s}", file=sys.stderr, flush=True))
                if verbose
                else (lambda s: None)
            ),
        )
    except vj.VoldistError as e:
        return {"shape": name, "error": str(e).splitlines()[0][:160]}
    return {
        "shape": name,
        "mesher": mesher,
        "tets": res.mesh.n_tets,
        "radial start K̄/maxK/C̄": radial_s,
        "harmonic start inv": res.summary_start["n_inverted"],
        "inv after": res.n_inverted_after,
        "folded after": res.folded_boundary_after,
        "injective": res.injective,
        "K̄/maxK/C̄": format_value(res.summary),
        "area share min (sphere map → relaxed)": _share(res.stages.get("sphere_relax")),
        "refined": sum(r["new_vertices"] for r in res.stages.get("refine_inverted", [])),
        "steps (held + sliding)": f"{res.stages.get('optimize_held', {}).get('steps', 0)} + {res.optimize.steps}",
        "stage s": " ".join(
            f"{k} {v['seconds']:.0f}" for k, v in res.stages.items() if isinstance(v, dict) and "seconds" in v
        ),
        "mesh s": round(t_mesh, 1),
        "parametrize s": round(time.perf_counter() - t1, 1),
        "peak GB (process)": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2),
    }


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_write_results_flag(ap)
    ap.add_argument("--max-steps", type=int, default=100, help="optimizer steps after untangling")
    ap.add_argument("--target-tets", type=int, default=20000, help="surfaces: tets of the volume mesh (±5%%)")
    ap.add_argument("--edge", type=float, default=0.04, help="surfaces: first edge length / bbox diagonal")
    ap.add_argument("--only", nargs="*", help="substrings of the shape names to run")
    ap.add_argument("--solver", default=None, help="optimizer after untangling (default: parametrize's, newton)")
    ap.add_argument(
        "--boundary", default=None, help="fixed or sphere (default: sphere; with newton: held, then sliding)"
    )
    ap.add_argument("--newton-hessian", default=None, help="full or tet (default: parametrize's); see OptimizeOptions")
    ap.add_argument("--compile-report", action="store_true", help="print the XLA programs compiled and their seconds")
    ap.add_argument("--verbose", action="store_true", help="progress lines of each run on stderr")
    from voldist_jax.app import MESHERS

    ap.add_argument("--mesher", default="auto", choices=tuple(MESHERS), help="surfaces (default auto)")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"data not found under {DATA} (set VOLDIST_DATA)", file=sys.stderr)
        return 2
    compiles: list[tuple[str, float]] = []
    if args.compile_report:
        import logging
        import re

        class _Compiles(logging.Handler):
            def emit(self, record):
                m = re.search(r"Finished XLA compilation of (.*) in ([0-9.e+-]+) sec", record.getMessage())
                if m:
                    compiles.append((m.group(1), float(m.group(2))))

        jax.config.update("jax_log_compiles", True)
        logging.getLogger("jax").addHandler(_Compiles())
        logging.getLogger("jax").setLevel(logging.DEBUG)
        logging.getLogger("jax").propagate = False
    names = [n for n in TETS + SURFACES if not args.only or any(o in n for o in args.only)]
    rows = []
    for n in names:
        r = row(
            n,
            args.max_steps,
            args.target_tets,
            args.edge,
            args.solver,
            args.boundary,
            args.verbose,
            args.mesher,
            args.newton_hessian,
        )
        rows.append(r)
        print(r, flush=True)
    keys = [k for k in next((r for r in rows if "error" not in r), {"shape": 0})]
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        if "error" in r:
            print(f"| {r['shape']} | error: {r['error']} |" + " |" * (len(keys) - 2))
        else:
            print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    if args.compile_report:
        print(f"XLA compilation: {len(compiles)} programs, {sum(t for _, t in compiles):.1f} s")
        by_name: dict[str, list[float]] = {}
        for name, t in compiles:
            by_name.setdefault(name, []).append(t)
        top = sorted(by_name.items(), key=lambda kv: -sum(kv[1]))[:15]
        for name, ts in top:
            print(f"  {sum(ts):6.2f} s  {len(ts):3d}×  {name}")
    if args.write_results:
        table = [
            [r["shape"], f"error: {r['error']}"] + [None] * (len(keys) - 2) if "error" in r else [r[k] for k in keys]
            for r in rows
        ]
        notes = [
            f"max steps {args.max_steps}, target tets {args.target_tets} (surfaces), mesher {args.mesher}; "
            "times include compilation"
        ]
        if args.compile_report:
            notes.append(f"XLA compilation: {len(compiles)} programs, {sum(t for _, t in compiles):.1f} s")
        write_results("parametrize", keys, table, notes)
    ok = [r for r in rows if "error" not in r]
    return 0 if all(r["injective"] for r in ok) else 1


if __name__ == "__main__":
    sys.exit(main())
