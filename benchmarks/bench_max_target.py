"""``target='max'`` (issue 32 item 6): the p-norm stages against the mean-optimal map, side by side.

Waves: the held-out wave D_{A,ω} (A = 0.1, ω = 5) at two edge lengths, its radial ball map, boundary fixed,
all-boundary tets split, level ``both``: L-BFGS (300 steps) and Newton with ``target='mean'``, and Newton with
``target='max'`` (its ``target_max`` report gives the mean-optimal map of the same run, then each p). Shapes
(``--shapes``): closed surfaces meshed to ``--target-tets`` (topology kept), ``parametrize`` with
``target='max'``: the mean-optimal figures of its sliding stage and the kept map's. Each configuration runs once
after a warm-up run of the first wave (compiles); the seconds include the mean stage.

    .venv/bin/python benchmarks/bench_max_target.py [--edges 0.08 0.075] [--write-results]
    .venv/bin/python benchmarks/bench_max_target.py --edges --shapes sumner-cat/cat-01.obj ... [--target-tets 8000]

Data (shapes): ``$VOLDIST_DATA`` or ``../shared/data``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import jax
from _results import add_write_results_flag, write_results

jax.config.update("jax_enable_x64", True)

import voldist_jax as vj

DATA = Path(os.environ.get("VOLDIST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
QUIET = dict(progress=lambda s: None)


def row(case, tets, how, s, seconds=None, p="—"):
    sec = "—" if seconds is None else f"{seconds:.1f}"
    return (case, tets, how, p, f"{s['K_mean']:.4f}", f"{s['K_max']:.4g}", f"{s['C_mean']:.4f}", sec)


def waves(edges, max_p, per_p, out):
    for i, edge in enumerate(edges):
        mesh = vj.wave_mesh([(0.1, 5)], edge_length=edge, resolution=4)
        y0 = vj.ball_map(mesh)
        kw = dict(level="both", split_boundary_tets=True, boundary="fixed", **QUIET)
        if i == 0:
            vj.optimize_map(mesh, y0, target="max", max_p=4, max_steps_per_p=3, max_steps=3, **kw)  # compile
        case = f"wave A 0.1 ω 5, edge {edge:g}"
        for how, extra in (("L-BFGS, mean", dict(solver="lbfgs", max_steps=300)),
                           ("Newton, mean", dict(solver="newton", max_steps=300)),
                           ("Newton, max", dict(solver="newton", max_steps=300, target="max", max_p=max_p,
                                                max_steps_per_p=per_p))):  # fmt: skip
            t = time.perf_counter()
            r = vj.optimize_map(mesh, y0, **extra, **kw)
            sec = time.perf_counter() - t
            s = vj.measure(r.mesh, r.points).summary
            tets = r.mesh.n_tets
            if r.target_max is not None:
                for st in r.target_max["stages"]:
                    out.append(row(case, tets, "  stage", st, p=st["p"]))
                out.append(row(case, tets, how, s, sec, f"kept {r.target_max['kept']}"))
            else:
                out.append(row(case, tets, how, s, sec))
            print(" | ".join(map(str, out[-1])), flush=True)


def shapes(rels, target_tets, max_p, per_p, mesher, out):
    from voldist_jax.app import MESHERS
    from voldist_jax.geometry import mesh_surface_keeping_topology
    from voldist_jax.parametrization import PARAMETRIZE_OPTIMIZE as popt

    for rel in rels:
        mesh, _, _ = mesh_surface_keeping_topology(
            DATA / "surfaces" / rel, 0.04, target_tets=target_tets, meshers=MESHERS[mesher]
        )
        t = time.perf_counter()
        opt = vj.OptimizeOptions.from_kwargs(popt, target="max", max_p=max_p, max_steps_per_p=per_p)
        res = vj.parametrize(mesh, optimize=opt, **QUIET)
        sec = time.perf_counter() - t
        tm = res.optimize.target_max  # None where the sliding stage was rejected and the held map kept
        case = Path(rel).stem + ("" if res.injective else " (NOT injective)")
        if tm is not None:
            out.append(row(case, res.mesh.n_tets, "parametrize, mean-optimal", tm["mean_optimal"]))
            print(" | ".join(map(str, out[-1])), flush=True)
        how = "parametrize, max" if tm is not None else "parametrize (held map kept: no max stages)"
        out.append(row(case, res.mesh.n_tets, how, res.summary, sec, f"kept {tm['kept']}" if tm else "—"))
        print(" | ".join(map(str, out[-1])), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--edges", type=float, nargs="*", default=[0.08, 0.075])
    ap.add_argument("--shapes", nargs="*", default=[])
    ap.add_argument("--target-tets", type=int, default=8000)
    ap.add_argument("--mesher", default="tetgen", help="shapes: as fig6's config (TetGen reaches the count)")
    ap.add_argument("--max-p", type=int, default=32)
    ap.add_argument("--steps-per-p", type=int, default=40)
    add_write_results_flag(ap)
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs")
    out: list = []
    waves(a.edges, a.max_p, a.steps_per_p, out)
    shapes(a.shapes, a.target_tets, a.max_p, a.steps_per_p, a.mesher, out)
    head = ("case", "tets", "run", "p", "K̄", "max K", "C̄", "seconds")
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in out:
        print("| " + " | ".join(map(str, r)) + " |")
    if a.write_results:
        notes = [
            f"max_p {a.max_p}, {a.steps_per_p} Newton steps per p; K̄, max K, C̄: vj.measure of the map (Eq. 15 "
            "vertex Jacobians); a stage row: the figures after that p (the optimizer's monitor)",
            "the goal of issue 32 item 6 on the wave: max K ≤ 10 with K̄ ≤ 1.5",
        ]
        name = "max_target" if not a.shapes else "max_target_shapes"
        write_results(name, head, out, notes)


if __name__ == "__main__":
    main()
