"""The Newton system's 3×3 blocks from each element's analytic eigensystem, in one compiled loop (numba).

:func:`~._newton.hessian_blocks` gets σ, U, V and the σ-gradient and σ-Hessian of the energy of every
element from JAX (one program: the 3×3 SVD and the energy's derivatives). This module does the rest
per element, with no intermediate arrays: the 3×3 eigensystem of ∇²g(σ) (cyclic Jacobi), the nine
modes Q_k and their eigenvalues λ_k (clamped at 0; see :mod:`._newton`), W_k = G Q_kᵀ (an element of m
vertices: m × 3), and Σ_k λ_k⁺ W_k[a] W_k[b]ᵀ added straight into the system's block (a, b).

XLA on the CPU ran this part slowly (batched 3×3 and 9×9 products, a 3×3 ``eigh`` per element, a
scatter-add of m² blocks per element) and compiled it again for each element count. Here it is one pass
over the elements in two threads (the loop releases the GIL), compiled once per install: numba caches it
on disk, and later processes only load it.
"""

from __future__ import annotations

import functools
import math
import os

import numba
import numpy as np

_R2 = 1.0 / math.sqrt(2.0)


@numba.njit(cache=True, inline="always")
def _sym_eig3(h, lam, p):
    """Eigenpairs of the symmetric 3×3 ``h`` by cyclic Jacobi: ``lam`` (3,), ``p`` (3, 3) columns."""
    a = h.copy()
    for i in range(3):
        for j in range(3):
            p[i, j] = 1.0 if i == j else 0.0
    for _ in range(12):
        off = abs(a[0, 1]) + abs(a[0, 2]) + abs(a[1, 2])
        scale = abs(a[0, 0]) + abs(a[1, 1]) + abs(a[2, 2])
        if off <= 1e-300 or off <= 1e-18 * scale:
            break
        for pq in range(3):
            i, j = (0, 1) if pq == 0 else ((0, 2) if pq == 1 else (1, 2))
            if a[i, j] == 0.0:
                continue
            d = a[j, j] - a[i, i]
            den = abs(d) + math.sqrt(d * d + 4.0 * a[i, j] * a[i, j])
            t = (2.0 if d >= 0 else -2.0) * a[i, j] / den
            c = 1.0 / math.sqrt(1.0 + t * t)
            s = t * c
            for k in range(3):  # a ← Rᵀ a R on columns i, j, then rows
                aki, akj = a[k, i], a[k, j]
                a[k, i], a[k, j] = c * aki - s * akj, s * aki + c * akj
            for k in range(3):
                aik, ajk = a[i, k], a[j, k]
                a[i, k], a[j, k] = c * aik - s * ajk, s * aik + c * ajk
            for k in range(3):
                pki, pkj = p[k, i], p[k, j]
                p[k, i], p[k, j] = c * pki - s * pkj, s * pki + c * pkj
    for i in range(3):
        lam[i] = a[i, i]


@numba.njit(cache=True, nogil=True)
def element_blocks(sigma, u, v, grad, hess, coef, grads, block, n_blocks, inv_s2, lo, hi, out, tie):  # pragma: no cover
    """Add Σ_e coef_e Σ_k λ_k⁺ W_k[a] W_k[b]ᵀ / s² over the elements lo..hi-1 into ``out`` (n_blocks, 3, 3),
    at ``block[e, a, b]`` (the dump index ``n_blocks`` is skipped). Elements with ``coef_e == 0`` are skipped
    (det ≤ 0 or left out). ``tie``: the relative gap below which σ_i, σ_j are tied (``_newton.TIE``).
    Releases the GIL: :func:`blocks_of_groups` runs one range per thread."""
    m = grads.shape[1]
    lam_s = np.empty(3)
    p = np.empty((3, 3))
    lam = np.empty(9)
    q = np.empty((9, 3, 3))
    w = np.empty((m, 3, 9))
    for e in range(lo, hi):
        ce = coef[e]
        if ce == 0.0:
            continue
        _sym_eig3(hess[e], lam_s, p)
        for k in range(3):  # scaling modes U diag(p_k) Vᵀ
            lam[k] = lam_s[k]
            for a in range(3):
                for b in range(3):
                    acc = 0.0
                    for i in range(3):
                        acc += u[e, a, i] * p[i, k] * v[e, b, i]
                    q[k, a, b] = acc
        k = 3
        for pair in range(3):
            i, j = (0, 1) if pair == 0 else ((0, 2) if pair == 1 else (1, 2))
            si, sj = sigma[e, i], sigma[e, j]
            gi, gj = grad[e, i], grad[e, j]
            for a in range(3):
                for b in range(3):
                    x, y = u[e, a, i] * v[e, b, j], u[e, a, j] * v[e, b, i]
                    q[k, a, b] = _R2 * (x - y)  # twist
                    q[k + 1, a, b] = _R2 * (x + y)  # flip
            lam[k] = (gi + gj) / (si + sj)
            gap = si - sj
            if abs(gap) <= tie * sigma[e, 0]:
                lam[k + 1] = 0.5 * (hess[e, i, i] + hess[e, j, j]) - hess[e, i, j]
            else:
                lam[k + 1] = (gi - gj) / gap
            k += 2
        nk = 0  # the modes with λ > 0, as rows of √λ W (m·3 each)
        for k in range(9):
            if lam[k] <= 0.0:
                continue
            r = math.sqrt(ce * inv_s2 * lam[k])
            for a in range(m):
                for i in range(3):
                    qg = q[k, i, 0] * grads[e, a, 0] + q[k, i, 1] * grads[e, a, 1] + q[k, i, 2] * grads[e, a, 2]
                    w[a, i, nk] = r * qg
            nk += 1
        for a in range(m):
            for b in range(a, m):
                bab = block[e, a, b]
                bba = block[e, b, a]
                if bab >= n_blocks and bba >= n_blocks:
                    continue
                for i in range(3):
                    for ll in range(3):
                        acc = 0.0
                        for k in range(nk):
                            acc += w[a, i, k] * w[b, ll, k]
                        if bab < n_blocks:
                            out[bab, i, ll] += acc
                        if a != b and bba < n_blocks:
                            out[bba, ll, i] += acc


