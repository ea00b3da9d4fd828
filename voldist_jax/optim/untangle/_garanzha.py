"""The foldover-free energy of Garanzha et al. 2021 ("Foldover-free maps in 50 lines of code"), per element.

The one definition of the formula: the global untangling (:mod:`._untangle`, JAX) and the patch untangling
(:mod:`._patch`, NumPy with a hand-written gradient) both evaluate :func:`garanzha_terms`.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from ...core import determinant


def chi(d, eps, xp: Any = jnp):
    """χ(D, ε) = (D + √(ε² + D²))/2, the regularized determinant of Garanzha et al. 2021.

    Written as ε²/(2(√(ε² + D²) − D)) for D < 0: the sum cancels to 0 in floating point once |D| ≫ ε
    (float64: D = −100, ε = 10⁻⁶), which made the energy infinite.

    **Arguments:**

    - `d`: determinants, any shape.
    - `eps`: the regularization ε > 0 (a scalar).
    - `xp`: the array module, `jax.numpy` (default) or `numpy`.

    **Returns:** χ, the shape of `d`; positive for every `d`.

    >>> import numpy as np
    >>> float(chi(np.float64(1.0), 0.0, np))
    1.0
    """
    r = xp.sqrt(eps**2 + d**2)
    neg = d < 0
    return xp.where(neg, 0.5 * eps**2 / xp.where(neg, r - d, 1.0), 0.5 * (d + r))


def garanzha_terms(fro2, d, eps, theta: float = 1.0 / 128, xp: Any = jnp):
    """f = (1−θ) ‖J‖²_F / (3 χ^{2/3}) + θ (det² + 1)/(2χ), from ``fro2`` = ‖J‖²_F and ``d`` = det J.

    **Arguments:**

    - `fro2`: squared Frobenius norms of the Jacobians, any shape.
    - `d`: their determinants, the same shape.
    - `eps`: the regularization ε of :func:`chi`.
    - `theta`: the weight θ of the volume term.
    - `xp`: the array module, `jax.numpy` (default) or `numpy`.

    **Returns:** the energy density, the shape of `d`.
    """
    c = chi(d, eps, xp)
    return (1 - theta) * fro2 / (3.0 * c ** (2.0 / 3.0)) + theta * (d**2 + 1.0) / (2.0 * c)


def garanzha_density(j, eps, theta: float = 1.0 / 128):
    """Garanzha et al. 2021, per element: :func:`garanzha_terms` of ``j``.

    χ > 0 for every det, so it is finite on inverted elements; as ε → 0 it becomes a barrier.

    **Arguments:**

    - `j`: Jacobians, shape `(..., 3, 3)`.
    - `eps`: the regularization ε.
    - `theta`: the weight θ of the volume term.

    **Returns:** the density, shape `(...)`. At the identity it is 1:

    >>> import jax.numpy as jnp
    >>> round(float(garanzha_density(jnp.eye(3), 1e-9)), 6)
    1.0
    """
    d = determinant(j)  # before the Frobenius norm: the gradient then sums its terms in the order it always did
    return garanzha_terms(jnp.sum(j**2, axis=(-2, -1)), d, eps, theta)
