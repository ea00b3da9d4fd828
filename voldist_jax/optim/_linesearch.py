"""Flip-avoiding steps: how far a map can move along a direction before any tet inverts.

For a tet with edge matrix E (columns y1−y0, y2−y0, y3−y0) moving along dE,
det(E + t·dE) = a0 + a1 t + a2 t² + a3 t³ with a0 = det E, a1 = tr(adj(E) dE),
a2 = tr(adj(dE) E), a3 = det dE. The largest safe step is the smallest positive root over all
tets (libigl's ``flip_avoiding_line_search``, Smith & Schaefer 2015).

:class:`FlipAvoidingBacktracking` is an optimistix search built on it: it never accepts a step
that crosses a flip.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from equinox.internal import ω
from jaxtyping import Array, Float, Int

from ..core import determinant


def _adj(m):
    """Adjugate (transpose of the cofactor matrix) of 3×3 matrices: adj(M) M = det(M) I."""
    c0 = jnp.cross(m[..., :, 1], m[..., :, 2])
    c1 = jnp.cross(m[..., :, 2], m[..., :, 0])
    c2 = jnp.cross(m[..., :, 0], m[..., :, 1])
    return jnp.stack([c0, c1, c2], axis=-2)


def det_cubic(e: Float[Array, "tets 3 3"], de: Float[Array, "tets 3 3"]) -> Float[Array, "tets 4"]:
    """Coefficients (a0, a1, a2, a3) of det(E + t·dE).

    **Arguments:**

    - `e`: edge matrices E, shape `(tets, 3, 3)`, float.
    - `de`: their directions dE, the same shape.

    **Returns:** the coefficients, shape `(tets, 4)`. For E = dE = I, det((1 + t) I) = 1 + 3t + 3t² + t³:

    >>> import jax.numpy as jnp
    >>> det_cubic(jnp.eye(3)[None], jnp.eye(3)[None]).tolist()
    [[1.0, 3.0, 3.0, 1.0]]
    """
    a0 = determinant(e)
    a1 = jnp.einsum("...ij,...ji->...", _adj(e), de)
    a2 = jnp.einsum("...ij,...ji->...", _adj(de), e)
    a3 = determinant(de)
    return jnp.stack([a0, a1, a2, a3], axis=-1)


def smallest_positive_root(coef: Float[Array, "tets 4"]) -> Float[Array, " tets"]:
    """Smallest t > 0 with a0 + a1 t + a2 t² + a3 t³ = 0, +inf if none (needs a0 > 0).

    Solved through s = 1/t: s³ + b2 s² + b1 s + b0 = 0 (b_k = a_{3-k}/a0, monic since a0 > 0), whose
    largest positive real root gives the smallest t. Closed form, branch-free: with s = x − b2/3,
    x³ + p x + q = 0 has one real root (Cardano, in the cancellation-free form x = u − p/(3u),
    u = ∛(−q/2 − sign(q)√Δ)) where Δ = (q/2)² + (p/3)³ > 0, else three, the largest
    2√(−p/3) cos(φ/3) (Viète). Two Newton steps on the cubic polish it (kept where |p(s)| falls). A
    near-double complex pair (|Im| ≤ 10⁻⁶ max(1, |Re|): det touches 0) counts as real, to be safe.
    It replaced ``jnp.linalg.eigvals`` of the companion matrices (batched LAPACK ``geev``, one
    general eigenproblem per tet, for a root the closed form gives in a few fused elementwise ops);
    on random cubics both agree to 3·10⁻¹⁴, at double and triple roots (ill-conditioned) to 3·10⁻⁵.

    **Arguments:**

    - `coef`: the coefficients (a0, a1, a2, a3) of :func:`det_cubic`, shape `(tets, 4)`, float.

    **Returns:** t per tet, shape `(tets,)`: `inf` where no root is positive, 0 where a0 ≤ 0 (already
    inverted).

    >>> import jax.numpy as jnp
    >>> round(float(smallest_positive_root(jnp.array([[6.0, -11.0, 6.0, -1.0]]))[0]), 6)  # (1 − t)(2 − t)(3 − t)
    1.0
    """
    a0, a1, a2, a3 = (coef[..., i] for i in range(4))
    a0s = jnp.where(a0 > 0, a0, 1.0)
    b2, b1, b0 = a1 / a0s, a2 / a0s, a3 / a0s
    sh = b2 / 3.0
    p = b1 - b2 * sh
    h = 0.5 * ((2.0 * sh * sh - b1) * sh + b0)  # q/2
    disc = h * h + (p / 3.0) ** 3
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    u = jnp.cbrt(-h - jnp.where(h >= 0, sq, -sq))
    us = jnp.where(u != 0, u, 1.0)
    x1 = jnp.where(u != 0, u - p / (3.0 * us), 0.0)  # the one real root (Δ > 0)
    im = 0.5 * 3.0**0.5 * jnp.abs(jnp.where(u != 0, u + p / (3.0 * us), 0.0))
    re_pair = -0.5 * x1 - sh  # the complex pair's real part
    near = im <= 1e-6 * jnp.maximum(1.0, jnp.abs(re_pair))
    s_one = jnp.maximum(x1 - sh, jnp.where(near, re_pair, -jnp.inf))
    m = jnp.sqrt(jnp.maximum(-p / 3.0, 0.0))
    ms = jnp.where(m > 0, m, 1.0)
    s_three = 2.0 * m * jnp.cos(jnp.arccos(jnp.clip(-h / (ms * ms * ms), -1.0, 1.0)) / 3.0) - sh
    s = jnp.where(disc > 0, s_one, s_three)
    for _ in range(2):
        ps = ((s + b2) * s + b1) * s + b0
        dps = (3.0 * s + 2.0 * b2) * s + b1
        sn = s - ps / jnp.where(dps != 0, dps, 1.0)
        pn = ((sn + b2) * sn + b1) * sn + b0
        s = jnp.where((dps != 0) & (jnp.abs(pn) < jnp.abs(ps)), sn, s)
    t = jnp.where(s > 0, 1.0 / jnp.where(s > 0, s, 1.0), jnp.inf)
    return jnp.where(a0 > 0, t, 0.0)


def max_feasible_step(
    tets: Int[Array, "tets 4"], y: Float[Array, "n 3"], dy: Float[Array, "n 3"], ignore=None
) -> Array:
    """Largest t such that every tet keeps det > 0 on the segment y + [0, t)·dy (+inf if unbounded).

    Tets already inverted at ``y`` give 0, unless ``ignore`` (bool per tet) leaves them out.

    **Arguments:**

    - `tets`: the tets, shape `(tets, 4)`, int.
    - `y`: image points, shape `(n, 3)`, float.
    - `dy`: the direction, shape `(n, 3)`.
    - `ignore`: shape `(tets,)`, bool: tets left out of the bound; None: none.

    **Returns:** t, a scalar array (`inf` if no tet flips along `dy`).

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