@numba.njit(cache=True, nogil=True)
def congruence_blocks(blocks, rows, cols, q, first):  # pragma: no cover
    """blocks[k] ← Q_rᵀ blocks[k] Q_c in place (r, c = rows[k], cols[k]): Q_v = q[v − first] for v ≥ first,
    the identity below (then the block is left as it is).

    The sliding boundary's change of variables (:func:`~._sliding.sphere_tangent_blocks`): one pass in
    place that skips the blocks with no boundary unknown, where NumPy's gathers and batched products made
    temporary copies of the blocks."""
    tmp = np.empty((3, 3))
    for k in range(blocks.shape[0]):
        r, c = rows[k], cols[k]
        if r < first and c < first:
            continue
        b = blocks[k]
        if c >= first:  # b ← b Q_c
            qc = q[c - first]
            for i in range(3):
                for j in range(3):
                    tmp[i, j] = b[i, 0] * qc[0, j] + b[i, 1] * qc[1, j] + b[i, 2] * qc[2, j]
            b[:, :] = tmp
        if r >= first:  # b ← Q_rᵀ b
            qr = q[r - first]
            for i in range(3):
                for j in range(3):
                    tmp[i, j] = qr[0, i] * b[0, j] + qr[1, i] * b[1, j] + qr[2, i] * b[2, j]
            b[:, :] = tmp


def blocks_of_groups(parts, groups, n_blocks: int, scale: float, tie: float) -> np.ndarray:
    """The (n_blocks, 3, 3) blocks of every group: ``parts`` = (σ, U, V, ∇g, ∇²g, coef) over the groups'
    elements concatenated (coef already 0 where det ≤ 0), ``groups`` the system's :class:`ElementGroup` s.
    Each group's elements are split into :data:`THREADS` ranges, summed in parallel into separate blocks."""
    sigma, u, v, grad, hess, coef = (np.ascontiguousarray(np.asarray(x, np.float64)) for x in parts)
    outs = np.zeros((THREADS, n_blocks, 3, 3))
    inv_s2 = 1.0 / float(scale) ** 2
    jobs: list[list] = [[] for _ in range(THREADS)]  # per thread: its range of every group
    start = 0
    for g in groups:
        e = g.verts.shape[0]
        grads, block = np.asarray(g.grads, np.float64), np.asarray(g.block)
        for t in range(THREADS):
            lo, hi = t * e // THREADS, (t + 1) * e // THREADS
            sl = slice(start + lo, start + hi)
            jobs[t].append((sigma[sl], u[sl], v[sl], grad[sl], hess[sl], coef[sl], grads[lo:hi], block[lo:hi],
                            n_blocks, inv_s2, 0, hi - lo))  # fmt: skip
        start += e

    def run(t):
        for args in jobs[t]:
            element_blocks(*args, outs[t], tie)

    if THREADS == 1:
        run(0)
    else:
        list(_pool().map(run, range(THREADS)))
    return outs.sum(axis=0)


#: Threads of :func:`blocks_of_groups` (the loop releases the GIL).
THREADS = max(1, min(2, os.cpu_count() or 1))


@functools.cache
def _pool():
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(THREADS, thread_name_prefix="voldist-blocks")
