"""Distortion energies: each a small function of one element's singular values and det.

An energy is ``fn(sigma, det, params) -> scalar`` for ONE element (σ1 ≥ σ2 ≥ σ3 ≥ 0 and the
signed det of its Jacobian). :func:`lift` applies it over elements with ``jax.vmap``;
:func:`vertex_energy` / :func:`tet_energy` evaluate it on a map (per vertex with Eq. 15
Jacobians, as in the paper's Eq. 28, or per tet, volume-weighted). Every energy is +inf where
det ≤ 0 and its gradient stays finite there (the unused branch gets safe inputs).

Adding an energy is one function plus one line in :data:`ENERGIES`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._errors import VoldistError
from ._dilatation import condition_terms, qc_terms, qi_terms, safe_inputs
from ._jacobian import RestGeometry, Weights, mapped_jacobians, vertex_jacobians_from_points
from ._singular import determinant, singular_values


class EnergyParams(NamedTuple):
    """Parameters shared by the energies: λ of Eq. 28, the smoothing δ of smooth max, exp scale s.

    **Fields:**

    - `lam`: λ, the weight of C in K + λ C (Eq. 28), a float or a float scalar array.
    - `delta`: δ of :func:`smooth_max` (the smoothed energies), > 0, a float or a float scalar array.
    - `exp_scale`: s of :func:`exp_symmetric_dirichlet`, a float or a float scalar array.
    - `power`: the exponent p of :func:`qc_plus_qi_power` (the max-targeting stages), a float or a float
      scalar array, ≥ 1.
    - `power_scale`: the divisor of :func:`qc_plus_qi_power` (keeps (e/s)^p near 1), > 0.

    Each energy reads only the fields it names; array fields are traced under ``jax.jit``.
    """

    lam: float | Array = 1.0
    delta: float | Array = 1e-2
    exp_scale: float | Array = 1.0
    power: float | Array = 1.0
    power_scale: float | Array = 1.0


def smooth_max(a, b, delta):
    """½(a + b + √((a − b)² + δ²)): smooth, ≥ max(a, b), and within δ/2 of it.

    **Arguments:**

    - `a`, `b`: the two arguments of the max, arrays of one (broadcastable) shape, float.
    - `delta`: δ > 0, a float or a float array broadcastable with `a` and `b`.

    **Returns:** the smooth max, of the broadcast shape of `a` and `b`, in their (promoted) dtype.
    """
    return 0.5 * (a + b + jnp.sqrt((a - b) ** 2 + delta**2))


def _guard(fn):
    """Wrap an energy: +inf where det ≤ 0 or σ3 = 0, with safe (identity) inputs on that branch."""

    def guarded(sigma, det, params=EnergyParams()):
        ok, s, d = safe_inputs(sigma, det)
        return jnp.where(ok, fn(s, d, params), jnp.inf)

    guarded.__name__ = fn.__name__
    guarded.__doc__ = fn.__doc__
    guarded.raw = fn
    return guarded


@_guard
def qc(s, d, p):
    """K (Eq. 8): max{det/σ3³, σ1³/det}. Identity → 1; diag(2,1,1) → 4.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return jnp.maximum(*qc_terms(s, d))


@_guard
def qc_smooth(s, d, p):
    """K with the max replaced by :func:`smooth_max` (δ = params.delta); ≥ K, within δ/2.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (read: `params.delta`).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return smooth_max(*qc_terms(s, d), p.delta)


@_guard
def qi(s, d, p):
    """C (Eq. 9): max{1/σ3, σ1}. Identity → 1; 2·I → 2.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return jnp.maximum(*qi_terms(s))


@_guard
def qi_smooth(s, d, p):
    """C with the max replaced by :func:`smooth_max`.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (read: `params.delta`).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return smooth_max(*qi_terms(s), p.delta)


@_guard
def condition(s, d, p):
    """H (Eq. 7): σ1/σ3 (the condition number; Kovalsky et al. 2014 bound it).

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return condition_terms(s)