class _SearchState(eqx.Module):
    step_size: jax.Array


class FlipAvoidingBacktracking(optx.AbstractSearch):
    """Backtracking Armijo search that never accepts a step crossing a tet flip.

    ``to_points`` maps the optimization variable to image points (a callable pytree such as
    :class:`~voldist_jax.optim.MapParam`); ``tets`` are the mesh's tets. Both are
    pytree fields, not static, so one compiled solver step serves every mesh of the same size.
    A trial is accepted only if the whole segment to it is flip-free (:func:`max_feasible_step`
    > 1), the energy is finite and the Armijo condition holds. After a rejection the step shrinks
    by ``decrease_factor``, or to ``safety · t`` of the trial if that is smaller, so the next
    trial lies before the first flip. ``ignore`` (bool per tet) leaves tets out of the test.
    ``cones`` (outward boundary triangles), with a sliding boundary: the cone tets (``to_points.center``,
    a, b, c) join the test, so no boundary triangle turns to face the sphere's center either (with
    every tet positive, a triangle can still fold if an interior vertex leaves the ball beside it).
    Triangles already folded (det ≤ 0) at the current point are left out of that bound. The Newton
    solver's sliding stage uses it; for L-BFGS it stalled on the qc_tool bunny (K̄ 32 after 46 steps
    against 16.4 after 60 without it, no triangle folded either way), so there the result is checked.

    **Fields:**

    - `to_points`: variables → image points `(n, 3)`; with `cones`, it has a `center` `(3,)`.
    - `tets`: the mesh's tets, shape `(tets, 4)`, int.
    - `ignore`: shape `(tets,)`, bool, or None: tets left out of the flip test.
    - `cones`: the outward boundary triangles, shape `(faces, 3)`, int, or None (no cone test).
    - `decrease_factor`: the step's shrink factor after a rejection.
    - `slope`: the Armijo constant.
    - `step_init`: the first trial step (and the one after an acceptance).
    - `safety`: the fraction of the first flip a step shrinks to after a rejection before a flip.
    """

    to_points: eqx.Module
    tets: Int[Array, "tets 4"]
    ignore: jax.Array | None = None
    cones: Int[Array, "faces 3"] | None = None
    decrease_factor: float = 0.5
    slope: float = 1e-4
    step_init: float = 1.0
    safety: float = 0.8

    def max_step(self, y, y_diff):
        """The first step length along ``y_diff`` at which a tet (or, with ``cones``, a cone tet) flips.

        **Arguments:** `y`, the variables; `y_diff`, a direction shaped like `y`.

        **Returns:** t, a scalar array (`inf` if none flips).
        """
        ya = self.to_points(y)
        yb = self.to_points((y**ω + y_diff**ω).ω)
        t = max_feasible_step(self.tets, ya, yb - ya, ignore=self.ignore)
        if self.cones is not None:
            center = self.to_points.center  # type: ignore[attr-defined]
            cone = jnp.concatenate([jnp.full((self.cones.shape[0], 1), ya.shape[0]), self.cones], axis=1)
            ya_c = jnp.concatenate([ya, center[None]])
            dy_c = jnp.concatenate([yb - ya, jnp.zeros((1, 3), ya.dtype)])
            folded = determinant(ya[self.cones] - center) <= 0  # already folded here: not a bound
            t = jnp.minimum(t, max_feasible_step(cone, ya_c, dy_c, ignore=folded))
        return t

    def init(self, y, f_info_struct):
        return _SearchState(step_size=jnp.array(self.step_init))

    def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
        y_diff = (y_eval**ω - y**ω).ω
        t = self.max_step(y, y_diff)
        feasible = t > 1.0
        predicted = f_info.compute_grad_dot(y_diff)
        f_diff = f_eval_info.as_min() - f_info.as_min()
        ok = jnp.isfinite(f_eval_info.as_min()) & (f_diff <= self.slope * predicted) & (predicted <= 0)
        accept = first_step | (ok & feasible)
        shrink = jnp.where(feasible, self.decrease_factor, jnp.minimum(self.decrease_factor, self.safety * t))
        step_size = jnp.where(accept, self.step_init, shrink * state.step_size)
        return step_size, accept, optx.RESULTS.successful, _SearchState(step_size=step_size)
