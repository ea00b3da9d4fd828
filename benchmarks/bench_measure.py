"""Throughput of the distortion measures: JAX (jit, float64) vs a plain NumPy implementation.

For cube meshes of ~10k, ~100k and ~1M tets (``cube_mesh(n, split=6)``, n = 12, 26, 55) and the
smooth map y_i = x_i + 0.1 sin(π x_{i+1}) (det df = 1 + Π(0.1π cos) > 0: no tet inverts) it times

1. JAX measure: ``jit(distortion_fields + summarize)`` — every per-vertex/per-tet field and the
   summary statistics, exactly what :func:`voldist_jax.measure` computes inside JAX;
2. NumPy measure: the same fields and statistics written below with np.linalg (Ds·Dm⁻¹,
   np.add.at ring averages, np.linalg.svd(compute_uv=False)), checked against (1) to ~1e-9;
3. JAX value+grad of Eq. 28, Σ_v K(f,v) + λ C(f,v), w.r.t. all mapped points;
4. the same value+grad written naively (:func:`naive_eq28`: ``jnp.linalg.svd`` and a scatter-add).

Timings are after warm-up (compile excluded and reported separately), block_until_ready,
best of ``--repeats``. Rest-mesh precomputation (JAX ``rest_geometry``, NumPy Dm⁻¹ and ring
weights) is done once outside the timed region for both.

    .venv/bin/python benchmarks/bench_measure.py            # 10k, 100k, 400k, 1M tets (~10 min on 2 cores)
    .venv/bin/python benchmarks/bench_measure.py --linearity   # JAX only, 1M to 10M tets
    .venv/bin/python benchmarks/bench_measure.py --quick    # 10k and 100k only, 2 repeats (< 1 min)
    .venv/bin/python benchmarks/bench_measure.py --json /tmp/bench_measure.json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import resource
import sys
import time

import jax
from _results import add_write_results_flag, write_results

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np

from voldist_jax import (
    cube_mesh,
    distortion_fields,
    rest_geometry,
    summarize,
    vertex_energy,
)

SIZES = {"10k": 12, "100k": 26, "400k": 41, "1M": 55}  # 6 n³ tets: 10368, 105456, 413526, 998250
LINEAR = {"1M": 55, "2M": 70, "5M": 94, "10M": 119}  # --linearity: 998250, 2058000, 4983504, 10110654 tets


def naive_eq28(y, rest):
    """The naive JAX formulation of Eq. 28 (issue 11's baseline): per-tet Jacobians by einsum, the Eq. 15
    ring average by scatter-add, ``jnp.linalg.svd`` (LAPACK) and ``jnp.linalg.det``; Σ_v K + C."""
    jt = jnp.einsum("tja,tjb->tab", y[rest.tets], rest.grads)
    contrib = (rest.w_volume[:, :, None, None] * jt[:, None]).reshape(-1, 3, 3)
    jv = jax.ops.segment_sum(contrib, rest.tets.reshape(-1), num_segments=rest.n_vertices)
    s = jnp.linalg.svd(jv, compute_uv=False)
    d = jnp.linalg.det(jv)
    k = jnp.maximum(d / s[:, 2] ** 3, s[:, 0] ** 3 / d)
    c = jnp.maximum(1.0 / s[:, 2], s[:, 0])
    return jnp.sum(k + c)


def smooth_map(x: np.ndarray) -> np.ndarray:
    """y_i = x_i + 0.1 sin(π x_{i+1}): smooth, nonlinear, orientation-preserving on [-1, 1]³."""
    return x + 0.1 * np.sin(np.pi * np.roll(x, -1, axis=1))


# ============================================================================ NumPy reference
class NumpyRest:
    """Rest-mesh precomputation for the NumPy path (once per mesh, not timed)."""

    def __init__(self, mesh):
        x = mesh.points.astype(np.float64)
        t = mesh.tets
        self.tets = t
        self.n = mesh.n_vertices
        xt = x[t]
        dm = np.swapaxes(xt[:, 1:] - xt[:, :1], 1, 2)  # columns are rest edges
        self.dm_inv = np.linalg.inv(dm)
        vol = np.abs(np.linalg.det(dm)) / 6.0
        self.vol = vol
        ring_vol = np.zeros(self.n)
        np.add.at(ring_vol, t.ravel(), np.repeat(vol, 4))
        self.w = vol[:, None] / ring_vol[t]  # (m, 4) Eq. 15 volume weights, normalized per ring
        self.cell = ring_vol / 8.0  # barycentric cell volumes (Eq. 27)


def _dilatations(sig, det):
    ok = (det > 0) & (sig[:, 2] > 0)
    s = np.where(ok[:, None], sig, 1.0)
    d = np.where(ok, det, 1.0)
    k = np.where(ok, np.maximum(d / s[:, 2] ** 3, s[:, 0] ** 3 / d), np.inf)
    c = np.where(ok, np.maximum(1.0 / s[:, 2], s[:, 0]), np.inf)
    h = np.where(ok, s[:, 0] / s[:, 2], np.inf)
    inv = det <= np.finfo(np.float64).eps ** 0.75 * sig[:, 0] ** 3
    return k, c, h, inv


def numpy_fields(r: NumpyRest, y: np.ndarray) -> dict:
    """Same keys and definitions as voldist_jax._stats.distortion_fields (volume weights, exact σ)."""
    yt = y[r.tets]
    ds = np.swapaxes(yt[:, 1:] - yt[:, :1], 1, 2)
    jt = ds @ r.dm_inv  # (m, 3, 3) per-tet Jacobian (Eq. 14)
    det_t = np.linalg.det(jt)
    contrib = (r.w[:, :, None, None] * jt[:, None]).reshape(-1, 3, 3)
    jv = np.zeros((r.n, 3, 3))
    np.add.at(jv, r.tets.ravel(), contrib)  # Eq. 15 ring average
    det_v = np.linalg.det(jv)
    sig_v = np.linalg.svd(jv, compute_uv=False)
    sig_t = np.linalg.svd(jt, compute_uv=False)
    out = {"sigma_v": sig_v, "det_v": det_v, "sigma_t": sig_t, "det_t": det_t}
    for sfx, s, d in (("v", sig_v, det_v), ("t", sig_t, det_t)):
        out[f"K_{sfx}"], out[f"C_{sfx}"], out[f"H_{sfx}"], out[f"inverted_{sfx}"] = _dilatations(s, d)
    return out


def _np_stats(prefix, f, sfx, weight):
    valid = ~f[f"inverted_{sfx}"] & np.isfinite(f[f"K_{sfx}"]) & np.isfinite(f[f"C_{sfx}"])
    out = {f"n_degenerate{prefix if prefix else '_vertices'}": int(np.sum(~valid & ~f[f"inverted_{sfx}"]))}
    w = np.where(valid, weight, 0.0)
    for q in ("K", "C", "H"):
        v = f[f"{q}_{sfx}"]
        out[f"{q}{prefix}_mean"] = np.sum(w * np.where(valid, v, 0.0)) / np.sum(w)
        out[f"{q}{prefix}_max"] = np.max(np.where(valid, v, -np.inf))
        p = np.nanpercentile(np.where(valid, v, np.nan), [50.0, 99.0])
        out[f"{q}{prefix}_p50"], out[f"{q}{prefix}_p99"] = p[0], p[1]
    for i in range(3):
        out[f"sigma{i + 1}{prefix}_mean"] = np.sum(w * np.where(valid, f[f"sigma_{sfx}"][:, i], 0.0)) / np.sum(w)
    return out


def numpy_summary(r: NumpyRest, f: dict) -> dict:
    out = {
        "n_vertices": r.n,
        "n_tets": len(r.tets),
        "n_inverted": int(f["inverted_t"].sum()),
        "n_inverted_vertices": int(f["inverted_v"].sum()),
    }
    out.update(_np_stats("", f, "v", r.cell))
    out.update(_np_stats("_tet", f, "t", r.vol))
    return out


def numpy_measure(r, y):
    f = numpy_fields(r, y)
    return f, numpy_summary(r, f)


# ============================================================================ helpers
def best_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def machine_info():
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        mem = float("nan")
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "mem_gib": round(mem, 1),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "jax_devices": [str(d) for d in jax.devices()],
        "python": platform.python_version(),
    }


def peak_rss_gib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # Linux: KiB


def compare(fj, sj, fn, sn):
    """Max relative difference between the JAX and NumPy fields/summaries (finite entries)."""
    worst, where = 0.0, None
    items = [(k, np.asarray(fj[k]), fn[k]) for k in fn] + [(k, np.asarray(sj[k]), np.asarray(sn[k])) for k in sn]
    for k, a, b in items:
        if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
            if not np.array_equal(a, b):
                return np.inf, k
            continue
        fin = np.isfinite(b)
        if not np.array_equal(fin, np.isfinite(a)) or not np.array_equal(a[~fin], b[~fin]):
            return np.inf, k
        if fin.any():
            d = np.max(np.abs(a[fin] - b[fin]) / np.maximum(np.abs(b[fin]), 1e-300))
            if d > worst:
                worst, where = float(d), k
    return worst, where


def _too_big(e: BaseException) -> bool:
    s = f"{type(e).__name__}: {e}"
    return isinstance(e, MemoryError) or "RESOURCE_EXHAUSTED" in s or "Out of memory" in s or "out of memory" in s


# ============================================================================ benchmark
SIGMA_METHOD = "jacobi"


def run_size(label, n, repeats, log):
    row = {"size": label, "n": n}
    t0 = time.perf_counter()
    mesh = cube_mesh(n, split=6)
    y_np = smooth_map(mesh.points)
    rest = rest_geometry(mesh, dtype=jnp.float64)
    nrest = NumpyRest(mesh)
    row.update(n_tets=mesh.n_tets, n_vertices=mesh.n_vertices, setup_s=time.perf_counter() - t0)
    log(f"[{label}] cube_mesh({n}): {mesh.n_tets} tets, {mesh.n_vertices} vertices; setup {row['setup_s']:.1f}s")
    y = jnp.asarray(y_np)

    # --- 1. JAX measure
    meas = jax.jit(
        lambda rest, y: (lambda f: (f, summarize(rest, f)))(distortion_fields(rest, y, sigma_method=SIGMA_METHOD))
    )
    try:
        t0 = time.perf_counter()
        meas_c = meas.lower(rest, y).compile()
        row["jax_measure_compile_s"] = time.perf_counter() - t0
        fj, sj = jax.block_until_ready(meas_c(rest, y))  # warm-up
        t = best_time(lambda: jax.block_until_ready(meas_c(rest, y)), repeats)
        row["jax_measure_s"] = t
        row["jax_measure_tets_per_s"] = mesh.n_tets / t
    except Exception as e:
        if not _too_big(e):
            raise
        row["jax_measure_error"] = f"did not fit in memory: {type(e).__name__}: {str(e)[:200]}"
        fj = sj = None
    log(
        f"[{label}] JAX measure: {row.get('jax_measure_s', float('nan')):.4f}s  (compile {row.get('jax_measure_compile_s', float('nan')):.1f}s)"
    )

    # --- 2. NumPy measure
    try:
        fn, sn = numpy_measure(nrest, y_np)  # warm-up
        t = best_time(lambda: numpy_measure(nrest, y_np), repeats)
        row["numpy_measure_s"] = t
        row["numpy_measure_tets_per_s"] = mesh.n_tets / t
    except MemoryError as e:
        row["numpy_measure_error"] = f"did not fit in memory: {e}"
        fn = sn = None
    log(f"[{label}] NumPy measure: {row.get('numpy_measure_s', float('nan')):.4f}s")
    if fj is not None and fn is not None:
        d, key = compare(fj, sj, fn, sn)
        row["max_rel_diff"], row["max_rel_diff_key"] = d, key
        row["n_inverted"] = int(sn["n_inverted"])
        row["K_mean"], row["C_mean"] = float(sn["K_mean"]), float(sn["C_mean"])
        log(
            f"[{label}] JAX vs NumPy: max rel diff {d:.2e} (at {key}); K_mean {row['K_mean']:.6f}, n_inverted {row['n_inverted']}"
        )
        if label == "10k":
            assert d <= 1e-9, f"JAX and NumPy disagree at {key}: rel diff {d:.3e}"
        if "jax_measure_s" in row and "numpy_measure_s" in row:
            row["ratio_jax_over_numpy"] = row["jax_measure_tets_per_s"] / row["numpy_measure_tets_per_s"]
    del fj, sj, fn, sn
    gc.collect()

    # --- where the time goes: the batched 3x3 SVDs alone (m tet + n vertex matrices), both libraries
    try:
        jt_np = np.asarray(np.random.default_rng(0).normal(size=(mesh.n_tets + mesh.n_vertices, 3, 3)))
        jt_j = jnp.asarray(jt_np)
        svd_j = jax.jit(lambda a: jnp.linalg.svd(a, compute_uv=False))
        jax.block_until_ready(svd_j(jt_j))
        row["jax_svd_s"] = best_time(lambda: jax.block_until_ready(svd_j(jt_j)), repeats)
        np.linalg.svd(jt_np, compute_uv=False)
        row["numpy_svd_s"] = best_time(lambda: np.linalg.svd(jt_np, compute_uv=False), repeats)
        del jt_np, jt_j
    except MemoryError:
        pass
    log(
        f"[{label}] SVD of {mesh.n_tets + mesh.n_vertices} 3x3 matrices alone: JAX {row.get('jax_svd_s', float('nan')):.4f}s, "
        f"NumPy {row.get('numpy_svd_s', float('nan')):.4f}s"
    )

    # --- 3. JAX value + grad of Eq. 28 (sum over vertices of K + λC, λ = 1)
    vg = jax.jit(
        jax.value_and_grad(
            lambda y, rest: vertex_energy(rest, y, "K+lambda*C", reduction="sum", sigma_method=SIGMA_METHOD)
        )
    )
    try:
        t0 = time.perf_counter()
        vg_c = vg.lower(y, rest).compile()
        row["jax_vg_compile_s"] = time.perf_counter() - t0
        val, g = jax.block_until_ready(vg_c(y, rest))
        row["eq28_value"] = float(val)
        row["grad_finite"] = bool(np.isfinite(np.asarray(g)).all())
        t = best_time(lambda: jax.block_until_ready(vg_c(y, rest)), repeats)
        row["jax_vg_s"] = t
        row["jax_vg_tets_per_s"] = mesh.n_tets / t
        del g
    except Exception as e:
        if not _too_big(e):
            raise
        row["jax_vg_error"] = f"did not fit in memory: {type(e).__name__}: {str(e)[:200]}"
    log(
        f"[{label}] JAX value+grad: {row.get('jax_vg_s', float('nan')):.4f}s  (compile {row.get('jax_vg_compile_s', float('nan')):.1f}s)"
    )
    # --- 4. the naive JAX value + grad of the same sum (LAPACK SVD, scatter-add), same run
    nv = jax.jit(jax.value_and_grad(naive_eq28))
    try:
        val_n, _ = jax.block_until_ready(nv(y, rest))
        if "eq28_value" in row:
            row["naive_rel_diff"] = abs(float(val_n) - row["eq28_value"]) / abs(row["eq28_value"])
        t = best_time(lambda: jax.block_until_ready(nv(y, rest)), repeats)
        row["naive_vg_s"] = t
        row["naive_vg_tets_per_s"] = mesh.n_tets / t
        if "jax_vg_s" in row:
            row["ratio_vg_over_naive"] = t / row["jax_vg_s"]
    except Exception as e:
        if not _too_big(e):
            raise
        row["naive_vg_error"] = f"did not fit in memory: {type(e).__name__}: {str(e)[:200]}"
    log(
        f"[{label}] naive JAX value+grad: {row.get('naive_vg_s', float('nan')):.4f}s "
        f"(ours is {row.get('ratio_vg_over_naive', float('nan')):.2f}x faster; values differ by "
        f"{row.get('naive_rel_diff', float('nan')):.1e} rel)"
    )
    row["peak_rss_gib"] = peak_rss_gib()
    jax.clear_caches()
    gc.collect()
    return row


def format_value(v, spec):
    return "n/a" if v is None else format(v, spec)


def print_table(rows, info):
    print()
    print(
        f"machine: {info['cpu']}, {info['cpu_count']} CPUs ({info['affinity']} usable), {info['mem_gib']} GiB RAM; "
        f"jax {info['jax']} on {', '.join(info['jax_devices'])}, numpy {info['numpy']}; float64"
    )
    print("map: y_i = x_i + 0.1 sin(pi x_{i+1}) on cube_mesh(n, split=6); times after warm-up, best of repeats")
    hdr = (
        f"{'size':>5} {'tets':>8} | {'JAX meas tets/s':>15} {'NumPy meas tets/s':>17} {'JAX/NumPy':>9} | "
        f"{'JAX val+grad tets/s':>19} {'naive v+g':>10} {'ours/naive':>10} | {'compile s (meas, v+g)':>21} | "
        f"{'max rel diff':>12} | "
        f"{'SVD share JAX, NumPy':>20}"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        svd = "n/a"
        if r.get("jax_svd_s") and r.get("jax_measure_s") and r.get("numpy_measure_s"):
            svd = f"{r['jax_svd_s'] / r['jax_measure_s']:.0%}, {r['numpy_svd_s'] / r['numpy_measure_s']:.0%}"
        comp = (
            f"{format_value(r.get('jax_measure_compile_s'), '.1f')}, {format_value(r.get('jax_vg_compile_s'), '.1f')}"
        )
        print(
            f"{r['size']:>5} {r['n_tets']:>8} | {format_value(r.get('jax_measure_tets_per_s'), '15.3e')} "
            f"{format_value(r.get('numpy_measure_tets_per_s'), '17.3e')} {format_value(r.get('ratio_jax_over_numpy'), '9.2f')} | "
            f"{format_value(r.get('jax_vg_tets_per_s'), '19.3e')} {format_value(r.get('naive_vg_tets_per_s'), '10.3e')} "
            f"{format_value(r.get('ratio_vg_over_naive'), '10.2f')} | {comp:>21} | {format_value(r.get('max_rel_diff'), '12.1e')} | {svd:>20}"
        )
        for k in ("jax_measure_error", "numpy_measure_error", "jax_vg_error", "error"):
            if k in r:
                print(f"      {r['size']}: {k}: {r[k]}")
    print(
        "naive v+g: jax.value_and_grad of Σ_v K + C with jnp.linalg.svd and a scatter-add ring average "
        "(naive_eq28); ours/naive: its time over ours"
    )
    print(
        "SVD share: time of the batched SVD of (tets + vertices) random 3x3 matrices alone / measure time (LAPACK per matrix in both)"
    )
    print(f"peak RSS of this process: {max(r.get('peak_rss_gib', 0) for r in rows):.2f} GiB")


def run_linearity(log):
    """Time per tet of the JAX measure and of value+grad of Eq. 28 from 1M to 10M tets (one process, one
    warm-up and one timed run each); the peak RSS after each size (it only grows)."""
    rows = []
    for label, n in LINEAR.items():
        mesh = cube_mesh(n, split=6)
        rest = rest_geometry(mesh, dtype=jnp.float64)
        y = jnp.asarray(smooth_map(mesh.points))
        row = {"size": label, "n_tets": mesh.n_tets}
        meas = jax.jit(lambda rest, y: summarize(rest, distortion_fields(rest, y, sigma_method=SIGMA_METHOD)))
        vg = jax.jit(
            jax.value_and_grad(
                lambda y, rest: vertex_energy(rest, y, "K+lambda*C", reduction="sum", sigma_method=SIGMA_METHOD)
            )
        )
        for key, fn, args in (("measure", meas, (rest, y)), ("vg", vg, (y, rest))):
            try:
                jax.block_until_ready(fn(*args))
                row[f"{key}_s"] = best_time(lambda fn=fn, args=args: jax.block_until_ready(fn(*args)), 1)
                row[f"{key}_ns_per_tet"] = row[f"{key}_s"] / mesh.n_tets * 1e9
            except Exception as e:
                if not _too_big(e):
                    raise
                row[f"{key}_error"] = f"did not fit in memory: {type(e).__name__}"
        row["peak_rss_gib"] = peak_rss_gib()
        log(f"[{label}] {row}")
        rows.append(row)
        del mesh, rest, y, meas, vg
        jax.clear_caches()
        gc.collect()
    print("\n| tets | measure: s, ns/tet | value+grad of Eq. 28: s, ns/tet | peak RSS (GiB) |")
    print("|---|---|---|---|")
    for r in rows:
        m = f"{r['measure_s']:.2f}, {r['measure_ns_per_tet']:.0f}" if "measure_s" in r else r.get("measure_error")
        v = f"{r['vg_s']:.2f}, {r['vg_ns_per_tet']:.0f}" if "vg_s" in r else r.get("vg_error")
        print(f"| {r['n_tets']:,} | {m} | {v} | {r['peak_rss_gib']:.1f} |")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--linearity", action="store_true", help="only the 1M-10M tets scaling (JAX measure and v+g)")
    ap.add_argument("--quick", action="store_true", help="10k and 100k tets only, 2 repeats (< 1 min)")
    ap.add_argument("--sizes", nargs="+", choices=list(SIZES), help="subset of sizes")
    ap.add_argument(
        "--repeats", type=int, default=None, help="timed repeats per measurement (default 3; 2 with --quick)"
    )
    ap.add_argument("--json", help="also write the table as JSON here")
    ap.add_argument("--sigma-method", default="jacobi", choices=("jacobi", "lapack"), help="3x3 kernel of the JAX side")
    add_write_results_flag(ap)
    a = ap.parse_args(argv)
    global SIGMA_METHOD
    SIGMA_METHOD = a.sigma_method
    sizes = a.sizes or (["10k", "100k"] if a.quick else list(SIZES))
    repeats = a.repeats or (2 if a.quick else 3)
    info = machine_info()
    log = lambda s: print(s, file=sys.stderr, flush=True)
    if a.linearity:
        print(f"machine: {info['cpu']}, {info['cpu_count']} CPUs, {info['mem_gib']} GiB; sigma_method {SIGMA_METHOD}")
        rows = run_linearity(log)
        if a.write_results:
            table = [
                (
                    f"{r['n_tets']:,}",
                    f"{r['measure_s']:.2f}, {r['measure_ns_per_tet']:.0f}"
                    if "measure_s" in r
                    else r.get("measure_error"),
                    f"{r['vg_s']:.2f}, {r['vg_ns_per_tet']:.0f}" if "vg_s" in r else r.get("vg_error"),
                    f"{r['peak_rss_gib']:.1f}",
                )
                for r in rows
            ]
            headers = ("tets", "measure: s, ns/tet", "value+grad of Eq. 28: s, ns/tet", "peak RSS (GiB)")
            notes = (f"JAX only, sigma_method {SIGMA_METHOD}; one warm-up and one timed run per size, one process",)
            write_results("measure_linearity", headers, table, notes)
        return
    rows = []
    for label in sizes:
        try:
            rows.append(run_size(label, SIZES[label], repeats if label != "1M" else max(2, repeats - 1), log))
        except MemoryError as e:
            rows.append({"size": label, "n_tets": 6 * SIZES[label] ** 3, "error": f"did not fit in memory: {e}"})
    print_table(rows, info)
    if a.write_results:
        table = [
            (
                f"{r['n_tets']:,}",
                _fmt(r.get("jax_measure_tets_per_s"), ".3g"),
                _fmt(r.get("numpy_measure_tets_per_s"), ".3g"),
                _fmt(r.get("ratio_jax_over_numpy"), ".2f"),
                _fmt(r.get("jax_vg_tets_per_s"), ".3g"),
                _fmt(r.get("naive_vg_tets_per_s"), ".3g"),
                _fmt(r.get("ratio_vg_over_naive"), ".2f"),
                f"{_fmt(r.get('jax_measure_compile_s'), '.1f')}, {_fmt(r.get('jax_vg_compile_s'), '.1f')}",
                _fmt(r.get("max_rel_diff"), ".1e"),
                r.get("error"),
            )
            for r in rows
        ]
        headers = (
            "tets",
            "JAX measure (tets/s)",
            "NumPy measure (tets/s)",
            "JAX / NumPy",
            "value+grad of Eq. 28 (tets/s)",
            "naive value+grad (tets/s)",
            "ours / naive",
            "compile s (measure, v+g)",
            "max rel diff",
            "error",
        )
        notes = (
            f"y = x + 0.1 sin(π x) on cube_mesh(n, split=6), float64, sigma_method {SIGMA_METHOD}; best of {repeats} "
            "after warm-up (compilation reported separately)",
            "naive value+grad: jnp.linalg.svd and a scatter-add ring average (naive_eq28); targets (issue 11): "
            "JAX / NumPy ≥ 6, ours / naive ≥ 3",
            f"peak RSS of the process {max(r.get('peak_rss_gib', 0) for r in rows):.2f} GiB",
        )
        write_results("measure", headers, table, notes)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(
                {"machine": info, "map": "y_i = x_i + 0.1 sin(pi x_{i+1})", "repeats": repeats, "rows": rows},
                fh,
                indent=2,
                default=float,
            )
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
