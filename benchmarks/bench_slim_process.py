"""Whole process against whole process: ``voldist optimize --solver newton`` vs a Python process running libigl SLIM.

The problem is bench_slim.py's: the volume-weighted symmetric Dirichlet energy of cube_mesh(n) → ball
(``cube_ball_map``), boundary fixed, scored for both by one NumPy function (bench_slim.SDEnergy,
J divided by the start's mean scale). The two meshes are written once (untimed) as .vtu files.

- **Ours**: ``voldist optimize SOURCE INIT --out O --json J --energy symmetric_dirichlet --level tet
  --solver newton --quiet`` as a subprocess; its wall time from spawn to exit (imports, reading,
  the measures before and after, writing the outputs, all included). Run twice: the first run fills
  JAX's persistent compilation cache (``$VOLDIST_CACHE``), the second is what a user sees from then on.
- **SLIM**: a subprocess that imports igl, numpy and meshio, reads the same two files, runs
  ``igl.slim_precompute`` (soft_p = 1e8, so the boundary stays within ~1e-6) and ``slim_solve(data, 1)``
  until an iteration lowers the energy by less than 1e-7 relative (or ``--iters``). After each iteration
  it scores the iterate with the boundary put back at its start positions; that scoring is subtracted
  from its times. SLIM's time is from spawn to the first iterate within 1e-5 (relative) of SLIM's own
  final energy.

Ours passes when its final energy is within 1e-5 of SLIM's final energy (or below it) and its whole
process took no longer than SLIM's (n = 12), at most half of it (n = 24), or 0.3 of it (n = 36, 280k tets).
Both processes' peak resident memory is reported.

    .venv/bin/python benchmarks/bench_slim_process.py              # n = 12 and 24
    .venv/bin/python benchmarks/bench_slim_process.py --n 24 36    # at scale
    .venv/bin/python benchmarks/bench_slim_process.py --n 12 --lbfgs   # also the L-BFGS default, for reference
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import add_write_results_flag, write_results

SLIM_CHILD = r"""
import sys, time, json
t_start = time.time()
import numpy as np, meshio, igl
src, init, iters = sys.argv[1], sys.argv[2], int(sys.argv[3])
m = meshio.read(src)
x = m.points.astype(np.float64)
tets = m.cells_dict["tetra"].astype(np.int64)
y0 = meshio.read(init).points.astype(np.float64)
faces = np.sort(tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3), axis=1)
uf, cnt = np.unique(faces, axis=0, return_counts=True)
bnd = np.unique(uf[cnt == 1])
dm = np.swapaxes(x[tets][:, 1:] - x[tets][:, :1], 1, 2)
vol = np.abs(np.linalg.det(dm)) / 6
scale = (abs(np.sum(np.linalg.det(np.swapaxes(y0[tets][:, 1:] - y0[tets][:, :1], 1, 2)))) / 6 / vol.sum()) ** (1 / 3)
data = igl.slim_precompute(np.asfortranarray(x * scale), np.asfortranarray(tets, dtype=np.int32), np.asfortranarray(y0),
                           igl.MappingEnergyType.SYMMETRIC_DIRICHLET, np.ascontiguousarray(bnd, dtype=np.int32),
                           np.asfortranarray(y0[bnd]), 1e8)
rows, spent, e_prev, dm_inv = [], 0.0, None, None
for i in range(1, iters + 1):
    y = np.array(igl.slim_solve(data, 1))
    t_iter = time.time()
    t0 = time.perf_counter()  # scoring, not SLIM's work: subtracted
    if dm_inv is None:
        dm_inv = np.linalg.inv(dm)
    ys = y.copy(); ys[bnd] = y0[bnd]
    j = (np.swapaxes(ys[tets][:, 1:] - ys[tets][:, :1], 1, 2) @ dm_inv) / scale
    s = np.linalg.svd(j, compute_uv=False)
    ok = (np.linalg.det(j) > 0) & (s[:, 2] > 0)
    s = np.where(ok[:, None], s, 1.0)
    e = float(np.sum(vol * np.where(ok, np.sum(s**2 + s**-2, axis=1), np.inf)) / vol.sum())
    rows.append({"iter": i, "t": t_iter - spent, "energy": e, "bnd_disp": float(np.max(np.abs(y[bnd] - y0[bnd])))})
    spent += time.perf_counter() - t0
    if e_prev is not None and e_prev - e <= 1e-7 * abs(e):
        break
    e_prev = e
