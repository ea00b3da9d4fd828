"""From image points to the paper's measures: per-vertex/per-tet fields and their statistics.

``distortion_fields`` is a pure, jit-able JAX function of the mapped points. ``summarize`` reduces
fields to maxima (Eq. 11–12), barycentric-cell averages (Eq. 26–27) and percentiles.
:func:`measure` is the convenience entry point used by the CLI (it adds the bounding-sphere
factor k of Eq. 21, computed outside JAX).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import VoldistError
from ._dilatation import condition_number, k_factor, qc_dilatation, qi_dilatation
from ._jacobian import (
    RestGeometry,
    Weights,
    mapped_jacobians,
    rest_geometry,
    vertex_average,
    vertex_jacobians,
    vertex_jacobians_from_points,
)
from ._mesh import TetMesh
from ._singular import SIGMA_METHODS, determinant, sampled_singular_values, singular_values, sphere_directions
from ._svd3 import same_width_int

Sigma = Literal["exact", "sampled"]
DetFrom = Literal["jacobian", "volume"]

#: The keys every :func:`measure` summary starts with, in this order (vertex-based, the paper's definitions).
SUMMARY_KEYS = (
    "n_vertices",
    "n_tets",
    "n_inverted",
    "n_inverted_vertices",
    "K_mean",
    "C_mean",
    "H_mean",
    "K_max",
    "C_max",
    "H_max",
    "K_p50",
    "K_p99",
    "C_p50",
    "C_p99",
    "k",
    "Cb_mean",
)


def _check_options(weights, sigma, det_from, directions, sigma_method="jacobi"):
    if sigma_method not in SIGMA_METHODS:
        raise VoldistError(f"sigma_method must be one of {list(SIGMA_METHODS)}, got {sigma_method!r}")
    if weights not in ("volume", "uniform"):
        raise VoldistError(f"weights must be 'volume' or 'uniform', got {weights!r}")
    if sigma not in ("exact", "sampled"):
        raise VoldistError(f"sigma must be 'exact' or 'sampled', got {sigma!r}")
    if det_from not in ("jacobian", "volume"):
        raise VoldistError(f"det_from must be 'jacobian' or 'volume', got {det_from!r}")
    if sigma == "sampled" and (directions is None or int(directions) < 3):
        raise VoldistError(f"sigma='sampled' needs directions >= 3, got {directions!r}")


def distortion_fields(
    rest: RestGeometry,
    y: Float[Array, "vertices 3"],
    weights: Weights = "volume",
    sigma: Sigma = "exact",
    directions: int | None = 64,
    det_from: DetFrom = "jacobian",
    sigma_method: str = "jacobi",
) -> dict[str, Array]:
    """All per-vertex and per-tet quantities of the map ``v ↦ y[v]``.

    Vertex quantities use the Eq. 15 Jacobian with ``weights``; ``sigma='sampled'`` uses the
    Eq. 16 estimator over ``directions`` sampled directions, with det taken from the vertex
    Jacobian (``det_from='jacobian'``) or as the ring-weighted average of tet volume ratios
    (``'volume'``, Eq. 17). Tet quantities use the exact σ of each df_τ. Exact σ come from the
    ``sigma_method`` kernel (``"jacobi"`` or ``"lapack"``, see :func:`singular_values`).
    ``inverted_*`` marks det ≤ 0 (to working precision, see :func:`is_inverted`).
    Keys: ``sigma_v (n,3) det_v K_v C_v H_v inverted_v`` and ``sigma_t (m,3) det_t K_t C_t H_t inverted_t``.

    **Arguments:**

    - `rest`: the rest geometry (:func:`~voldist_jax.core.rest_geometry`).
    - `y`: mapped points, shape `(n, 3)`, float.
    - `weights`: the ring weights of Eq. 15, ``"volume"`` or ``"uniform"``.
    - `sigma`: ``"exact"`` or ``"sampled"`` (Eq. 16) vertex σ.
    - `directions`: the number of sampled directions (≥ 3) for ``sigma="sampled"``; unused otherwise.
    - `det_from`: ``"jacobian"`` or ``"volume"`` (Eq. 17), the vertex det of ``sigma="sampled"``.
    - `sigma_method`: the σ kernel, one of :data:`~voldist_jax.core.SIGMA_METHODS`.

    **Returns:** a dict of arrays in the dtype of `y` (``inverted_*``: bool): ``sigma_v`` of shape `(n, 3)`,
    ``det_v``, ``K_v``, ``C_v``, ``H_v``, ``inverted_v`` of shape `(n,)`; ``sigma_t`` of shape `(m, 3)`,
    ``det_t``, ``K_t``, ``C_t``, ``H_t``, ``inverted_t`` of shape `(m,)`.

    **Raises:** :class:`VoldistError` for an unknown option or ``sigma="sampled"`` with fewer than 3
    directions.
    """
    _check_options(weights, sigma, det_from, directions, sigma_method)
    jt = mapped_jacobians(rest, y)
    det_t = determinant(jt)  # = signed volume ratio (Eq. 17)
    jv = vertex_jacobians_from_points(rest, y, weights) if weights == "volume" else vertex_jacobians(rest, jt, weights)
    det_v = determinant(jv) if det_from == "jacobian" else vertex_average(rest, det_t, weights)
    if sigma == "exact":  # one kernel for both (one compiled copy of it)
        both = singular_values(jnp.concatenate([jv, jt]), sigma_method)
        sig_v, sig_t = both[: jv.shape[0]], both[jv.shape[0] :]
    else:
        sig_v = sampled_singular_values(jv, jnp.asarray(sphere_directions(int(directions or 0))), det=det_v)
        sig_t = singular_values(jt, sigma_method)
    out = {"sigma_v": sig_v, "det_v": det_v, "sigma_t": sig_t, "det_t": det_t}
    for sfx, s, d in (("v", sig_v, det_v), ("t", sig_t, det_t)):
        out[f"K_{sfx}"] = qc_dilatation(s, d)
        out[f"C_{sfx}"] = qi_dilatation(s, d)
        out[f"H_{sfx}"] = condition_number(s, d)
        out[f"inverted_{sfx}"] = is_inverted(s, d)
    return out


def is_inverted(sigma: Float[Array, "... 3"], det: Float[Array, ...]) -> Array:
    """det ≤ 0 to working precision: ``det <= eps**0.75 · σ1³`` (float64: 1.8e-12 σ1³).

    The relative test is scale-free; it counts images flattened to round-off (ABCD's 12K bar:
    its 2977 zero-volume tets have |det|/σ1³ ≤ 2.5e-16, its healthy ones ≥ 7e-6) as inverted.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.
    - `det`: determinants, shape `(...)`, in the dtype of `sigma`.

    **Returns:** whether each Jacobian is inverted or flat, shape `(...)`, bool.
    """
    return det <= flat_tolerance(det.dtype) * sigma[..., 0] ** 3


def flat_tolerance(dtype) -> float:
    """eps^0.75 of ``dtype``: the relative det below which :func:`is_inverted` counts a Jacobian as flat.

    **Arguments:**

    - `dtype`: a float dtype.

    **Returns:** the tolerance, a Python float.

    >>> f"{flat_tolerance(jnp.float64):.2g}"
    '1.8e-12'
    """
    return float(jnp.finfo(dtype).eps) ** 0.75


def count_true(mask: Array) -> Array:
    """The number of True entries of ``mask`` (an integer array), summed as floats.

    Exact: the partial sums are integers below 2^53 (float64) or 2^24 (float32; larger masks are
    summed as integers). XLA's CPU backend compiles an integer or boolean reduction several times slower
    than a float one, and :func:`summarize` has ten of them (measured: see docs/benchmarks.md, bench_measure).

    **Arguments:**

    - `mask`: an array of any shape, bool.

    **Returns:** the count, shape `()`, int32 (int64 when x64 is enabled).

    >>> int(count_true(jnp.array([True, False, True])))
    2
    """
    ftype = jnp.result_type(float)
    itype = same_width_int(ftype)
    if mask.size >= 2 ** (jnp.finfo(ftype).nmant + 1):
        return jnp.sum(mask, dtype=itype)
    return jnp.sum(jnp.where(mask, 1.0, 0.0).astype(ftype)).astype(itype)


def cell_average(values: Array, cell_volumes: Array, valid: Array | None = None) -> Array:
    """Eq. 26–27: Σ F(v)·vol(Cent(v)) / Σ vol(Cent(v)) over the ``valid`` vertices.

    Normalized by the total cell volume (the cells Cent(v) cover only half the domain: each tet
    gives vol/8 to each of its four vertices), so a constant field averages to itself.

    **Arguments:**

    - `values`: F(v) per vertex, shape `(n,)`, float.
    - `cell_volumes`: vol(Cent(v)), shape `(n,)`, float (cast to the dtype of `values`).
    - `valid`: the vertices to average over, shape `(n,)`, bool; `None` for all.

    **Returns:** the average, shape `()`, in the dtype of `values` (nan if no vertex is valid).
    """
    w = cell_volumes.astype(values.dtype)
    if valid is not None:
        w = jnp.where(valid, w, 0.0)
        values = jnp.where(valid, values, 0.0)
    return jnp.sum(w * values) / jnp.sum(w)


def _stats(prefix, fields, sfx, weight):
    # det <= 0: inverted. det > 0 but so small that K overflows (a numerically flat image):
    # counted as degenerate. Both are left out of the statistics (and counted).
    valid = ~fields[f"inverted_{sfx}"] & jnp.isfinite(fields[f"K_{sfx}"]) & jnp.isfinite(fields[f"C_{sfx}"])
    out = {f"n_degenerate{prefix if prefix else '_vertices'}": count_true(~valid & ~fields[f"inverted_{sfx}"])}
    for q in ("K", "C", "H"):
        v = fields[f"{q}_{sfx}"]
        out[f"{q}{prefix}_mean"] = cell_average(v, weight, valid)
        out[f"{q}{prefix}_max"] = jnp.max(jnp.where(valid, v, -jnp.inf))
        p = percentiles(v, valid, (50.0, 99.0))
        out[f"{q}{prefix}_p50"], out[f"{q}{prefix}_p99"] = p[0], p[1]
    for i in range(3):
        out[f"sigma{i + 1}{prefix}_mean"] = cell_average(fields[f"sigma_{sfx}"][:, i], weight, valid)
    return out


def _order_key(i):
    """Bit patterns of floats (as signed integers) → integers in the floats' order: the magnitude bits of
    negatives are flipped. An involution, so it also maps keys back to bit patterns."""
    return i ^ ((i >> (jnp.iinfo(i.dtype).bits - 1)) & jnp.iinfo(i.dtype).max)


def percentiles(values: Array, valid: Array, qs) -> Array:
    """``numpy.nanpercentile(where(valid, values, nan), qs)`` (linear interpolation) of finite values;
    nan if nothing is valid.

    Sorts the values' bit patterns as integers (order-preserving, :func:`_order_key`): XLA's CPU sort
    orders integers several times faster than floats (measured: see docs/benchmarks.md, bench_measure).

    **Arguments:**

    - `values`: the values, shape `(m,)`, float.
    - `valid`: which values count, shape `(m,)`, bool.
    - `qs`: the percentiles, in [0, 100], a sequence of q floats.

    **Returns:** the percentiles, shape `(q,)`, in the dtype of `values`.

    >>> import jax.numpy as jnp
    >>> valid = jnp.array([True, True, True, False])
    >>> [float(p) for p in percentiles(jnp.array([3., 1., -2., 10.]), valid, (0, 50, 100))]
    [-2.0, 1.0, 3.0]
    """
    itype = same_width_int(values.dtype)
    key = jnp.sort(jnp.where(valid, _order_key(jax.lax.bitcast_convert_type(values, itype)), jnp.iinfo(itype).max))
    k = count_true(valid)
    pos = jnp.asarray(qs, values.dtype) / 100.0 * jnp.maximum(k - 1, 0).astype(values.dtype)
    lo = jnp.floor(pos).astype(k.dtype)
    hi = jnp.minimum(lo + 1, jnp.maximum(k - 1, 0))
    vlo = jax.lax.bitcast_convert_type(_order_key(key[lo]), values.dtype)
    vhi = jax.lax.bitcast_convert_type(_order_key(key[hi]), values.dtype)
    frac = pos - lo.astype(values.dtype)
    p = jnp.where(frac > 0, vlo + frac * (vhi - vlo), vlo)
    return jnp.where(k > 0, p, jnp.nan)


def summarize(rest: RestGeometry, fields: dict[str, Array]) -> dict[str, Array]:
    """Maxima (Eq. 11–12), cell averages (Eq. 26–27) and percentiles (unweighted p50, p99).

    Vertex statistics (``K_mean``, ``K_max``, ...) leave out vertices whose averaged Jacobian
    has det ≤ 0 (and count separately, as ``n_degenerate_*``, those with det > 0 whose
    dilatation overflows to inf); tet statistics (``K_tet_mean``, ...; volume-weighted) leave out inverted tets.

    **Arguments:**

    - `rest`: the rest geometry (:func:`~voldist_jax.core.rest_geometry`).
    - `fields`: what :func:`distortion_fields` returns for it.

    **Returns:** a dict of scalar arrays (shape `()`): counts (``n_*``) int, statistics in the dtype of the
    fields; a maximum is -inf and a mean or percentile nan where nothing is valid.
    """
    out = {
        "n_vertices": jnp.asarray(rest.n_vertices),
        "n_tets": jnp.asarray(rest.n_tets),
        "n_inverted": count_true(fields["inverted_t"]),
        "n_inverted_vertices": count_true(fields["inverted_v"]),
    }
    out.update(_stats("", fields, "v", rest.cell_volumes))
    out.update(_stats("_tet", fields, "t", rest.volumes))
    return out


def smallest_enclosing_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest enclosing sphere of a point set (the radius ``k`` compares, Eq. 21), by trimesh.

    ``trimesh.nsphere.minimum_nsphere`` (≥ 5.2.5): the convex hull, then the circumcenters of the faces
    of the furthest-site Delaunay triangulation; points co-spherical to 1e-8 with their hull holding
    the center are answered by a least-squares sphere fit (minimal to within their spread), flat sets in
    the plane or line they span. It agreed with the exact miniball answer (Welzl) to about 1e-13
    relative and was faster on every set tried but co-spherical ones, where both take the fit (measured:
    see docs/benchmarks.md, bench_library_parts). The radius is the largest distance to the center, so
    every point is covered.

    **Arguments:**

    - `points`: positions, shape `(n, 3)`, float (any dimension `d` works: shape `(n, d)`).

    **Returns:** `(center, radius)`: the center, shape `(3,)`, float64, and the radius, a Python float.

    >>> c, r = smallest_enclosing_sphere(np.array([[0.0, 0, 0], [2, 0, 0], [1, 0.1, 0.1]]))
    >>> np.round(c, 9).tolist(), round(r, 9)
    ([1.0, 0.0, 0.0], 1.0)
    """
    from trimesh.nsphere import minimum_nsphere

    p = np.asarray(points, dtype=np.float64)
    c, _ = minimum_nsphere(p)
    c = np.asarray(c, dtype=np.float64)
    return c, float(np.sqrt(np.max(np.sum((p - c) ** 2, axis=1))))


