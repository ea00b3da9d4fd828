"""Singular values of 3×3 Jacobians: exact and the paper's sampled estimator (Eq. 16); det.

Both return σ1 ≥ σ2 ≥ σ3 ≥ 0 with shape ``(..., 3)``; the sign of det is kept separately
(:func:`determinant`, the triple product). The exact values come from one of two kernels
(``method``): ``"jacobi"`` (default; :mod:`._svd3`, pure JAX array ops, a tie-safe derivative) or
``"lapack"`` (``jnp.linalg.svd``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import VoldistError
from ._names import SIGMA_METHODS
from ._svd3 import signed_det_3x3, singular_values_3x3


def determinant(j: Float[Array, "... 3 3"]) -> Float[Array, ...]:
    """det of each 3×3 matrix, as the triple product of its rows (signed).

    **Arguments:**

    - `j`: matrices (Jacobians), shape `(..., 3, 3)`, float.

    **Returns:** det, shape `(...)`, in the dtype of `j`.

    >>> float(determinant(jnp.diag(jnp.array([1., 3., -2.]))))
    -6.0
    """
    return signed_det_3x3(j)


@functools.partial(jax.jit, static_argnames=("method", "unroll"))
def singular_values(j: Float[Array, "... 3 3"], method: str = "jacobi", unroll: bool = False) -> Float[Array, "... 3"]:
    """Exact singular values σ1 ≥ σ2 ≥ σ3 (``method``: ``"jacobi"`` or ``"lapack"``; ``unroll``: the
    Jacobi sweeps as straight-line code, the same values; on the CPU, batches of
    more than :data:`._svd3.BLOCKED_ABOVE` matrices go block by block, see :func:`._svd3.blocked`).

    **Arguments:**

    - `j`: matrices (Jacobians), shape `(..., 3, 3)`, float.
    - `method`: ``"jacobi"`` (:func:`~voldist_jax.core.singular_values_3x3`) or ``"lapack"``.
    - `unroll`: Jacobi only; the same values.

    **Returns:** σ, shape `(..., 3)`, in the dtype of `j`, descending, ≥ 0.

    **Raises:** :class:`VoldistError` for an unknown `method`.

    >>> singular_values(jnp.diag(jnp.array([1., 3., 2.]))).tolist()
    [3.0, 2.0, 1.0]
    """
    if method == "jacobi":
        return singular_values_3x3(j, unroll)
    if method == "lapack":
        return jnp.linalg.svd(j, compute_uv=False)
    raise VoldistError(f"sigma_method must be one of {list(SIGMA_METHODS)}, got {method!r}")


def sphere_directions(m: int) -> np.ndarray:
    """``m`` unit directions spread over the upper hemisphere (Fibonacci lattice), shape (m, 3).

    ‖J h‖ = ‖J(-h)‖, so a hemisphere covers every direction once.

    **Arguments:**

    - `m`: the number of directions, ≥ 3.

    **Returns:** unit vectors with z > 0, shape `(m, 3)`, float64.

    **Raises:** :class:`ValueError` for `m` < 3.

    >>> h = sphere_directions(4)
    >>> h.shape, bool(np.allclose(np.linalg.norm(h, axis=1), 1.0)), bool((h[:, 2] > 0).all())
    ((4, 3), True, True)
    """
    if m < 3:
        raise ValueError(f"need at least 3 sampling directions, got m={m}")
    i = np.arange(m) + 0.5
    z = 1.0 - i / m  # z in (0, 1]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def sampled_singular_values(
    j: Float[Array, "... 3 3"], directions: Float[Array, "m 3"], det: Float[Array, ...] | None = None
) -> Float[Array, "... 3"]:
    """The paper's estimator (Sec. 2.1, Eq. 16).

    σ1 ≈ max_k ‖J h_k‖, σ3 ≈ min_k ‖J h_k‖ over the sampled unit directions h_k, and
    σ2 = |det| / (σ1 σ3), with ``det`` either det(J) (default) or a weighted average of tet
    volume ratios (Eq. 17). Converges to the exact values as the directions fill the sphere.

    **Arguments:**

    - `j`: matrices (Jacobians), shape `(..., 3, 3)`, float.
    - `directions`: unit directions h_k, shape `(m, 3)`, float (:func:`sphere_directions`).
    - `det`: the determinant to use, shape `(...)`; `None`: det(J).

    **Returns:** the estimates (σ1, σ2, σ3), shape `(..., 3)`, in the dtype of `j`.

    For J = diag(3, 2, 1), the axis directions are exact: σ1 = 3, σ3 = 1, σ2 = 6 / 3 = 2.

    >>> import jax.numpy as jnp
    >>> sampled_singular_values(jnp.diag(jnp.array([3., 2., 1.])), jnp.eye(3)).tolist()
    [3.0, 2.0, 1.0]
    """
    h = jnp.asarray(directions, dtype=j.dtype)
    norms = jnp.linalg.norm(jnp.einsum("...ab,kb->...ka", j, h), axis=-1)
    s1 = norms.max(axis=-1)
    s3 = norms.min(axis=-1)
    d = determinant(j) if det is None else det
    s2 = jnp.abs(d) / (s1 * s3)
    return jnp.stack([s1, s2, s3], axis=-1)