print(json.dumps({"t_start": t_start, "rows": rows}))
"""


def run_peak(cmd, env):
    """Run ``cmd``; return (returncode, stdout, stderr, peak resident memory in MiB).

    The peak is the child's VmHWM from /proc, read every 50 ms until it exits (the last read is within
    50 ms of its end; the peak only grows)."""
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = 0.0
    status = Path(f"/proc/{p.pid}/status")
    out: list[str] = []
    import threading

    reader = threading.Thread(target=lambda: out.extend(p.communicate()))
    reader.start()
    while reader.is_alive():
        try:
            for ln in status.read_text().splitlines():
                if ln.startswith("VmHWM:"):
                    peak = max(peak, int(ln.split()[1]) / 1024)
        except (OSError, ValueError):
            pass
        reader.join(0.05)
    return p.returncode, out[0], out[1], peak


def run_ours(src, init, out_dir, solver, env, tag):
    out, js = out_dir / f"ours_{tag}.vtu", out_dir / f"ours_{tag}.json"
    cmd = [sys.executable, "-m", "voldist_jax.app.cli", "optimize", str(src), str(init), "--out", str(out)]
    cmd += ["--json", str(js), "--energy", "symmetric_dirichlet", "--level", "tet", "--solver", solver, "--quiet"]
    t0 = time.time()
    rc, _, err, peak = run_peak(cmd, env)
    wall = time.time() - t0
    if rc != 0:
        sys.exit(f"voldist optimize failed (rc {rc}):\n{err[-3000:]}")
    rep = json.loads(js.read_text())
    rep["peak_mib"] = peak
    return wall, rep, out


def run_slim(src, init, iters, env):
    t_spawn = time.time()
    rc, stdout, err, peak = run_peak([sys.executable, "-c", SLIM_CHILD, str(src), str(init), str(iters)], env)
    if rc != 0:
        sys.exit(f"SLIM process failed (rc {rc}):\n{err[-3000:]}")
    res = json.loads(stdout.strip().splitlines()[-1])
    for r in res["rows"]:
        r["seconds"] = r["t"] - t_spawn
    return res["rows"], res["t_start"] - t_spawn, peak


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[12, 24])
    ap.add_argument("--iters", type=int, default=200, help="SLIM's iteration cap (it stops at 1e-7 relative first)")
    ap.add_argument("--lbfgs", action="store_true", help="also run the default L-BFGS solver (one warm run)")
    add_write_results_flag(ap)
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import jax

    jax.config.update("jax_enable_x64", True)
    from bench_slim import SDEnergy

    import voldist_jax as vj

    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    print(f"machine: {cpu}, {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f}")
    from voldist_jax.optim.newton import linear_solver_name

    print(f"newton's linear solver here: {linear_solver_name()}")
    tmp = Path(tempfile.mkdtemp(prefix="bench_slim_process_"))
    env = dict(os.environ, VOLDIST_CACHE=str(tmp / "cache"))
    summary = []
    for n in a.n:
        mesh = vj.cube_mesh(n)
        y0 = vj.cube_ball_map(mesh.points)
        src, init = tmp / f"cube{n}.vtu", tmp / f"ball{n}.vtu"
        vj.write_mesh(src, mesh.points, mesh.tets)
        vj.write_mesh(init, y0, mesh.tets)
        scale = (abs(vj.signed_volumes(y0, mesh.tets).sum()) / mesh.volumes.sum()) ** (1 / 3)
        score = SDEnergy(mesh, scale)
        print(f"\ncube_mesh({n}): {mesh.n_tets} tets, {mesh.n_vertices} vertices; E(start) = {score(y0):.10g}")
        rows, t_imp, slim_peak = run_slim(src, init, a.iters, env)
        e_s = rows[-1]["energy"]
        t_s = next(r["seconds"] for r in rows if r["energy"] <= e_s * (1 + 1e-5))
        i_s = next(r["iter"] for r in rows if r["energy"] <= e_s * (1 + 1e-5))
        print(
            f"SLIM: {len(rows)} iterations, final E {e_s:.10g} (boundary put back; it moved by at most "
            f"{rows[-1]['bnd_disp']:.1e}); within 1e-5 at iteration {i_s}: {t_s:.2f} s from spawn "
            f"(interpreter start {t_imp:.2f} s), last iteration at {rows[-1]['seconds']:.2f} s; peak {slim_peak:.0f} MiB"
        )
        res = {"n": n, "tets": mesh.n_tets, "slim_energy": e_s, "slim_seconds": t_s, "slim_iters": i_s}
        res["slim_peak"] = slim_peak
        runs = [("newton", "cold"), ("newton", "warm")] + ([("lbfgs", "warm")] if a.lbfgs else [])
        for solver, tag in runs:
            if solver == "lbfgs":
                run_ours(src, init, tmp, solver, env, f"{n}_{solver}_fill")  # fill the cache first
            wall, rep, out = run_ours(src, init, tmp, solver, env, f"{n}_{solver}_{tag}")
            e_o = score(vj.read_mesh(out).points)
            ok = e_o <= e_s * (1 + 1e-5)
            print(
                f"ours ({solver}, {tag} compile cache): {wall:.2f} s whole process ({rep['seconds']:.2f} s in optimize_map), "
                f"{rep['steps']} steps, final E {e_o:.10g} ({'reaches' if ok else 'does NOT reach'} SLIM's within 1e-5); "
                f"ratio to SLIM {wall / t_s:.2f}; peak {rep['peak_mib']:.0f} MiB"
            )
            res[f"{solver}_{tag}"] = {
                "seconds": wall, "energy": e_o, "steps": rep["steps"], "reaches": bool(ok), "peak": rep["peak_mib"]
            }  # fmt: skip
        summary.append(res)
    print(
        "\n| n | tets | SLIM: E, iterations, whole process | newton: E, steps, cold / warm cache | warm / SLIM | peak MiB: SLIM / ours |"
    )
    print("|---|---|---|---|---|---|")
    table = []
    for r in summary:
        c, w = r["newton_cold"], r["newton_warm"]
        table.append(
            (
                r["n"],
                f"{r['tets']:,}",
                f"{r['slim_energy']:.7g}, {r['slim_iters']}, {r['slim_seconds']:.2f} s",
                f"{w['energy']:.7g}, {w['steps']}, {c['seconds']:.2f} s / {w['seconds']:.2f} s",
                f"{w['seconds'] / r['slim_seconds']:.2f}",
                f"{r['slim_peak']:.0f} / {w['peak']:.0f}",
            )
        )
        print(
            f"| {r['n']} | {r['tets']:,} | {r['slim_energy']:.7g}, {r['slim_iters']}, {r['slim_seconds']:.2f} s | "
            f"{w['energy']:.7g}, {w['steps']}, {c['seconds']:.2f} s / {w['seconds']:.2f} s | "
            f"{w['seconds'] / r['slim_seconds']:.2f} | {r['slim_peak']:.0f} / {w['peak']:.0f} |"
        )
    if a.write_results:
        headers = (
            "n",
            "tets",
            "SLIM: E, iterations, whole process",
            "Newton: E, steps, cold / warm cache",
            "warm / SLIM",
            "peak MiB: SLIM / ours (warm)",
        )
        notes = (
            f"Newton's linear solver: {linear_solver_name()}; whole processes from spawn to exit; targets: "
            "warm / SLIM ≤ 1 at n = 12, ≤ 0.5 at n = 24, ≤ 0.3 at n = 36",
            "peak MiB: the child process's peak resident memory (VmHWM)",
        )
        write_results("slim_process", headers, table, notes)


if __name__ == "__main__":
    main()
