"""Flip-avoiding steps: how far a map can move along a direction before any tet inverts.

For a tet with edge matrix E (columns y1−y0, y2−y0, y3−y0) moving along dE,
det(E + t·dE) = a0 + a1 t + a2 t² + a3 t³ with a0 = det E, a1 = tr(adj(E) dE),
a2 = tr(adj(dE) E), a3 = det dE. The largest safe step is the smallest positive root over all
tets (libigl's ``flip_avoiding_line_search``, Smith & Schaefer 2015).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, Int


def _adj(m):
    """Adjugate (transpose of the cofactor matrix) of 3×3 matrices: adj(M) M = det(M) I."""
    c0 = jnp.cross(m[..., :, 1], m[..., :, 2])
    c1 = jnp.cross(m[..., :, 2], m[..., :, 0])
    c2 = jnp.cross(m[..., :, 0], m[..., :, 1])
    return jnp.stack([c0, c1, c2], axis=-2)


def det_cubic(e: Float[Array, "tets 3 3"], de: Float[Array, "tets 3 3"]) -> Float[Array, "tets 4"]:
    """Coefficients (a0, a1, a2, a3) of det(E + t·dE)."""
    a0 = jnp.linalg.det(e)
    a1 = jnp.einsum("...ij,...ji->...", _adj(e), de)
    a2 = jnp.einsum("...ij,...ji->...", _adj(de), e)
    a3 = jnp.linalg.det(de)
    return jnp.stack([a0, a1, a2, a3], axis=-1)


def smallest_positive_root(coef: Float[Array, "tets 4"]) -> Float[Array, " tets"]:
    """Smallest t > 0 with a0 + a1 t + a2 t² + a3 t³ = 0, +inf if none (needs a0 > 0).

    Solved through s = 1/t: a0 s³ + a1 s² + a2 s + a3 = 0 is monic after dividing by a0 > 0, so
    no leading coefficient can vanish; the largest positive real s gives the smallest t.
    Near-real complex pairs (a double root: det touches 0) count as real, to be safe.
    """
    a0, a1, a2, a3 = (coef[..., i] for i in range(4))
    a0s = jnp.where(a0 > 0, a0, 1.0)
    b2, b1, b0 = a1 / a0s, a2 / a0s, a3 / a0s
    z, o = jnp.zeros_like(b0), jnp.ones_like(b0)
    comp = jnp.stack([jnp.stack([-b2, -b1, -b0], -1), jnp.stack([o, z, z], -1), jnp.stack([z, o, z], -1)], -2)
    roots = jnp.linalg.eigvals(comp)
    re, im = jnp.real(roots), jnp.imag(roots)
    real = jnp.abs(im) <= 1e-6 * jnp.maximum(1.0, jnp.abs(re))
    s = jnp.max(jnp.where(real & (re > 0), re, 0.0), axis=-1)
    t = jnp.where(s > 0, 1.0 / jnp.where(s > 0, s, 1.0), jnp.inf)
    return jnp.where(a0 > 0, t, 0.0)


def max_feasible_step(tets: Int[Array, "tets 4"], y: Float[Array, "n 3"], dy: Float[Array, "n 3"], ignore=None) -> Array:
    """Largest t such that every tet keeps det > 0 on the segment y + [0, t)·dy (+inf if unbounded).

    Tets already inverted at ``y`` give 0, unless ``ignore`` (bool per tet) leaves them out.

    >>> import jax.numpy as jnp
    >>> y = jnp.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> dy = jnp.zeros((4, 3)).at[3, 2].set(-2.0)      # apex moves down by 2 per unit t
    >>> float(max_feasible_step(jnp.array([[0, 1, 2, 3]]), y, dy))   # flat at z = 0: t = 1/2
    0.5
    """
    yt, dt = y[tets], dy[tets]
    e = jnp.swapaxes(yt[:, 1:] - yt[:, :1], -1, -2)
    de = jnp.swapaxes(dt[:, 1:] - dt[:, :1], -1, -2)
    t = smallest_positive_root(det_cubic(e, de))
    if ignore is not None:
        t = jnp.where(ignore, jnp.inf, t)
    return jnp.min(t)
