"""Eq. 15 as a gather: each vertex Jacobian from its ring's image points, with no scatter.

df_v = Σ_{τ∋v} w(τ, v) df_τ and df_τ = Σ_{u∈τ} y_u ⊗ ∇λ_u^τ (Eq. 14), so

    df_v = Σ_{u ∈ Ring(v)} y_u ⊗ g_{vu},   g_{vu} = Σ_{τ ∋ v, u} w(τ, v) ∇λ_u^τ,

a sum over the ring's vertices (v itself included) with coefficients fixed by the rest mesh. The
ring average of per-tet Jacobians (:func:`~._jacobian.vertex_average`) is a scatter-add over 4
corners × 9 entries per tet, which XLA runs slowly on CPU; this form gathers the ring's points
instead, and its transpose (the gradient) is a scatter of 3 numbers per ring entry. It is the faster
of the two for the Jacobians and for value+grad of Σ_v K + C (measured: see docs/benchmarks.md,
bench_measure).

Vertices are grouped by ring size (padded to a multiple of 4); padding points at a zero row.

>>> import numpy as np, jax.numpy as jnp
>>> from voldist_jax import one_tet, rest_geometry
>>> rest = rest_geometry(one_tet())
>>> j = ring_jacobians(rest.rings, jnp.asarray(2.0 * one_tet().points, rest.grads.dtype))
>>> np.allclose(j, 2.0 * np.eye(3))   # a uniform scaling by 2, at every vertex
True
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from jaxtyping import Array, Float


class VertexRings(eqx.Module):
    """Per ring-size group: ``verts`` (n_b, m_b) ring vertices (padding: n) and ``coef`` (n_b, m_b, 3)
    the g_vu; ``order`` (n,) the row of each vertex in the concatenated groups. A JAX pytree.

    **Fields:**

    - `verts`: one array per group b, shape `(n_b, m_b)`, int32 or int64: the ring vertices u of each of
      the group's n_b vertices, padded with n to m_b (a multiple of 4).
    - `coef`: one array per group b, shape `(n_b, m_b, 3)`, float: the coefficients g_vu (0 on padding).
    - `order`: the row of each vertex v in the groups concatenated, shape `(n,)`, of the dtype of `verts`.
    """

    verts: tuple
    coef: tuple
    order: Array


def build_rings(
    tets: np.ndarray, grads: np.ndarray, weights: np.ndarray, n: int, pad: int = 4
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """(verts, coef, order) in NumPy from the tets, their Eq. 14 gradients and Eq. 15 weights (m, 4).

    **Arguments:**

    - `tets`: vertex ids, shape `(m, 4)`, int.
    - `grads`: barycentric gradients ∇λ of each tet (Eq. 14), shape `(m, 4, 3)`, float.
    - `weights`: the weight w(τ, v) of each tet in the ring of each corner (Eq. 15), shape `(m, 4)`, float.
    - `n`: the number of vertices.
    - `pad`: ring sizes are padded to a multiple of this, an int ≥ 1.

    **Returns:** `(verts, coef, order)`: per ring-size group b, `verts[b]` of shape `(n_b, m_b)`, int64
    (padding: n), and `coef[b]` of shape `(n_b, m_b, 3)`, float64 (padding: 0); `order` of shape `(n,)`,
    int64 — the fields of :class:`VertexRings`, in NumPy.
    """
    m = tets.shape[0]
    rows = np.repeat(tets, 4, axis=1).reshape(-1)  # (τ, corner c, corner a): center v = tets[τ, c]
    cols = np.tile(tets, (1, 4)).reshape(-1)  # the ring vertex u = tets[τ, a]
    g = (weights[:, :, None, None] * grads[:, None, :, :]).reshape(16 * m, 3)
    mats = [sp.coo_matrix((g[:, k], (rows, cols)), shape=(n, n)).tocsr() for k in range(3)]
    for a in mats:
        a.sum_duplicates()
        a.sort_indices()
    if not all(np.array_equal(a.indptr, mats[0].indptr) and np.array_equal(a.indices, mats[0].indices) for a in mats):
        raise AssertionError("ring patterns differ between gradient components")  # cannot happen: zeros are kept
    indptr, indices = mats[0].indptr, mats[0].indices
    data = np.stack([a.data for a in mats], axis=-1)
    size = np.diff(indptr)
    padded = np.maximum(pad, -(-size // pad) * pad)
    verts, coef, perm = [], [], []
    for mb in np.unique(padded):
        ids = np.flatnonzero(padded == mb)
        length = size[ids]
        row = np.repeat(np.arange(ids.size), length)
        off = np.arange(length.sum()) - np.repeat(np.cumsum(length) - length, length)
        entry = np.repeat(indptr[ids], length) + off
        vb = np.full((ids.size, mb), n, np.int64)
        cb = np.zeros((ids.size, mb, 3))
        vb[row, off] = indices[entry]
        cb[row, off] = data[entry]
        verts.append(vb)
        coef.append(cb)
        perm.append(ids)
    order = np.empty(n, np.int64)
    order[np.concatenate(perm)] = np.arange(n)
    return verts, coef, order


def make_rings(verts, coef, order, dtype, index_dtype) -> VertexRings:
    """The JAX pytree of :func:`build_rings`' arrays.

    **Arguments:**

    - `verts`, `coef`, `order`: what :func:`build_rings` returns.
    - `dtype`: the float dtype of `coef` on the device.
    - `index_dtype`: the int dtype of `verts` and `order` on the device.

    **Returns:** a :class:`VertexRings` of those arrays, cast on the host and placed on the default device.
    """
    return VertexRings(
        tuple(jax.device_put(np.asarray(v, np.dtype(index_dtype))) for v in verts),  # cast on the host: no program
        tuple(jax.device_put(np.asarray(c, np.dtype(dtype))) for c in coef),
        jax.device_put(np.asarray(order, np.dtype(index_dtype))),
    )


def ring_jacobians(rings: VertexRings, y: Float[Array, "vertices 3"]) -> Float[Array, "vertices 3 3"]:
    """Eq. 15 vertex Jacobians df_v = Σ_{u∈Ring(v)} y_u ⊗ g_vu (volume weights), by gathers only.

    **Arguments:**

    - `rings`: the rings of the rest mesh (:attr:`RestGeometry.rings <voldist_jax.core.RestGeometry>`).
    - `y`: mapped points, shape `(n, 3)`, float.

    **Returns:** the vertex Jacobians df_v, shape `(n, 3, 3)`, in the dtype of `y`.
    """
    yp = jnp.concatenate([y, jnp.zeros((1, 3), y.dtype)])
    parts = [jnp.einsum("vai,vaj->vij", yp[v], c.astype(y.dtype)) for v, c in zip(rings.verts, rings.coef)]
    return jnp.concatenate(parts)[rings.order]
