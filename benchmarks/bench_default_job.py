"""ΣK + λC (Eq. 28) on the README's main job: projected Newton (the default) against L-BFGS, side by side.

The job of ``configs/default.yaml``: the shipped wave mesh (A = 0.1, ω = 10, edge 0.08), its radial
ball map (Eq. 24), ``K+lambda*C_smooth`` at level ``both``, boundary fixed, all-boundary tets split.
Each solver runs twice in this process (the first run compiles); the second run's history gives
the steps and seconds at which K̄ (the vertex mean of K, Eq. 26) first falls below each threshold.

    .venv/bin/python benchmarks/bench_default_job.py                    # 300 L-BFGS steps, 60 Newton steps
    .venv/bin/python benchmarks/bench_default_job.py --lbfgs-steps 100 --newton-steps 30
    .venv/bin/python benchmarks/bench_default_job.py --wave 0.1 5 --thresholds 1.40 1.36 1.35 1.34  # held out
"""

from __future__ import annotations

import argparse
import os

import jax
from _results import add_write_results_flag, write_results

jax.config.update("jax_enable_x64", True)

import voldist_jax as vj


def run(mesh, y0, solver, steps):
    kw = dict(solver=solver, max_steps=steps, level="both", split_boundary_tets=True, report_every=1)
    vj.optimize_map(mesh, y0, progress=lambda s: None, **kw)  # compile
    return vj.optimize_map(mesh, y0, progress=lambda s: None, **kw)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lbfgs-steps", type=int, default=300)
    ap.add_argument("--newton-steps", type=int, default=60)
    ap.add_argument("--thresholds", type=float, nargs="+", default=[1.60, 1.55, 1.52, 1.50, 1.497, 1.495])
    ap.add_argument(
        "--wave", type=float, nargs=2, metavar=("A", "OMEGA"), default=None,
        help="another wave domain D_{A,ω} (a held-out job; results go to default_job_wave_A_OMEGA.md)",
    )  # fmt: skip
    add_write_results_flag(ap)
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs")
    amp, omega = a.wave or (0.1, 10)
    mesh = vj.wave_mesh([(amp, omega)], edge_length=0.08, resolution=4)
    print(f"wave A={amp:g}, ω={omega:g}: {mesh.n_tets} tets")
    y0 = vj.ball_map(mesh)
    res = {s: run(mesh, y0, s, n) for s, n in (("lbfgs", a.lbfgs_steps), ("newton", a.newton_steps))}
    for s, r in res.items():
        h = r.history
        print(
            f"{s}: {r.steps} steps, {r.seconds:.1f} s, {r.message}; E {r.energy_before:.6g} → {r.energy_after:.6g}; K̄ {h[0]['K_mean']:.4f} → {h[-1]['K_mean']:.4f}, "
            f"max K {h[-1]['K_max']:.4g}, inverted {r.n_inverted_after}"
        )
    print("\n| K̄ reached | L-BFGS: step, seconds | Newton: step, seconds |")
    print("|---|---|---|")
    table = []
    for k in a.thresholds:
        cells = []
        for s in ("lbfgs", "newton"):
            row = next((h for h in res[s].history if h["K_mean"] <= k), None)
            cells.append("not reached" if row is None else f"{row['step']}, {row['seconds']:.1f} s")
        print(f"| {k} | {cells[0]} | {cells[1]} |")
        table.append((k, *cells))
    if a.write_results:
        notes = [
            f"{s}: {r.steps} steps, {r.seconds:.1f} s, final energy {r.energy_after:.6g}, K̄ {r.history[-1]['K_mean']:.4f}, "
            f"max K {r.history[-1]['K_max']:.4g}, inverted {r.n_inverted_after}"
            for s, r in res.items()
        ]
        notes.insert(0, f"wave A={amp:g}, ω={omega:g}, edge 0.08: {mesh.n_tets} tets before the boundary-tet split")
        notes.append("each solver's second run in one process (the first compiles); K̄: the history's vertex mean of K")
        name = "default_job" if a.wave is None else f"default_job_wave_{amp:g}_{omega:g}"
        write_results(name, ("K̄ reached", "L-BFGS: step, seconds", "Newton: step, seconds"), table, notes)


if __name__ == "__main__":
    main()
