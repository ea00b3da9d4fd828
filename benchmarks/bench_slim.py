"""Symmetric Dirichlet minimization: voldist_jax.optimize_map (L-BFGS, tet level) vs libigl SLIM.

Both start from the same inversion-free map of ``cube_mesh(n)`` (default: the cube → ball map
``cube_ball_map``; ``--start perturb`` instead jitters the interior vertices of the identity),
keep the boundary vertices at their start positions, and minimize the volume-weighted symmetric
Dirichlet energy. One common NumPy function, :func:`sd_energy`, scores every iterate of both:

    E(y) = Σ_τ vol(τ) SD(df_τ / s) / Σ_τ vol(τ),   SD(J) = Σ_i σ_i² + σ_i⁻²  (+inf if det ≤ 0),

with s = (vol(y0) / vol(x))^(1/3) the start map's mean linear scale. This is exactly what
optimize_map(energy="symmetric_dirichlet", level="tet") minimizes (it divides the map by s). To
make SLIM minimize the same function, its rest mesh is the source scaled by s (then SLIM's
Jacobian is df/s); the minimizer is the same map y. SLIM's boundary is a soft constraint
(soft_p), so the script reports how far it moved.

Wall time: ours is optimize_map's own ``history[i]['seconds']`` (report_every=1: each row also
evaluates the monitor, and step 1 includes JIT compilation; the total without per-step
reporting is measured in a second run). SLIM's is the sum of the slim_solve(data, 1) calls after
slim_precompute (the precompute time is printed and included in SLIM's time axis). Energy
evaluation for the table is outside SLIM's timed region.

    .venv/bin/python benchmarks/bench_slim.py                # n=12 (10k tets), 300 L-BFGS steps, 40 SLIM iters
    .venv/bin/python benchmarks/bench_slim.py --quick        # n=6, 60 steps, 15 iters (< 1 min)
    .venv/bin/python benchmarks/bench_slim.py --png /tmp/slim.png --json /tmp/slim.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
from _results import add_write_results_flag, write_results

jax.config.update("jax_enable_x64", True)

import numpy as np

from voldist_jax import (
    cube_ball_map,
    cube_mesh,
    optimize_map,
    signed_volumes,
)


# ============================================================================ common energy (NumPy)
class SDEnergy:
    """E(y) = Σ vol SD(J/s) / Σ vol with J = Ds Dm⁻¹ per tet (NumPy, float64)."""

    def __init__(self, mesh, scale):
        x = mesh.points.astype(np.float64)
        xt = x[mesh.tets]
        dm = np.swapaxes(xt[:, 1:] - xt[:, :1], 1, 2)
        self.dm_inv = np.linalg.inv(dm)
        self.vol = np.abs(np.linalg.det(dm)) / 6.0
        self.tets = mesh.tets
        self.scale = float(scale)

    def __call__(self, y):
        yt = np.asarray(y, dtype=np.float64)[self.tets]
        j = (np.swapaxes(yt[:, 1:] - yt[:, :1], 1, 2) @ self.dm_inv) / self.scale
        det = np.linalg.det(j)
        s = np.linalg.svd(j, compute_uv=False)
        ok = (det > 0) & (s[:, 2] > 0)
        s = np.where(ok[:, None], s, 1.0)
        sd = np.where(ok, np.sum(s**2 + s**-2, axis=1), np.inf)
        return float(np.sum(self.vol * sd) / np.sum(self.vol))


def mean_scale(mesh, y):
    return (abs(signed_volumes(y, mesh.tets).sum()) / mesh.volumes.sum()) ** (1.0 / 3.0)


def make_start(mesh, kind, seed=0):
    if kind == "ball":
        return cube_ball_map(mesh.points)
    rng = np.random.default_rng(seed)
    h = 2.0 / round(mesh.n_vertices ** (1 / 3) - 1)
    y = mesh.points.copy()
    free = ~mesh.is_boundary_vertex
    y[free] += rng.uniform(-0.2 * h, 0.2 * h, size=(free.sum(), 3))
    return y


# ============================================================================ runs
def run_ours(mesh, y0, steps, energy_fn, bnd, log):
    rows = []
    res = optimize_map(
        mesh, y0, energy="symmetric_dirichlet", level="tet", solver="lbfgs", max_steps=steps, report_every=1
    )
    # optimize_map's history has no iterates, so re-derive E at the end only; per-row energy is its own
    # objective, which equals E (same formula, scale from the same start) -- checked below on the result.
    for h in res.history:
        rows.append({"iter": h["step"], "seconds": h["seconds"], "energy": h["energy"], "n_inverted": h["n_inverted"]})
    e_common = energy_fn(res.points)
    log(f"ours: {res.steps} steps, {res.message}; objective {res.energy_after:.10g}, common E {e_common:.10g}")
    info = {
        "steps": res.steps,
        "accepted_steps": res.accepted_steps,
        "converged": res.converged,
        "message": res.message,
        "total_seconds": res.seconds,
        "energy_after_own": res.energy_after,
        "energy_after_common": e_common,
        "n_inverted": int(np.sum(signed_volumes(res.points, mesh.tets) <= 0)),
        "boundary_max_disp": float(np.max(np.abs(res.points[bnd] - y0[bnd]))) if bnd.size else 0.0,
        "own_vs_common_rel_diff": abs(res.energy_after - e_common) / e_common,
    }
    # the same run without per-step reporting: the optimizer's own wall time for `steps` steps
    t0 = time.perf_counter()
    res2 = optimize_map(
        mesh, y0, energy="symmetric_dirichlet", level="tet", solver="lbfgs", max_steps=steps, report_every=10**9
    )
    info["total_seconds_no_reporting"] = time.perf_counter() - t0
    info["steps_no_reporting"] = res2.steps
    info["energy_no_reporting"] = energy_fn(res2.points)
    return rows, info, res.points


def run_slim(mesh, y0, iters, energy_fn, bnd, scale, soft_p, log):
    import igl

    V = np.asfortranarray(mesh.points * scale, dtype=np.float64)  # rest scaled: SLIM's J = df / s
    T = np.asfortranarray(mesh.tets, dtype=np.int32)
    V0 = np.asfortranarray(y0, dtype=np.float64)
    b = np.ascontiguousarray(bnd, dtype=np.int32)
    bc = np.asfortranarray(y0[bnd], dtype=np.float64)
    et = igl.MappingEnergyType.SYMMETRIC_DIRICHLET
    tried = "igl.slim_precompute(V, T, V0, igl.MappingEnergyType.SYMMETRIC_DIRICHLET, b, bc, soft_p)"
    t0 = time.perf_counter()
    try:
        data = igl.slim_precompute(V, T, V0, et, b, bc, soft_p)
    except Exception as e:
        return None, {"error": f"{tried} failed: {type(e).__name__}: {e}"}, None
    t_pre = time.perf_counter() - t0
    n0 = int(np.sum(signed_volumes(y0, mesh.tets) <= 0))
    rows = [
        {
            "iter": 0,
            "seconds": t_pre,
            "energy": energy_fn(y0),
            "energy_snapped": energy_fn(y0),
            "n_inverted": n0,
            "n_inverted_snapped": n0,
            "boundary_max_disp": 0.0,
        }
    ]
    elapsed = t_pre
    y = y0
    for i in range(1, iters + 1):
        t0 = time.perf_counter()
        y = np.array(igl.slim_solve(data, 1))
        elapsed += time.perf_counter() - t0
        ys = y.copy()
        ys[bnd] = y0[bnd]  # the same iterate with the boundary put back: a fixed-boundary map
        rows.append(
            {
                "iter": i,
                "seconds": elapsed,
                "energy": energy_fn(y),
                "energy_snapped": energy_fn(ys),
                "n_inverted": int(np.sum(signed_volumes(y, mesh.tets) <= 0)),
                "n_inverted_snapped": int(np.sum(signed_volumes(ys, mesh.tets) <= 0)),
                "boundary_max_disp": float(np.max(np.abs(y[bnd] - y0[bnd]))),
            }
        )
    info = {
        "precompute_seconds": t_pre,
        "total_seconds": elapsed,
        "iters": iters,
        "energy_after_common": rows[-1]["energy"],
        "energy_after_snapped": rows[-1]["energy_snapped"],
        "n_inverted_snapped": rows[-1]["n_inverted_snapped"],
        "n_inverted": rows[-1]["n_inverted"],
        "max_inverted_any_iter": max(r["n_inverted"] for r in rows),
        "boundary_max_disp": rows[-1]["boundary_max_disp"],
        "boundary_max_disp_any_iter": max(r["boundary_max_disp"] for r in rows),
        "soft_p": soft_p,
        "call": tried,
    }
    log(f"SLIM: precompute {t_pre:.3f}s, {iters} iters, {elapsed:.3f}s total, E {rows[-1]['energy']:.10g}")
    return rows, info, y


def time_to_reach(rows, target):
    for r in rows:
        if r["energy"] <= target:
            return r["seconds"], r["iter"]
    return None, None


def _sample(rows, k):
    """About k rows, geometrically spaced in iteration, always with the first and last."""
    if len(rows) <= k:
        return rows
    idx = sorted({0, len(rows) - 1, *np.unique(np.geomspace(1, len(rows) - 1, k - 1).astype(int)).tolist()})
    return [rows[i] for i in idx]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=None, help="cube_mesh(n): 6 n³ tets (default 12; 6 with --quick)")
    ap.add_argument("--steps", type=int, default=None, help="L-BFGS steps for optimize_map (default 300; 60 quick)")
    ap.add_argument("--iters", type=int, default=None, help="SLIM iterations (default 40; 15 quick)")
    ap.add_argument("--start", choices=["ball", "perturb"], default="ball")
    ap.add_argument(
        "--soft-p",
        type=float,
        nargs="+",
        default=[1e5, 1e8],
        help="SLIM soft boundary penalties, one SLIM run each (default 1e5 1e8)",
    )
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--png", default="/tmp/bench_slim.png")
    ap.add_argument("--json", default=None)
    ap.add_argument("--rows", type=int, default=25, help="rows printed per method (sampled; all go to --json)")
    add_write_results_flag(ap)
    a = ap.parse_args(argv)
    n = a.n or (6 if a.quick else 12)
    steps = a.steps or (60 if a.quick else 300)
    iters = a.iters or (15 if a.quick else 40)
    log = lambda s: print(s, file=sys.stderr, flush=True)

    mesh = cube_mesh(n)
    y0 = make_start(mesh, a.start)
    vol0 = signed_volumes(y0, mesh.tets)
    if np.any(vol0 <= 0):
        sys.exit(f"start map inverts {int(np.sum(vol0 <= 0))} tets; choose another start")
    bnd = mesh.boundary_vertices
    scale = mean_scale(mesh, y0)
    energy_fn = SDEnergy(mesh, scale)
    e0 = energy_fn(y0)
    cpu = next(
        (ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
        platform.processor(),
    )
    print(f"machine: {cpu}, {os.cpu_count()} CPUs; jax {jax.__version__} ({jax.devices()[0]}), float64")
    print(
        f"mesh: cube_mesh({n}) {mesh.n_tets} tets, {mesh.n_vertices} vertices ({bnd.size} boundary, fixed; "
        f"{mesh.all_boundary_tets.size} tets have 4 boundary vertices); start: {a.start}, all {mesh.n_tets} tets positive "
        f"(min vol ratio {np.min(vol0 / mesh.volumes):.3g}); scale s = {scale:.6f}; E(start) = {e0:.10g} (identity = 6)"
    )

    ours_rows, ours_info, y_ours = run_ours(mesh, y0, steps, energy_fn, bnd, log)
    slims = []
    for sp in a.soft_p:
        slims.append((sp, *run_slim(mesh, y0, iters, energy_fn, bnd, scale, sp, log)))

    print()
    print(
        f"(a) voldist_jax optimize_map(energy='symmetric_dirichlet', level='tet', solver='lbfgs', max_steps={steps}, report_every=1)"
    )
    print(f"{'step':>6} {'seconds':>9} {'E':>16} {'inverted':>8}")
    for r in _sample(ours_rows, a.rows):
        print(f"{r['iter']:>6} {r['seconds']:>9.3f} {r['energy']:>16.10f} {r['n_inverted']:>8}")
    oi = ours_info
    print(
        f"  result: {oi['steps']} steps ({oi['accepted_steps']} accepted), {oi['message']}; common E {oi['energy_after_common']:.10f} "
        f"(own objective differs by {oi['own_vs_common_rel_diff']:.1e} rel); tets inverted: {oi['n_inverted']}; "
        f"boundary max displacement: {oi['boundary_max_disp']:.3g}"
    )
    print(
        f"  optimize_map total {oi['total_seconds']:.2f}s with per-step reporting; {oi['total_seconds_no_reporting']:.2f}s "
        f"without (incl. setup + JIT compile; {oi['steps_no_reporting']} steps, E {oi['energy_no_reporting']:.10f})"
    )
    if len(ours_rows) > 2:
        print(
            f"  steps 1-2 finished at {ours_rows[2]['seconds']:.2f}s (they include JIT compilation); "
            f"steps 2..{ours_rows[-1]['iter']}: {(ours_rows[-1]['seconds'] - ours_rows[2]['seconds']) / max(1, ours_rows[-1]['iter'] - 2) * 1e3:.1f} ms/step "
            "incl. per-step reporting"
        )

    e_o = oi["energy_after_common"]
    table = [
        ("voldist_jax L-BFGS", f"{e_o:.10f}", oi["steps"], f"{oi['total_seconds_no_reporting']:.2f}", oi["n_inverted"])
    ]
    for sp, slim_rows, si, y_slim in slims:
        print()
        if slim_rows is None:
            print(f"(b) libigl SLIM soft_p={sp:g}: FAILED: {si['error']}")
            continue
        print(f"(b) libigl {si['call']} with soft_p={sp:g}, then slim_solve(data, 1) x {iters}")
        print(
            "    E: SLIM's iterate as is (its boundary moves: soft constraint); E bnd fixed: the same iterate with the "
            "boundary vertices put back at the start positions"
        )
        print(
            f"{'iter':>6} {'seconds':>9} {'E':>16} {'E bnd fixed':>16} {'inverted':>8} {'inv (fixed)':>11} {'bnd disp':>9}"
        )
        for r in _sample(slim_rows, a.rows):
            print(
                f"{r['iter']:>6} {r['seconds']:>9.3f} {r['energy']:>16.10f} {r['energy_snapped']:>16.10f} {r['n_inverted']:>8} "
                f"{r['n_inverted_snapped']:>11} {r['boundary_max_disp']:>9.2e}"
            )
        print(
            f"  precompute {si['precompute_seconds']:.3f}s; total {si['total_seconds']:.3f}s; final E {si['energy_after_common']:.10f} "
            f"(boundary put back: {si['energy_after_snapped']:.10f}); tets inverted: final {si['n_inverted']}, max over iterates "
            f"{si['max_inverted_any_iter']}, with boundary put back {si['n_inverted_snapped']}; boundary max displacement: "
            f"final {si['boundary_max_disp']:.3g}, max over iterates {si['boundary_max_disp_any_iter']:.3g}"
        )
        e_s = si["energy_after_snapped"]
        print(
            f"  final E with the boundary fixed: ours {e_o:.10f}  SLIM {e_s:.10f}  (ours - SLIM = {e_o - e_s:+.3e}); "
            f"SLIM as is (boundary moved): {si['energy_after_common']:.10f}"
        )
        best = min(e_o, e_s)
        snapped = [dict(r, energy=r["energy_snapped"]) for r in slim_rows]
        for tol in (1e-2, 1e-3, 1e-4):
            tgt = best + tol * (e0 - best)
            to, io = time_to_reach(ours_rows, tgt)
            ts, is_ = time_to_reach(snapped, tgt)
            f = lambda t, i: "not reached" if t is None else f"{t:7.3f}s (iter {i})"
            print(
                f"  time to close {1 - tol:.2%} of the gap E(start) - best (boundary fixed): ours {f(to, io)}, SLIM {f(ts, is_)}"
            )
        table.append(
            (f"SLIM soft_p={sp:g}", f"{e_s:.10f}", iters, f"{si['total_seconds']:.2f}", si["n_inverted_snapped"])
        )
        d = np.max(np.linalg.norm(y_ours - y_slim, axis=1))
        print(f"  max |y_ours - y_slim| over vertices: {d:.3e}  (mesh spacing {2 / n:.3g})")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
        finals = [e_o] + [si["energy_after_snapped"] for _, rows, si, _ in slims if rows]
        best = min(finals)
        curves = [(ours_rows, "voldist_jax L-BFGS (tet SD)", "-", "energy")]
        for sp, rows, si, _ in slims:
            if rows:
                curves.append((rows, f"SLIM soft_p={sp:g} (as is)", "o-", "energy"))
                curves.append((rows, f"SLIM soft_p={sp:g} (boundary put back)", "x--", "energy_snapped"))
        for rows, lab, mk, key in curves:
            t = np.array([r["seconds"] for r in rows])
            e = np.array([r[key] for r in rows])
            ax[0].plot(t, e, mk, ms=3, label=lab)
            ax[1].semilogy(t, np.maximum(e - best, 1e-14), mk, ms=3, label=lab)
        ax[0].set_xlabel("wall time [s]")
        ax[0].set_ylabel("E = vol-weighted mean symmetric Dirichlet")
        ax[1].set_xlabel("wall time [s]")
        ax[1].set_ylabel("E - best fixed-boundary final E (clipped at 1e-14)")
        for x in ax:
            x.legend(fontsize=7)
            x.grid(alpha=0.3)
        fig.suptitle(f"cube_mesh({n}) {mesh.n_tets} tets, start={a.start}, boundary fixed (SLIM: soft)")
        fig.tight_layout()
        fig.savefig(a.png, dpi=110)
        print(f"wrote {a.png}")
    except Exception as e:
        print(f"plot failed: {type(e).__name__}: {e}")
    if a.write_results:
        headers = ("method", "final E (boundary fixed)", "steps / iterations", "seconds", "inverted")
        notes = (
            f"cube_mesh({n}), {mesh.n_tets} tets, start {a.start}, E(start) = {e0:.10g}; volume-weighted symmetric "
            "Dirichlet; seconds: optimize_map without per-step reporting (compilation included), SLIM's "
            "precompute + iterations",
        )
        write_results("slim", headers, table, notes)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(
                {
                    "n": n,
                    "n_tets": mesh.n_tets,
                    "start": a.start,
                    "scale": scale,
                    "E_start": e0,
                    "ours": {"info": ours_info, "rows": ours_rows},
                    "slim": [{"soft_p": sp, "info": si, "rows": rows} for sp, rows, si, _ in slims],
                },
                fh,
                indent=2,
                default=float,
            )
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
