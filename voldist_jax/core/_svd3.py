"""Singular values of 3×3 matrices in pure JAX: cyclic Jacobi on JᵀJ, σ3 from det, custom JVP.

Method (Golub & Van Loan, *Matrix Computations*, 4th ed., §8.5 "Jacobi methods"):

0. J is scaled by a power of two (exact, built from bit patterns) so that max |J_ij| ∈ [½, 1).
1. A = JᵀJ is diagonalised by a fixed number of cyclic Jacobi sweeps (rotations (0,1), (0,2), (1,2),
   no branches), accumulating the rotation V. The diagonal of VᵀAV is sorted (columns of V follow,
   V stays a proper rotation).
2. σ1 = ‖J v1‖ and σ2 = ‖J v2‖ (Rayleigh quotients: their error is second order in that of v1, v2),
   σ3 = |det J| / (σ1 σ2) with det J the triple product j0 · (j1 × j2). So σ3 is accurate relative to
   itself even when σ3 ≪ σ1, where √λ3(JᵀJ) would only be accurate to ε σ1² / σ3.
3. The derivative is a ``jax.custom_jvp``. With u_i = J v_i / σ_i (i = 1, 2), u3 = sign(det) u1 × u2
   and m_i = u_iᵀ dJ v_i, dσ = W m where W is a symmetric, doubly stochastic 3×3 matrix of gap
   weights w_ij = clip(2 − 2|σ_i − σ_j| / τ, 0, 1), τ = √ε σ1 (Metropolis weights
   W_ij = w_ij / max(deg_i, deg_j), deg_i = 1 + Σ_{j≠i} w_ij). Away from ties (gaps ≥ τ) W = I: the
   exact dσ_i = u_iᵀ dJ v_i. Inside a cluster of equal σ's (gaps ≤ τ/2) every member gets the
   cluster average tr(U_cᵀ dJ V_c) / |c|, which does not depend on the (arbitrary) basis of the
   cluster: a subgradient that is linear in dJ and finite everywhere (also for J = 0). Because W is
   doubly stochastic, d(σ1 + σ2 + σ3) = tr(Uᵀ dJ V) exactly (= ⟨R, dJ⟩ at a rotation R). Higher
   derivatives are not meaningful (W and V are treated as constants of J).
4. On the CPU, batches of more than :data:`BLOCKED_ABOVE` matrices are evaluated :data:`BLOCK` at a
   time in an XLA loop (:func:`blocked`), so that the sweeps' intermediates stay in the cache.

Negative det: σ ≥ 0 always; the sign is in :func:`signed_det_3x3` (see :func:`sigma_and_det`).

>>> import jax.numpy as jnp
>>> j = jnp.array([[0., 3., 0.], [-1., 0., 0.], [0., 0., 2.]], dtype=jnp.float32)  # rotation · diag(1, 3, 2)
>>> singular_values_3x3(j)
Array([3., 2., 1.], dtype=float32)
>>> signed_det_3x3(j)
Array(6., dtype=float32)
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


def _sweeps(dtype) -> int:
    """Cyclic Jacobi sweeps (3 rotations each): off-diagonals fall quadratically, σ errors are their square.

    Measured max σ1, σ2 relative error on random J: 7e-4 after 2 sweeps, 1e-12 after 3, 1e-15 after 4.
    """
    return 3 if jnp.finfo(dtype).bits <= 32 else 4


def signed_det_3x3(j: Float[Array, "... 3 3"]) -> Float[Array, ...]:
    """det J as the triple product j0 · (j1 × j2) of its rows (signed).

    **Arguments:**

    - `j`: matrices, shape `(..., 3, 3)`, float.

    **Returns:** det J, shape `(...)`, in the dtype of `j`.
    """
    return jnp.sum(j[..., 0, :] * jnp.cross(j[..., 1, :], j[..., 2, :]), axis=-1)


def same_width_int(dtype):
    """The signed integer type as wide as the float ``dtype`` (for its bit pattern: here, and the
    percentiles' integer sort in :mod:`._stats`)."""
    return {64: jnp.int64, 32: jnp.int32, 16: jnp.int16}[jnp.finfo(dtype).bits]


def _exponent(x: Float[Array, ...]) -> Array:
    """e with x = m·2^e, m ∈ [½, 1) (``frexp``'s exponent) for normal x > 0, clipped to ±(the normal range).

    Read off the bit pattern: XLA's ``frexp``/``ldexp`` go through ``pow``, which costs a multiple of the
    whole scaling (measured: see docs/benchmarks.md, bench_svd3).
    """
    fi = jnp.finfo(x.dtype)
    bits = jax.lax.bitcast_convert_type(x, same_width_int(x.dtype))
    biased = (bits >> fi.nmant) & (2 * fi.maxexp - 1)
    return jnp.clip(biased - (fi.maxexp - 2), fi.minexp, -fi.minexp)


def _pow2(e: Array, dtype) -> Array:
    """2^e exactly, for integer e in the normal range (|e| ≤ −minexp; built from its bit pattern)."""
    fi = jnp.finfo(dtype)
    return jax.lax.bitcast_convert_type((e.astype(same_width_int(dtype)) + (fi.maxexp - 1)) << fi.nmant, dtype)


def _rotate(a, v, p, q):
    """One Jacobi rotation zeroing a[p][q] of the symmetric a (nested lists), updating the columns of v."""
    r = 3 - p - q
    apq, d = a[p][q], a[q][q] - a[p][p]
    den = jnp.abs(d) + jnp.sqrt(d * d + 4.0 * apq * apq)
    t = jnp.where(den > 0, jnp.where(d >= 0, 2.0, -2.0) * apq / jnp.where(den > 0, den, 1.0), 0.0)
    c = jax.lax.rsqrt(1.0 + t * t)
    s = t * c
    a = [row[:] for row in a]
    arp, arq = a[r][p], a[r][q]
    a[p][p], a[q][q] = a[p][p] - t * apq, a[q][q] + t * apq
    a[p][q] = a[q][p] = jnp.zeros_like(apq)
    a[r][p] = a[p][r] = c * arp - s * arq
    a[r][q] = a[q][r] = s * arp + c * arq
    vp, vq = v[p], v[q]
    v = list(v)
    v[p] = [c * x - s * y for x, y in zip(vp, vq)]
    v[q] = [s * x + c * y for x, y in zip(vp, vq)]
    return a, v


def _sort_pair(lam, v, p, q):
    """Put the larger of lam[p], lam[q] first; the swap negates one column so det V stays +1."""
    swap = lam[q] > lam[p]
    lam, v = list(lam), list(v)
    lam[p], lam[q] = jnp.where(swap, lam[q], lam[p]), jnp.where(swap, lam[p], lam[q])
    vp = [jnp.where(swap, y, x) for x, y in zip(v[p], v[q])]
    vq = [jnp.where(swap, -x, y) for x, y in zip(v[p], v[q])]
    v[p], v[q] = vp, vq
    return lam, v


def svd_parts(j, sweeps=None, unroll: bool = False):
    """σ (..., 3), U (..., 3, 3) and V (..., 3, 3) (columns u_i, v_i; V a rotation).

    ``unroll``: the sweeps as straight-line code instead of an XLA loop (the same values). The
    measure used it until its σ went block by block (:func:`blocked`): in blocks the loop both ran and
    compiled faster (measured: see docs/benchmarks.md, bench_svd3).

    **Arguments:**

    - `j`: matrices, shape `(..., 3, 3)`, float.
    - `sweeps`: the number of cyclic Jacobi sweeps (`None`: the default for the dtype).
    - `unroll`: see above.

    **Returns:** `(sigma, u, v)`: σ of shape `(..., 3)`, descending, ≥ 0; U and V of shape `(..., 3, 3)`,
    all in the dtype of `j`, with ``J ≈ U diag(σ) Vᵀ`` (U is a rotation too, ``u3 = sign(det) u1 × u2``).

    >>> import jax.numpy as jnp
    >>> s, u, v = svd_parts(jnp.diag(jnp.array([1., 3., 2.])))
    >>> s.tolist(), bool(jnp.allclose(u @ jnp.diag(s) @ v.T, jnp.diag(jnp.array([1., 3., 2.]))))
    ([3.0, 2.0, 1.0], True)
    """
    big = jnp.max(jnp.abs(j), axis=(-2, -1))
    ex = _exponent(jnp.where(big > 0, big, 1.0))  # scale by 2^-ex (exact): no over/underflow in JᵀJ
    j = j * _pow2(-ex, j.dtype)[..., None, None]
    e = [[j[..., a, b] for b in range(3)] for a in range(3)]
    a = [[sum(e[k][p] * e[k][q] for k in range(3)) for q in range(3)] for p in range(3)]
    one, zero = jnp.ones_like(e[0][0]), jnp.zeros_like(e[0][0])
    v = [[one if i == k else zero for i in range(3)] for k in range(3)]  # v[k] = column k

    def sweep(_, state):  # one cyclic sweep
        a, v = [list(r) for r in state[0]], [list(r) for r in state[1]]
        for p, q in ((0, 1), (0, 2), (1, 2)):
            a, v = _rotate(a, v, p, q)
        return tuple(map(tuple, a)), tuple(map(tuple, v))

    n = _sweeps(j.dtype) if sweeps is None else sweeps
    a_t, v_t = jax.lax.fori_loop(0, n, sweep, (tuple(map(tuple, a)), tuple(map(tuple, v))), unroll=unroll)
    a, v = [list(r) for r in a_t], [list(r) for r in v_t]
    lam = [a[0][0], a[1][1], a[2][2]]
    for p, q in ((0, 1), (1, 2), (0, 1)):
        lam, v = _sort_pair(lam, v, p, q)
    jv = [[sum(e[i][k] * v[c][k] for k in range(3)) for i in range(3)] for c in range(2)]
    s1, s2 = (jnp.sqrt(sum(x * x for x in jv[c])) for c in range(2))
    s2 = jnp.minimum(s2, s1)
    det = signed_det_3x3(j)
    s12 = s1 * s2
    s3 = jnp.minimum(jnp.abs(det) / jnp.where(s12 > 0, s12, 1.0), s2)
    s3 = jnp.where(s12 > 0, s3, 0.0)
    u = [
        [jnp.where(s > 0, x / jnp.where(s > 0, s, 1.0), y) for x, y in zip(jv[c], v[c])] for c, s in ((0, s1), (1, s2))
    ]
    u3 = jnp.cross(jnp.stack(u[0], -1), jnp.stack(u[1], -1)) * jnp.where(det < 0, -1.0, 1.0)[..., None]
    uu = jnp.stack([jnp.stack(u[0], -1), jnp.stack(u[1], -1), u3], -1)
    vv = jnp.stack([jnp.stack(v[c], -1) for c in range(3)], -1)
    return jnp.stack([s1, s2, s3], -1) * _pow2(ex, j.dtype)[..., None], uu, vv


BLOCK = 2048
"""Matrices per block of :func:`blocked` (one block's intermediates stay in the CPU's cache)."""
BLOCKED_ABOVE = 2**17
"""Batches of more matrices than this go block by block (smaller ones fit the cache whole)."""


def blocked(fn, j: Float[Array, "... 3 3"], block: int | None = None, above: int | None = None):
    """``fn(j)`` for a function of a batch of 3×3 matrices whose outputs have the batch's leading axis,
    evaluated ``block`` matrices at a time in an XLA loop when the batch has more than ``above``
    (default: :data:`BLOCK` and :data:`BLOCKED_ABOVE`, read when a program is traced) and JAX's
    default backend is the CPU (on an accelerator, one piece).

    The kernel is a few dozen elementwise passes whose intermediates XLA writes to memory. Over a large
    batch they spill out of the CPU's cache, so the time per matrix grows with the batch; in blocks it
    stays at the small-batch rate, and below :data:`BLOCKED_ABOVE` one piece is as fast (measured: see
    docs/benchmarks.md, bench_svd3).

    Layout: with r = gcd(m, ``block``) for m matrices, the batch is cut into r contiguous groups of
    m / r, each padded at its end with identity matrices to (``block`` / r)·nb (nb blocks), and block b
    takes column b of every group's (``block`` / r, nb) grid. So the batch axis keeps its leading
    position and the padding stays inside each group: a batch sharded across a device count that
    divides r (:func:`voldist_jax.shard_rest_geometry` pads the tets to a multiple of it; any power of
    two up to the largest one dividing m) stays sharded with no collective. Other device counts get
    the batch gathered (the values are the same).

    **Arguments:**

    - `fn`: a function of a batch of matrices, shape `(b, 3, 3)`, to a pytree of arrays with leading axis `b`.
    - `j`: matrices, shape `(..., 3, 3)`, float.
    - `block`, `above`: see above (`None`: :data:`BLOCK`, :data:`BLOCKED_ABOVE`).

    **Returns:** ``fn(j)``: the same pytree, each leaf's leading axes the batch shape `(...)` of `j`.

    >>> import jax.numpy as jnp
    >>> j = jnp.broadcast_to(jnp.diag(jnp.array([1.0, 3.0, 2.0])), (10, 3, 3))
    >>> blocked(lambda m: svd_parts(m)[0], j, block=4, above=8)[-1].tolist()
    [3.0, 2.0, 1.0]
    """
    block = BLOCK if block is None else block
    above = BLOCKED_ABOVE if above is None else above
    batch = j.shape[:-2]
    m = math.prod(batch)
    if m <= max(above, block) or jax.default_backend() != "cpu":
        return fn(j)
    nb = -(-m // block)
    r = math.gcd(m, block)
    per, cols = m // r, (block // r) * nb  # cols ≥ per, since block · nb ≥ m
    groups = j.reshape(r, per, 3, 3)
    if cols > per:
        pad = jnp.broadcast_to(jnp.eye(3, dtype=j.dtype), (r, cols - per, 3, 3))
        groups = jnp.concatenate([groups, pad], axis=1)
    xs = groups.reshape(block, nb, 3, 3)
    shapes = jax.eval_shape(fn, xs[:, 0])
    init = jax.tree.map(lambda s: jnp.zeros((block, nb) + s.shape[1:], s.dtype), shapes)

    def body(b, out):
        res = fn(jax.lax.dynamic_index_in_dim(xs, b, axis=1, keepdims=False))
        return jax.tree.map(lambda o, x: jax.lax.dynamic_update_index_in_dim(o, x, b, axis=1), out, res)

    out = jax.lax.fori_loop(0, nb, body, init)
    return jax.tree.map(lambda o: o.reshape((r, cols) + o.shape[2:])[:, :per].reshape(batch + o.shape[2:]), out)


def _gap_weights(sigma):
    """The doubly stochastic (..., 3, 3) matrix W of the module docstring."""
    fi = jnp.finfo(sigma.dtype)
    tau = float(fi.eps) ** 0.5 * sigma[..., :1] + float(fi.tiny)
    w = jnp.clip(2.0 - 2.0 * jnp.abs(sigma[..., :, None] - sigma[..., None, :]) / tau[..., None], 0.0, 1.0)
    deg = jnp.sum(w, axis=-1)  # includes w_ii = 1
    off = w / jnp.maximum(deg[..., :, None], deg[..., None, :]) * (1.0 - jnp.eye(3, dtype=sigma.dtype))
    return off + jnp.eye(3, dtype=sigma.dtype) * (1.0 - jnp.sum(off, axis=-1))[..., None]


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def singular_values_3x3(j: Float[Array, "... 3 3"], unroll: bool = False) -> Float[Array, "... 3"]:
    """σ1 ≥ σ2 ≥ σ3 ≥ 0 of each 3×3 matrix (see the module docstring for method and derivative;
    ``unroll``: see :func:`svd_parts`, the same values).

    **Arguments:**

    - `j`: matrices, shape `(..., 3, 3)`, float.
    - `unroll`: see :func:`svd_parts`.

    **Returns:** σ, shape `(..., 3)`, in the dtype of `j`, descending, ≥ 0.

    >>> import jax.numpy as jnp
    >>> singular_values_3x3(jnp.diag(jnp.array([2., -1., 4.]))).tolist()
    [4.0, 2.0, 1.0]
    """
    return blocked(lambda m: svd_parts(m, unroll=unroll)[0], j)


@singular_values_3x3.defjvp
def _singular_values_jvp(unroll, primals, tangents):
    (j,), (dj,) = primals, tangents
    sigma, u, v = blocked(lambda m: svd_parts(m, unroll=unroll), j)
    m = jnp.einsum("...ai,...ab,...bi->...i", u, dj, v)  # m_i = u_iᵀ dJ v_i
    return sigma, jnp.einsum("...ij,...j->...i", _gap_weights(sigma), m)


def sigma_and_det(j: Float[Array, "... 3 3"]) -> tuple[Float[Array, "... 3"], Float[Array, ...]]:
    """(σ, signed det) of each 3×3 matrix; det < 0 for orientation-reversing J.

    **Arguments:**

    - `j`: matrices, shape `(..., 3, 3)`, float.

    **Returns:** `(sigma, det)`: σ of shape `(..., 3)` (:func:`singular_values_3x3`) and det of shape `(...)`,
    in the dtype of `j`.
    """
    return singular_values_3x3(j), signed_det_3x3(j)
