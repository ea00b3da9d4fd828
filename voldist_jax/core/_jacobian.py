"""Jacobians of a piecewise-affine map: per tet (Eq. 14) and per vertex (Eq. 15).

The rest geometry (barycentric gradients, volumes, ring weights, barycentric cells) is computed
once per mesh by :func:`rest_geometry`; every function after it is a pure JAX function of the
mapped points ``y`` and so works under ``jax.jit``, ``jax.grad`` and ``jax.vmap``.
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._errors import VoldistError
from ._mesh import TET_FACES, TetMesh
from ._rings import VertexRings, build_rings, make_rings, ring_jacobians

Weights = Literal["volume", "uniform"]


def face_area_normals(xt: Float[Array, "tets 4 3"]) -> Float[Array, "tets 4 3"]:
    """Outward area normals s_j of the face opposite vertex j of each tet (‖s_j‖ = Area(λ_j)).

    The sign is fixed geometrically (s_j points away from v_j), so the result does not depend on
    the tet's orientation.

    **Arguments:**

    - `xt`: rest positions of each tet's vertices, shape `(t, 4, 3)`, float.

    **Returns:** s_j, shape `(t, 4, 3)`, in the dtype of `xt`.

    >>> x = jnp.array([[[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]])
    >>> face_area_normals(x)[0, 3].tolist()   # face (v0 v1 v2) lies in z = 0, points to -z, area 1/2
    [0.0, 0.0, -0.5]
    """
    f = xt[:, TET_FACES]  # tets 4 3(face verts) 3
    s = 0.5 * jnp.cross(f[:, :, 1] - f[:, :, 0], f[:, :, 2] - f[:, :, 0])
    away = jnp.sum(s * (f[:, :, 0] - xt), axis=-1, keepdims=True)  # (face point - v_j) · s_j
    return jnp.where(away < 0, -s, s)


@jax.jit
def barycentric_gradients(xt: Float[Array, "tets 4 3"]) -> Float[Array, "tets 4 3"]:
    """∇λ_j = -s_j / (3 m(τ)) for each tet (the coefficients of Eq. 14).

    ``m(τ)`` is the unsigned volume; Σ_j ∇λ_j = 0 and Σ_j x_j ⊗ ∇λ_j = I. Jitted: called eagerly it is
    one compiled program per shape, not one per op (inside jit it is inlined).

    **Arguments:**

    - `xt`: rest positions of each tet's vertices, shape `(t, 4, 3)`, float.

    **Returns:** ∇λ_j, shape `(t, 4, 3)`, in the dtype of `xt`.
    """
    s = face_area_normals(xt)
    e = xt[:, 1:] - xt[:, :1]
    vol = jnp.abs(jnp.sum(e[:, 0] * jnp.cross(e[:, 1], e[:, 2]), axis=-1)) / 6.0
    return -s / (3.0 * vol[:, None, None])


def tet_jacobians_from_gradients(
    yt: Float[Array, "tets 4 3"], grads: Float[Array, "tets 4 3"]
) -> Float[Array, "tets 3 3"]:
    """Eq. 14: row i of df_τ is ∇f⁽ⁱ⁾(τ) = -1/(3m(τ)) Σ_j s_j f⁽ⁱ⁾(v_j) = Σ_j f⁽ⁱ⁾(v_j) ∇λ_j.

    **Arguments:**

    - `yt`: image positions of each tet's vertices, shape `(t, 4, 3)`, float.
    - `grads`: barycentric gradients, shape `(t, 4, 3)`, float (:func:`barycentric_gradients`).

    **Returns:** df_τ, shape `(t, 3, 3)`, float.
    """
    return jnp.einsum("tja,tjb->tab", yt, grads)


def tet_jacobians(xt: Float[Array, "tets 4 3"], yt: Float[Array, "tets 4 3"]) -> Float[Array, "tets 3 3"]:
    """Per-tet Jacobian df_τ by the face-area-normal formula (Eq. 14).

    ``xt``/``yt``: the rest and mapped corner positions of each tet.

    **Arguments:**

    - `xt`: rest positions of each tet's vertices, shape `(t, 4, 3)`, float.
    - `yt`: image positions of each tet's vertices, shape `(t, 4, 3)`, float.

    **Returns:** df_τ, shape `(t, 3, 3)`, float.

    >>> x = jnp.array([[[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]])
    >>> tet_jacobians(x, 2.0 * x)[0].tolist()          # uniform scaling by 2
    [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]
    """
    return tet_jacobians_from_gradients(yt, barycentric_gradients(xt))


def tet_jacobians_dsdm(xt: Float[Array, "tets 4 3"], yt: Float[Array, "tets 4 3"]) -> Float[Array, "tets 3 3"]:
    """The same Jacobian as Ds · Dm⁻¹ (edge matrices of image and rest), for cross-checking Eq. 14.

    **Arguments:**

    - `xt`: rest positions of each tet's vertices, shape `(t, 4, 3)`, float.
    - `yt`: image positions of each tet's vertices, shape `(t, 4, 3)`, float.

    **Returns:** df_τ, shape `(t, 3, 3)`, float.
    """
    dm = jnp.swapaxes(xt[:, 1:] - xt[:, :1], 1, 2)
    ds = jnp.swapaxes(yt[:, 1:] - yt[:, :1], 1, 2)
    return ds @ jnp.linalg.inv(dm)


class RestGeometry(eqx.Module):
    """Everything about the rest mesh that the Jacobian pipeline needs (a JAX pytree).

    **Fields:**

    - `tets`: vertex ids, shape `(t, 4)`, int32 (int64 from 2³¹ vertices).
    - `grads`: barycentric gradients ∇λ_j of each tet (Eq. 14), shape `(t, 4, 3)`, float.
    - `volumes`: rest volumes m(τ), shape `(t,)`, float.
    - `w_volume`, `w_uniform`: the weight of tet τ in the ring of its corner vertex, normalized over
      each ring (Eq. 15): by volume, or uniform; shape `(t, 4)`, float.
    - `cell_volumes`: volume of the barycentric cell Cent(v) = Σ_{τ∋v} vol(τ)/8 (Eq. 27), shape `(n,)`, float.
    - `is_boundary`: whether each vertex is on the boundary surface, shape `(n,)`, bool.
    - `n_vertices`: n (static).
    - `rings`: Eq. 15 as a gather (:class:`~voldist_jax.core.VertexRings`, volume weights), or `None`.

    The float fields share one dtype (:func:`rest_geometry`'s `dtype`).
    """

    tets: Int[Array, "tets 4"]
    grads: Float[Array, "tets 4 3"]
    volumes: Float[Array, " tets"]
    w_volume: Float[Array, "tets 4"]
    w_uniform: Float[Array, "tets 4"]
    cell_volumes: Float[Array, " vertices"]
    is_boundary: Array
    n_vertices: int = eqx.field(static=True)
    rings: VertexRings | None = None  # Eq. 15 as a gather (volume weights); None: the scatter form

    @property
    def n_tets(self) -> int:
        return self.tets.shape[0]


def rest_geometry(mesh: TetMesh, dtype=None, rings: bool = True, bucket: bool = False) -> RestGeometry:
    """Precompute the rest geometry of ``mesh`` (NumPy float64, then cast to ``dtype``).

    ``dtype`` defaults to JAX's default float (float32 unless x64 is enabled). ``rings`` also
    builds the gather form of Eq. 15 (:mod:`._rings`), which the vertex Jacobians of points use.

    **Arguments:**

    - `mesh`: the rest :class:`~voldist_jax.core.TetMesh`.
    - `dtype`: the float dtype of the result (`None`: JAX's default float).
    - `rings`: build the gather form of Eq. 15.
    - `bucket`: compute the Eq. 14 gradients on the tets padded up the size ladder
      (:func:`~voldist_jax.core.bucket_size`): one compiled program per size bucket, not per mesh; the
      values equal the unpadded ones to round-off (the last bit of some).

    **Returns:** a :class:`RestGeometry`.

    """
    from ._buckets import DUMMY_TET, bucket_size

    t = mesh.tets
    # Eq. 14 coefficients once, in float64, by the same function as under jit; with `bucket`, on the tets
    # padded up the size ladder with copies of the unit corner tet, so that meshes of one bucket share the
    # program (XLA's loop over a longer array can round some tets' last bit differently)
    xt = mesh.points[t].astype(np.float64)
    if bucket:
        xt = np.concatenate([xt, np.broadcast_to(DUMMY_TET, (bucket_size(t.shape[0]) - t.shape[0], 4, 3))])
    with jax.enable_x64(True):
        grads = np.asarray(barycentric_gradients(jax.device_put(xt)))[: t.shape[0]]
    vol = mesh.volumes
    n = mesh.n_vertices
    flat = t.ravel()
    ring_vol = np.bincount(flat, weights=np.repeat(vol, 4), minlength=n)
    ring_cnt = np.bincount(flat, minlength=n).astype(np.float64)
    w_vol = vol[:, None] / ring_vol[t]
    w_uni = 1.0 / ring_cnt[t]
    cell = ring_vol / 8.0
    if dtype is None:
        dtype = jnp.zeros(()).dtype

    def cast(a):  # on the host: a cast on the device is one more program per shape
        return jax.device_put(np.asarray(a, np.dtype(dtype)))

    index = jnp.int32 if n < 2**31 else jnp.int64
    return RestGeometry(
        tets=jax.device_put(np.asarray(t, np.dtype(index))),
        grads=cast(grads),
        volumes=cast(vol),
        w_volume=cast(w_vol),
        w_uniform=cast(w_uni),
        cell_volumes=cast(cell),
        is_boundary=jax.device_put(np.asarray(mesh.is_boundary_vertex)),
        n_vertices=n,
        rings=_rings(t, grads, w_vol, n, dtype, index) if rings else None,
    )


def _rings(t, grads, w_vol, n, dtype, index) -> VertexRings:
    verts, coef, order = build_rings(t, grads, w_vol, n)
    return make_rings(verts, coef, order, dtype, index)


def ring_weights(rest: RestGeometry, weights: Weights = "volume") -> Float[Array, "tets 4"]:
    """The normalized Eq. 15 weights w(c) for each (tet, corner): ``volume`` or ``uniform``.

    **Arguments:**

    - `rest`: the rest mesh's :class:`RestGeometry`.
    - `weights`: ``"volume"`` or ``"uniform"`` ring weights (Eq. 15).

    **Returns:** w, shape `(t, 4)`, in the dtype of `rest`.
    """
    if weights == "volume":
        return rest.w_volume
    if weights == "uniform":
        return rest.w_uniform
    raise VoldistError(f"weights must be 'volume' or 'uniform', got {weights!r}")


def mapped_jacobians(rest: RestGeometry, y: Float[Array, "vertices 3"]) -> Float[Array, "tets 3 3"]:
    """Per-tet Jacobians (Eq. 14) of the map sending rest vertex v to ``y[v]``.

    **Arguments:**

    - `rest`: the rest mesh's :class:`RestGeometry`.
    - `y`: image points, shape `(n, 3)`, float (the dtype of `rest`).

    **Returns:** df_τ, shape `(t, 3, 3)`, in the dtype of `y`.
    """
    return tet_jacobians_from_gradients(y[rest.tets], rest.grads.astype(y.dtype))


def vertex_average(rest: RestGeometry, per_tet: Array, weights: Weights = "volume") -> Array:
    """Σ_{c∈Ring(v)} w(c) · per_tet[c] for every vertex v (the ring average of Eq. 15).

    **Arguments:**

    - `rest`: the rest mesh's :class:`RestGeometry`.
    - `per_tet`: values per tet, shape `(t, ...)`, float.
    - `weights`: ``"volume"`` or ``"uniform"`` ring weights (Eq. 15).

    **Returns:** the ring averages, shape `(n, ...)`, in the dtype of `per_tet`.
    """
    w = ring_weights(rest, weights).astype(per_tet.dtype)
    contrib = w.reshape(w.shape + (1,) * (per_tet.ndim - 1)) * per_tet[:, None]
    contrib = contrib.reshape((-1,) + per_tet.shape[1:])
    return jax.ops.segment_sum(contrib, rest.tets.reshape(-1), num_segments=rest.n_vertices)


def vertex_jacobians(
    rest: RestGeometry, tet_j: Float[Array, "tets 3 3"], weights: Weights = "volume"
) -> Float[Array, "vertices 3 3"]:
    """Eq. 15: the vertex Jacobian df_v, rows ∇f⁽ⁱ⁾(v) = Σ_{c∈Ring(v)} ∇f⁽ⁱ⁾(c) w(c).

    **Arguments:**

    - `rest`: the rest mesh's :class:`RestGeometry`.
    - `tet_j`: per-tet Jacobians df_τ, shape `(t, 3, 3)`, float.
    - `weights`: ``"volume"`` or ``"uniform"`` ring weights (Eq. 15).

    **Returns:** df_v, shape `(n, 3, 3)`, in the dtype of `tet_j`.
    """
    return vertex_average(rest, tet_j, weights)


def vertex_jacobians_from_points(
    rest: RestGeometry, y: Float[Array, "vertices 3"], weights: Weights = "volume"
) -> Float[Array, "vertices 3 3"]:
    """Eq. 15 vertex Jacobians of the map ``v ↦ y[v]``: by the ring gather (:mod:`._rings`) for volume
    weights when ``rest`` has it, else as :func:`vertex_jacobians` of the tet Jacobians. Equal to round-off.

    **Arguments:**

    - `rest`: the rest mesh's :class:`RestGeometry`.
    - `y`: image points, shape `(n, 3)`, float (the dtype of `rest`).
    - `weights`: ``"volume"`` or ``"uniform"`` ring weights (Eq. 15).

    **Returns:** df_v, shape `(n, 3, 3)`, in the dtype of `y`.
    """
    if weights == "volume" and rest.rings is not None:
        return ring_jacobians(rest.rings, y)
    return vertex_jacobians(rest, mapped_jacobians(rest, y), weights)


def volume_ratios(rest: RestGeometry, y: Float[Array, "vertices 3"]) -> Float[Array, " tets"]:
    """Eq. 17: signed volume(f(τ)) / volume(τ) (= det df_τ).

    **Arguments:**

    - `rest`: the rest mesh's :class:`RestGeometry`.
    - `y`: image points, shape `(n, 3)`, float (the dtype of `rest`).

    **Returns:** the ratios, shape `(t,)`, in the dtype of `y`.
    """
    yt = y[rest.tets]
    e = yt[:, 1:] - yt[:, :1]
    return jnp.sum(e[:, 0] * jnp.cross(e[:, 1], e[:, 2]), axis=-1) / 6.0 / rest.volumes.astype(y.dtype)