@_guard
def qc_plus_qi(s, d, p):
    """The summand of Eq. 28: K + λ C (exact maxima).

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (read: `params.lam`).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return qc.raw(s, d, p) + p.lam * qi.raw(s, d, p)


@_guard
def qc_plus_qi_smooth(s, d, p):
    """The summand of Eq. 28 with smooth maxima: K_δ + λ C_δ (the optimizer's default).

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (read: `params.lam` and `params.delta`).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return qc_smooth.raw(s, d, p) + p.lam * qi_smooth.raw(s, d, p)


@_guard
def qc_plus_qi_power(s, d, p):
    """((K_δ + λ C_δ) / s)^p, Eq. 28's smooth summand over a scale s, raised to p (params.power).

    Its cell average to the power 1/p, times s, is the p-norm of K_δ + λ C_δ, which tends to the maximum
    over the domain as p → ∞ (Eq. 11: K(f) is a maximum, Eq. 18 its infimum over maps). Minimizing the
    average for p = 2, 4, 8, ... lowers the largest dilatations (the optimizer's ``target='max'``); s
    (params.power_scale) only keeps the terms near 1. p = 1, s = 1 is :func:`qc_plus_qi_smooth`.
    diag(2,1,1) with λ = 0, p = 2, s = 2: K = 4, (4/2)² = 4.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (read: `params.lam`, `params.delta`, `params.power` and
      `params.power_scale`).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return (qc_plus_qi_smooth.raw(s, d, p) / p.power_scale) ** p.power


@_guard
def symmetric_dirichlet(s, d, p):
    """Σ σi² + σi⁻² (Smith & Schaefer 2015; libigl SYMMETRIC_DIRICHLET). Identity → 6.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return jnp.sum(s**2 + s**-2)


@_guard
def exp_symmetric_dirichlet(s, d, p):
    """exp(s·(SD/6 − 1)) with SD the symmetric Dirichlet energy (libigl EXP_SYMMETRIC_DIRICHLET). Identity → 1.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (read: `params.exp_scale`).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return jnp.exp(p.exp_scale * (jnp.sum(s**2 + s**-2) / 6.0 - 1.0))


@_guard
def conformal_amips(s, d, p):
    """Σσi² / (3 det^{2/3}) (the conformal MIPS term of Fu, Liu & Guo 2015). ≥ 1, = 1 iff conformal.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return jnp.sum(s**2) / (3.0 * d ** (2.0 / 3.0))


@_guard
def amips(s, d, p):
    """Conformal AMIPS plus the volume term ½(det + 1/det) (Fu, Liu & Guo 2015, before exp). Identity → 2.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return conformal_amips.raw(s, d, p) + 0.5 * (d + 1.0 / d)


@_guard
def arap(s, d, p):
    """Σ (σi − 1)² (as-rigid-as-possible; libigl ARAP). Identity → 0; +inf on inverted elements.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3 of one element's Jacobian, shape `(3,)`, float.
    - `det`: the signed determinant of that Jacobian, shape `()`, in the dtype of `sigma`.
    - `params`: :class:`EnergyParams` (unused here, accepted for the common signature).

    **Returns:** the energy, shape `()`, in the dtype of `sigma`; +inf where det ≤ 0 or σ3 = 0.
    """
    return jnp.sum((s - 1.0) ** 2)


#: The energies by name (the names of :data:`~voldist_jax.core.ENERGY_NAMES`, in that order): each a
#: function ``(sigma (3,), det (), params) -> ()`` of one element.
ENERGIES: dict[str, Callable] = {
    "K": qc,
    "K_smooth": qc_smooth,
    "C": qi,
    "C_smooth": qi_smooth,
    "H": condition,
    "K+lambda*C": qc_plus_qi,
    "K+lambda*C_smooth": qc_plus_qi_smooth,
    "(K+lambda*C_smooth)^p": qc_plus_qi_power,
    "symmetric_dirichlet": symmetric_dirichlet,
    "exp_symmetric_dirichlet": exp_symmetric_dirichlet,
    "amips": amips,
    "conformal_amips": conformal_amips,
    "arap": arap,
}


def get_energy(name: str) -> Callable:
    """Look an energy up by name (``K+lambda*C`` etc.; see :data:`ENERGIES`).

    **Arguments:**

    - `name`: a key of :data:`ENERGIES`.

    **Returns:** the energy, a function ``(sigma, det, params) -> scalar`` of one element.

    **Raises:** :class:`VoldistError` for an unknown name (the message lists the known ones).
    """
    try:
        return ENERGIES[name]
    except KeyError:
        raise VoldistError(f"unknown energy {name!r}; choose one of {sorted(ENERGIES)}") from None


def lift(fn: Callable) -> Callable:
    """Apply a per-element energy over a batch: ``(sigma (m,3), det (m,), params) -> (m,)``.

    **Arguments:**

    - `fn`: a per-element energy ``(sigma, det, params) -> scalar`` (a value of :data:`ENERGIES`).

    **Returns:** a function of `sigma` of shape `(m, 3)`, float, `det` of shape `(m,)` and `params` (shared,
    not mapped) that returns the energies, shape `(m,)`, in the dtype of `sigma`.
    """
    return jax.vmap(fn, in_axes=(0, 0, None))


@functools.partial(jax.jit, static_argnames=("name_or_fn", "sigma_method"))
def element_energies(
    name_or_fn, jac: Float[Array, "n 3 3"], params: EnergyParams = EnergyParams(), sigma_method: str = "jacobi"
) -> Array:
    """Energy of each Jacobian in ``jac`` (σ by ``sigma_method``, sign from det).

    **Arguments:**

    - `name_or_fn`: a name of :data:`ENERGIES` or a per-element energy function (static).
    - `jac`: Jacobians, shape `(m, 3, 3)`, float.
    - `params`: the energy's parameters (:class:`EnergyParams`).
    - `sigma_method`: the σ kernel, one of :data:`~voldist_jax.core.SIGMA_METHODS` (static).

    **Returns:** the energy of each element, shape `(m,)`, in the dtype of `jac`; +inf where det ≤ 0.
    """
    fn = get_energy(name_or_fn) if isinstance(name_or_fn, str) else name_or_fn
    return lift(fn)(singular_values(jac, sigma_method), determinant(jac), params)


@functools.partial(jax.jit, static_argnames=("energy", "weights", "reduction", "sigma_method"))
def vertex_energy(
    rest: RestGeometry,
    y,
    energy="K+lambda*C_smooth",
    params: EnergyParams = EnergyParams(),
    weights: Weights = "volume",
    reduction: str = "mean",
    mask=None,
    sigma_method: str = "jacobi",
) -> Array:
    """Σ_v E(df_v) with Eq. 15 vertex Jacobians (Eq. 28 for ``energy='K+lambda*C'``).

    ``reduction='sum'`` is the paper's plain sum; ``'mean'`` (default) weights each vertex by its
    barycentric cell and divides by the total (Eq. 26–27), which is scale-free. ``mask`` (bool per
    vertex) keeps only the vertices where it is True. ``energy``, ``weights``, ``reduction`` and
    ``sigma_method`` are static (compiled in); ``rest``, ``y``, ``params`` and ``mask`` are traced.

    **Arguments:**

    - `rest`: the rest geometry (:func:`~voldist_jax.core.rest_geometry`).
    - `y`: mapped points, shape `(n, 3)`, float.
    - `energy`: a name of :data:`ENERGIES` or a per-element energy function.
    - `params`: the energy's parameters (:class:`EnergyParams`).
    - `weights`: the ring weights of Eq. 15, ``"volume"`` or ``"uniform"``.
    - `reduction`: ``"mean"`` or ``"sum"``, as above.
    - `mask`: the vertices to keep, shape `(n,)`, bool; `None` for all.
    - `sigma_method`: the σ kernel, one of :data:`~voldist_jax.core.SIGMA_METHODS`.

    **Returns:** the energy, shape `()`, in the dtype of `y`; +inf if a kept vertex is inverted.

    **Raises:** :class:`VoldistError` for another `reduction`.

    >>> import numpy as np, voldist_jax as vj
    >>> m = vj.one_tet(); rest = vj.rest_geometry(m)
    >>> float(vertex_energy(rest, jnp.asarray(m.points, jnp.float32), "K+lambda*C"))  # identity: 1 + 1
    2.0
    """
    e = element_energies(energy, vertex_jacobians_from_points(rest, y, weights), params, sigma_method)
    if reduction == "sum":
        return jnp.sum(e if mask is None else jnp.where(mask, e, 0.0))
    if reduction == "mean":
        return weighted_mean(e, rest.cell_volumes, mask)
    raise VoldistError(f"reduction must be 'sum' or 'mean', got {reduction!r}")


def weighted_mean(e: Array, w: Array, mask=None) -> Array:
    """Σ w e / Σ w over the elements where ``mask`` is True (all if None): Eq. 26–27's cell average.

    **Arguments:**

    - `e`: values per element, shape `(m,)`, float.
    - `w`: weights per element, shape `(m,)`, float (cast to the dtype of `e`).
    - `mask`: the elements to keep, shape `(m,)`, bool; `None` for all.

    **Returns:** the weighted mean, shape `()`, in the dtype of `e` (nan if no weight is kept).

    >>> float(weighted_mean(jnp.array([1.0, 3.0, 100.0]), jnp.array([1.0, 3.0, 5.0]), jnp.array([True, True, False])))
    2.5
    """
    w = w.astype(e.dtype)
    if mask is not None:  # elements left out (e.g. inverted vertices that cannot be repaired)
        e = jnp.where(mask, e, 0.0)
        w = jnp.where(mask, w, 0.0)
    return jnp.sum(w * e) / jnp.sum(w)


@functools.partial(jax.jit, static_argnames=("energy", "sigma_method"))
def tet_energy(
    rest: RestGeometry,
    y,
    energy="symmetric_dirichlet",
    params: EnergyParams = EnergyParams(),
    mask=None,
    sigma_method: str = "jacobi",
) -> Array:
    """Volume-weighted mean over tets Σ_τ vol(τ) E(df_τ) / Σ vol(τ) (over the tets where ``mask`` is True).

    ``energy`` and ``sigma_method`` are static; the rest is traced.

    **Arguments:**

    - `rest`: the rest geometry (:func:`~voldist_jax.core.rest_geometry`).
    - `y`: mapped points, shape `(n, 3)`, float.
    - `energy`: a name of :data:`ENERGIES` or a per-element energy function.
    - `params`: the energy's parameters (:class:`EnergyParams`).
    - `mask`: the tets to keep, shape `(t,)`, bool; `None` for all.
    - `sigma_method`: the σ kernel, one of :data:`~voldist_jax.core.SIGMA_METHODS`.

    **Returns:** the mean energy, shape `()`, in the dtype of `y`; +inf if a kept tet is inverted.
    """
    return weighted_mean(element_energies(energy, mapped_jacobians(rest, y), params, sigma_method), rest.volumes, mask)
