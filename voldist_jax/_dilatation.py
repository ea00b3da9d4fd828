"""Dilatations of a linear map as functions of its singular values and determinant.

Each takes σ with shape ``(..., 3)`` (σ1 ≥ σ2 ≥ σ3) and ``det`` with shape ``(...)``. Where
``det <= 0`` the map is inverted: the dilatation is +inf (never a finite number), and the
gradient stays finite because the inputs of the unused branch are replaced by safe values.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float


def _safe(sigma, det):
    ok = (det > 0) & (sigma[..., 2] > 0)
    one = jnp.ones_like(sigma)
    return ok, jnp.where(ok[..., None], sigma, one), jnp.where(ok, det, jnp.ones_like(det))


def condition_number(sigma: Float[Array, "... 3"], det: Float[Array, "..."]) -> Float[Array, "..."]:
    """Eq. 7: H(A) = ‖A‖ / ℓ(A) = σ1 / σ3 (+inf where det ≤ 0).

    >>> condition_number(jnp.array([4., 2., 1.]), jnp.array(8.))
    Array(4., dtype=float32)
    """
    ok, s, _ = _safe(sigma, det)
    return jnp.where(ok, s[..., 0] / s[..., 2], jnp.inf)


def qc_dilatation(sigma: Float[Array, "... 3"], det: Float[Array, "..."]) -> Float[Array, "..."]:
    """Eq. 8 (n = 3): K(A) = max{ |det A| / ℓ(A)³, ‖A‖³ / |det A| } (+inf where det ≤ 0).

    For A = diag(4, 2, 1): |det| = 8, max{8/1, 64/8} = 8.

    >>> qc_dilatation(jnp.array([4., 2., 1.]), jnp.array(8.))
    Array(8., dtype=float32)
    """
    ok, s, d = _safe(sigma, det)
    k = jnp.maximum(d / s[..., 2] ** 3, s[..., 0] ** 3 / d)
    return jnp.where(ok, k, jnp.inf)


def qi_dilatation(sigma: Float[Array, "... 3"], det: Float[Array, "..."]) -> Float[Array, "..."]:
    """Eq. 9: C(A) = max{ ℓ(A)⁻¹, ‖A‖ } = max{1/σ3, σ1} (+inf where det ≤ 0).

    >>> qi_dilatation(jnp.array([4., 2., 0.5]), jnp.array(4.))
    Array(4., dtype=float32)
    """
    ok, s, _ = _safe(sigma, det)
    return jnp.where(ok, jnp.maximum(1.0 / s[..., 2], s[..., 0]), jnp.inf)


def k_factor(r1, r2):
    """Eq. 21: k(D1, D2) = max{r1/r2, r2/r1} from the bounding-sphere radii of the two domains."""
    return max(r1 / r2, r2 / r1)


def k_bounded_qi_dilatation(c, k):
    """Eq. 20: C′(f) = C(f) / k."""
    return c / k