def least_squares_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through points: ``‖p − c‖² = R²`` is linear in ``(c, R² − ‖c‖²)``.

    Solves ``[2 p, 1] [c; R² − ‖c‖²] = ‖p‖²`` in one ``numpy.linalg.lstsq`` (algebraic fit, not the
    geometric one: exact for points on a sphere, close for points near one). trimesh's ``fit_nsphere``
    fits the geometric residual iteratively (``scipy.optimize.leastsq``) and has no use here.

    **Arguments:**

    - `points`: positions, shape `(n, 3)`, float, at least four not on one plane.

    **Returns:** `(center, radius)`: the center, shape `(3,)`, float64, and the radius, a Python float.

    >>> c, r = least_squares_sphere(np.array([[3.0, 0, 0], [-1, 0, 0], [1, 2, 0], [1, 0, 2], [1, 0, -2]]))
    >>> np.round(c, 9).tolist(), round(r, 9)
    ([1.0, 0.0, 0.0], 2.0)
    """
    p = np.asarray(points, dtype=np.float64)
    a = np.c_[2 * p, np.ones(len(p))]
    sol = np.linalg.lstsq(a, np.sum(p * p, axis=1), rcond=None)[0]
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


@dataclasses.dataclass
class Measurement:
    """Result of :func:`measure`: ``summary`` (plain floats/ints) and ``fields`` (NumPy arrays).

    **Fields:**

    - `summary`: the statistics by name, :data:`SUMMARY_KEYS` first: Python ints, floats, or `None`
      (a non-finite value, or ``k`` of a map onto a point).
    - `fields`: the arrays of :func:`distortion_fields` as NumPy arrays, shapes `(n, ...)` (``*_v``) and
      `(m, ...)` (``*_t``), in the dtype the measurement ran in (``inverted_*``: bool).
    - `options`: the options :func:`measure` was called with (`weights`, `sigma`, `directions` (`None`
      unless sampled), `det_from`, `sigma_method`).
    """

    summary: dict
    fields: dict
    options: dict


def _py(v):
    a = np.asarray(v)
    if np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
        return int(a)
    f = float(a)
    return f if np.isfinite(f) else None


_fields_jit = jax.jit(distortion_fields, static_argnames=("weights", "sigma", "directions", "det_from", "sigma_method"))
_summary_jit = jax.jit(summarize)


def compiled_fields(
    rest: RestGeometry,
    y,
    weights: Weights = "volume",
    sigma: Sigma = "exact",
    directions: int | None = 64,
    det_from: DetFrom = "jacobian",
    sigma_method: str = "jacobi",
) -> dict[str, Array]:
    """:func:`distortion_fields`, compiled once per mesh size and options: the program :func:`measure` runs
    (the optimizer's monitor and checks share it).

    **Arguments:**

    - `rest`, `y`, `weights`, `sigma`, `directions`, `det_from`, `sigma_method`: as :func:`distortion_fields`
      (`directions` of 0 or `None` both mean none).

    **Returns:** the dict of :func:`distortion_fields`.
    """
    return _fields_jit(
        rest,
        y,
        weights=weights,
        sigma=sigma,
        directions=int(directions or 0) or None,
        det_from=det_from,
        sigma_method=sigma_method,
    )


def measure(
    source: TetMesh,
    image,
    weights: Weights = "volume",
    sigma: Sigma = "exact",
    directions: int | None = 64,
    det_from: DetFrom = "jacobian",
    rest: RestGeometry | None = None,
    sigma_method: str = "jacobi",
) -> Measurement:
    """Measure the map sending ``source.points[v]`` to ``image[v]``: fields and the summary.

    The summary has at least :data:`SUMMARY_KEYS` (vertex-based, paper definitions) plus
    tet-based statistics (``*_tet_*``), σ means, and the bounding-sphere radii ``r_source``,
    ``r_target`` behind ``k`` (Eq. 21) and ``Cb_mean`` = C̄ / k (Eq. 20). Computed in the dtype of
    ``image`` (float64 when x64 is enabled).

    **Arguments:**

    - `source`: the source mesh.
    - `image`: the image of each vertex, shape `(n, 3)`, float (checked by ``TetMesh.image``).
    - `weights`, `sigma`, `directions`, `det_from`, `sigma_method`: as :func:`distortion_fields`.
    - `rest`: the source's rest geometry, in the dtype of `image`; `None` to build it.

    **Returns:** a :class:`Measurement`.

    **Raises:** :class:`VoldistError` for an unknown option; :class:`MapError` for an image of the wrong
    shape or with non-finite points.

    >>> import numpy as np
    >>> from voldist_jax import one_tet
    >>> m = one_tet()
    >>> r = measure(m, m.points @ np.diag([2.0, 1.0, 1.0]))   # stretch x by 2
    >>> round(r.summary["K_mean"], 6), round(r.summary["C_mean"], 6)   # K = max(2/1, 8/2) = 4
    (4.0, 2.0)
    """
    _check_options(weights, sigma, det_from, directions, sigma_method)
    y_np = source.image(image)
    y = jnp.asarray(y_np)
    if rest is None:
        rest = rest_geometry(source, dtype=y.dtype)
    fields = compiled_fields(rest, y, weights, sigma, directions, det_from, sigma_method)
    summ = {k: _py(v) for k, v in _summary_jit(rest, fields).items()}
    _, r1 = smallest_enclosing_sphere(source.points)
    _, r2 = smallest_enclosing_sphere(y_np)
    k = k_factor(r1, r2) if r2 > 0 else None
    summ.update(r_source=r1, r_target=r2, k=k)
    summ["Cb_mean"] = None if (k is None or summ["C_mean"] is None) else summ["C_mean"] / k
    summ = {key: summ[key] for key in SUMMARY_KEYS} | {key: v for key, v in summ.items() if key not in SUMMARY_KEYS}
    opts = dict(
        weights=weights,
        sigma=sigma,
        directions=directions if sigma == "sampled" else None,
        det_from=det_from,
        sigma_method=sigma_method,
    )
    return Measurement(summary=summ, fields={k: np.asarray(v) for k, v in fields.items()}, options=opts)
