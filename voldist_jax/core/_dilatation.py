"""Dilatations of a linear map as functions of its singular values and determinant (Eq. 7–9, 20–21).

Each quantity is written once, as the pair of terms its max takes (:func:`qc_terms`,
:func:`qi_terms`) or as a ratio (:func:`condition_terms`); the guarded array functions below and the
per-element energies of :mod:`voldist_jax.core._energies` are both built from them.

σ has shape ``(..., 3)`` (σ1 ≥ σ2 ≥ σ3) and ``det`` shape ``(...)``. Where ``det <= 0`` the map is
inverted: the dilatation is +inf (never a finite number), and the gradient stays finite because the
inputs of the unused branch are replaced by safe values.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float


def qc_terms(sigma: Float[Array, "... 3"], det: Float[Array, ...]) -> tuple[Array, Array]:
    """The two arguments of the max in Eq. 8 (n = 3): ``(|det A| / ℓ(A)³, ‖A‖³ / |det A|)``.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.
    - `det`: determinants, shape `(...)`, in the dtype of `sigma`.

    **Returns:** the two terms, each of shape `(...)`, in the dtype of `sigma` (unguarded: inf or nan where
    σ3 or det is 0).
    """
    return det / sigma[..., 2] ** 3, sigma[..., 0] ** 3 / det


def qi_terms(sigma: Float[Array, "... 3"]) -> tuple[Array, Array]:
    """The two arguments of the max in Eq. 9: ``(ℓ(A)⁻¹, ‖A‖) = (1/σ3, σ1)``.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.

    **Returns:** the two terms, each of shape `(...)`, in the dtype of `sigma` (unguarded).
    """
    return 1.0 / sigma[..., 2], sigma[..., 0]


def condition_terms(sigma: Float[Array, "... 3"]) -> Array:
    """Eq. 7 unguarded: ``‖A‖ / ℓ(A) = σ1 / σ3``.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.

    **Returns:** σ1 / σ3, shape `(...)`, in the dtype of `sigma` (unguarded).
    """
    return sigma[..., 0] / sigma[..., 2]


def safe_inputs(sigma, det):
    """``(ok, sigma, det)`` with the identity's values where ``det <= 0`` or ``σ3 = 0`` (``ok`` False there).

    Evaluating a formula on these and selecting with ``jnp.where(ok, ..., inf)`` keeps the gradient
    of the unused branch finite.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.
    - `det`: determinants, shape `(...)`, in the dtype of `sigma`.

    **Returns:** `(ok, sigma, det)`: `ok` of shape `(...)`, bool; `sigma` and `det` of the input shapes and dtypes.
    """
    ok = (det > 0) & (sigma[..., 2] > 0)
    return ok, jnp.where(ok[..., None], sigma, jnp.ones_like(sigma)), jnp.where(ok, det, jnp.ones_like(det))


def condition_number(sigma: Float[Array, "... 3"], det: Float[Array, ...]) -> Float[Array, ...]:
    """Eq. 7: H(A) = ‖A‖ / ℓ(A) = σ1 / σ3 (+inf where det ≤ 0).

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.
    - `det`: determinants, shape `(...)`, in the dtype of `sigma`.

    **Returns:** H, shape `(...)`, in the dtype of `sigma`; ≥ 1, +inf where det ≤ 0.

    >>> float(condition_number(jnp.array([4., 2., 1.]), jnp.array(8.)))
    4.0
    """
    ok, s, _ = safe_inputs(sigma, det)
    return jnp.where(ok, condition_terms(s), jnp.inf)


def qc_dilatation(sigma: Float[Array, "... 3"], det: Float[Array, ...]) -> Float[Array, ...]:
    """Eq. 8 (n = 3): K(A) = max{ |det A| / ℓ(A)³, ‖A‖³ / |det A| } (+inf where det ≤ 0).

    For A = diag(4, 2, 1): |det| = 8, max{8/1, 64/8} = 8.

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.
    - `det`: determinants, shape `(...)`, in the dtype of `sigma`.

    **Returns:** K, shape `(...)`, in the dtype of `sigma`; ≥ 1, +inf where det ≤ 0.

    >>> float(qc_dilatation(jnp.array([4., 2., 1.]), jnp.array(8.)))
    8.0
    """
    ok, s, d = safe_inputs(sigma, det)
    return jnp.where(ok, jnp.maximum(*qc_terms(s, d)), jnp.inf)


def qi_dilatation(sigma: Float[Array, "... 3"], det: Float[Array, ...]) -> Float[Array, ...]:
    """Eq. 9: C(A) = max{ ℓ(A)⁻¹, ‖A‖ } = max{1/σ3, σ1} (+inf where det ≤ 0).

    **Arguments:**

    - `sigma`: singular values σ1 ≥ σ2 ≥ σ3, shape `(..., 3)`, float.
    - `det`: determinants, shape `(...)`, in the dtype of `sigma`.

    **Returns:** C, shape `(...)`, in the dtype of `sigma`; +inf where det ≤ 0.

    >>> float(qi_dilatation(jnp.array([4., 2., 0.5]), jnp.array(4.)))
    4.0
    """
    ok, s, _ = safe_inputs(sigma, det)
    return jnp.where(ok, jnp.maximum(*qi_terms(s)), jnp.inf)


def k_factor(r1: float, r2: float) -> float:
    """Eq. 21: k(D1, D2) = max{r1/r2, r2/r1} from the bounding-sphere radii of the two domains.

    **Arguments:**

    - `r1`, `r2`: the radii of the smallest enclosing spheres of D1 and D2
      (:func:`~voldist_jax.core.smallest_enclosing_sphere`), > 0.

    **Returns:** k ≥ 1, a float.

    >>> k_factor(2.0, 1.0), k_factor(1.0, 2.0)
    (2.0, 2.0)
    """
    return max(r1 / r2, r2 / r1)


def k_bounded_qi_dilatation(c, k):
    """Eq. 20: C′(f) = C(f) / k.

    **Arguments:**

    - `c`: qi dilatation(s) C, a float or an array of any shape.
    - `k`: the factor of Eq. 21 (:func:`k_factor`), > 0.

    **Returns:** C′, of the shape and dtype of `c`.

    >>> k_bounded_qi_dilatation(3.0, 1.5)
    2.0
    """
    return c / k
