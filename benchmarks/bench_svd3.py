"""σ of batched 3×3 matrices: voldist_jax.core._svd3 (Jacobi on JᵀJ, σ3 from det) vs jnp.linalg.svd (LAPACK).

Float64 on CPU, best of ``--repeats`` after a warm-up call (compile excluded). For N = 1e5, 4e5, 1e6 random
J = I + 0.3·noise (rows flipped to det > 0) it times σ alone and value+grad of Σ(K + C) with smooth max
(δ = 1e-2), and reports the max abs / rel σ difference from LAPACK.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_svd3.py [--repeats 3] [--sizes 1e5 4e5 1e6]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("PJRT_NPROC", "8")  # jaxlib 0.10.2 batched-LAPACK deadlock on small thread pools

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
from _results import add_write_results_flag, write_results

from voldist_jax.core import signed_det_3x3, singular_values_3x3


def lapack(j):
    return jnp.linalg.svd(j, compute_uv=False)


def smooth_max(a, b, delta=1e-2):
    return 0.5 * (a + b + jnp.sqrt((a - b) ** 2 + delta**2))


def energy(sv):
    def f(j):
        s, d = sv(j), signed_det_3x3(j)
        return jnp.sum(smooth_max(d / s[..., 2] ** 3, s[..., 0] ** 3 / d) + smooth_max(1.0 / s[..., 2], s[..., 0]))

    return f


def best(fn, x, repeats):
    jax.block_until_ready(fn(x))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(x))
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e5, 4e5, 1e6])
    add_write_results_flag(ap)
    args = ap.parse_args()
    rows = []
    fns = {
        name: (jax.jit(sv), jax.jit(jax.value_and_grad(energy(sv))))
        for name, sv in (("svd3", singular_values_3x3), ("lapack", lapack))
    }
    print(f"jax {jax.__version__}, {jax.devices()[0].platform}, float64, best of {args.repeats}")
    print(
        f"{'N':>8} | {'σ svd3':>9} {'σ LAPACK':>9} {'ratio':>6} | {'v+g svd3':>9} {'v+g LAPACK':>10} {'ratio':>6} |"
        f" {'max abs err':>11} {'max rel err':>11}"
    )
    for n in args.sizes:
        n = int(n)
        j = np.eye(3) + 0.3 * np.random.default_rng(0).normal(size=(n, 3, 3))
        j[np.linalg.det(j) < 0, 0] *= -1.0
        j = jnp.asarray(j)
        t = {k: [best(f, j, args.repeats) for f in fs] for k, fs in fns.items()}
        s, r = fns["svd3"][0](j), fns["lapack"][0](j)
        ea, er = float(jnp.max(jnp.abs(s - r))), float(jnp.max(jnp.abs(s - r) / r))
        (a, b), (c, d) = t["svd3"], t["lapack"]
        print(
            f"{n:>8} | {a * 1e3:7.1f}ms {c * 1e3:7.1f}ms {c / a:5.1f}x | {b * 1e3:7.1f}ms {d * 1e3:8.1f}ms"
            f" {d / b:5.1f}x | {ea:11.2e} {er:11.2e}",
            flush=True,
        )
        rows.append(
            (
                f"{n:,}",
                f"{a * 1e3:.1f}",
                f"{c * 1e3:.1f}",
                f"{c / a:.1f}×",
                f"{b * 1e3:.1f}",
                f"{d * 1e3:.1f}",
                f"{d / b:.1f}×",
                f"{ea:.1e}",
                f"{er:.1e}",
            )
        )
    if args.write_results:
        headers = (
            "matrices",
            "σ: jacobi (ms)",
            "σ: LAPACK (ms)",
            "ratio",
            "value+grad: jacobi (ms)",
            "value+grad: LAPACK (ms)",
            "ratio",
            "max abs diff",
            "max rel diff",
        )
        notes = (
            f"float64, best of {args.repeats} after a warm-up call (compilation excluded), J = I + 0.3·noise "
            "with det > 0; value+grad of Σ(K + C) with smooth maxima (δ = 1e-2); differences from LAPACK's σ",
        )
        write_results("svd3", headers, rows, notes)


if __name__ == "__main__":
    main()
