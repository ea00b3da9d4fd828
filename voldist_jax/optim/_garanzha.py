"""The foldover-free energy of Garanzha et al. 2021 ("Foldover-free maps in 50 lines of code"), per element.

Used by the global untangling (:mod:`._untangle`) and by the Newton Hessians of the patch
untangling (:mod:`._patch`).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core._singular import determinant


def _chi(d, eps):
    """χ(D, ε) = (D + √(ε² + D²))/2, written as ε²/(2(√(ε² + D²) − D)) for D < 0: the sum cancels to 0
    in floating point once |D| ≫ ε (float64: D = −100, ε = 10⁻⁶), which made the energy infinite."""
    r = jnp.sqrt(eps**2 + d**2)
    neg = d < 0
    return jnp.where(neg, 0.5 * eps**2 / jnp.where(neg, r - d, 1.0), 0.5 * (d + r))


def garanzha_density(j, eps, theta: float = 1.0 / 128):
    """Garanzha et al. 2021, per element: (1−θ) tr(JᵀJ)/(3 χ^{2/3}) + θ (det² + 1)/(2χ) for ``j`` (..., 3, 3).

    χ > 0 for every det, so it is finite on inverted elements; as ε → 0 it becomes a barrier.
    At the identity it is 1.
    """
    d = determinant(j)
    c = _chi(d, eps)
    return (1 - theta) * jnp.sum(j**2, axis=(-2, -1)) / (3.0 * c ** (2.0 / 3.0)) + theta * (d**2 + 1.0) / (2.0 * c)
