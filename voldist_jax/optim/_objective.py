"""The optimizer's objective, in optimistix's ``fn(y, args)`` form, and its variables.

:class:`MapParam` turns the optimization variables (movable rows, and boundary rows on a sphere)
into image points. :class:`Objective` holds only static choices (the energy's name and level);
the mesh, the map parametrization, the energy's parameters and the masks travel in
:class:`ObjectiveArgs`. A compiled step is therefore reused by every call on a mesh of the same
size.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..core import (
    EnergyParams,
    RestGeometry,
    count_true,
    determinant,
    get_energy,
    is_inverted,
    lift,
    mapped_jacobians,
    singular_values,
    vertex_jacobians_from_points,
    weighted_mean,
)


class MapParam(eqx.Module):
    """Full image points from the optimization variable: the movable rows (``x["movable"]``: the interior
    vertices, or every vertex but the fixed ones) and, on a sphere, the boundary rows (``x["boundary"]``).

    Calling it, ``param(x)``, gives the image points `(n, 3)`; with ``slide`` a boundary row is
    ``center + radius · u/|u|`` for its variable ``u``.

    **Fields:**

    - `y0`: the base image points, shape `(n, 3)`, float64: every row that is not a variable.
    - `free`: ids of the movable vertices (interior ones, or all but the fixed), shape `(m,)`, int: the
      rows of `x["movable"]` `(m, 3)`.
    - `bnd`: ids of the boundary vertices, shape `(b,)`, int: the rows of `x["boundary"]` `(b, 3)`.
    - `center`: the sphere's center, shape `(3,)`, float64.
    - `radius`: the sphere's radius, a scalar array, float64.
    - `slide`: whether the boundary rows are variables on the sphere (static).
    """

    y0: jax.Array
    free: jax.Array
    bnd: jax.Array
    center: jax.Array
    radius: jax.Array
    slide: bool = eqx.field(static=True)

    @eqx.filter_jit  # one program when called outside jit (inside jit it is inlined), not one eager op per line
    def __call__(self, x):
        y = self.y0.at[self.free].set(x["movable"])
        if self.slide:
            u = x["boundary"]
            y = y.at[self.bnd].set(self.center + self.radius * u / jnp.linalg.norm(u, axis=1, keepdims=True))
        return y

    @eqx.filter_jit  # one program (not a handful of eager ops, each compiled on its own per process)
    def variables(self):
        """The variables of ``y0``: ``{"movable": (m, 3)}``, plus ``{"boundary": (b, 3)}`` (offsets from the
        center) with ``slide``."""
        x = {"movable": self.y0[self.free]}
        if self.slide:
            x["boundary"] = self.y0[self.bnd] - self.center
        return x

    def held(self, x) -> MapParam:
        """The same variables with the boundary held where ``x`` puts it."""
        return MapParam(self(x), self.free, self.bnd, self.center, self.radius, False)


@jax.jit
def mean_scale(rest: RestGeometry, y) -> jax.Array:
    """(total image volume / total rest volume)^(1/3), the map's mean linear scale.

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry`.
    - `y`: image points, shape `(n, 3)`, float.

    **Returns:** the scale, a scalar array of `y`'s dtype. A tet doubled in size has scale 2:

    >>> import numpy as np
    >>> from voldist_jax.core import TetMesh, rest_geometry
    >>> m = TetMesh(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 1, 2, 3]]))
    >>> round(float(mean_scale(rest_geometry(m), 2 * m.points)), 6)
    2.0
    """
    yt = y[rest.tets]
    v = determinant(yt[:, 1:] - yt[:, :1]) / 6.0
    v = jnp.where(rest.volumes > 0, v, 0.0)  # the padding tets of a size bucket weigh nothing (every real one > 0)
    return (jnp.abs(jnp.sum(v)) / jnp.sum(rest.volumes)) ** (1.0 / 3.0)


class ObjectiveArgs(eqx.Module):
    """The data of the objective (all arrays: traced, not baked into the compiled step).

    ``keep_t`` / ``keep_v``: tets / vertices that count (None: all). Those inverted beyond repair
    are left out of the energy and of the +inf guard, so the rest of the map can be optimized.

    **Fields:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry` (`n` vertices, `t` tets).
    - `param`: the :class:`MapParam` from the variables to image points.
    - `params`: the energy's :class:`~voldist_jax.core.EnergyParams` (λ, δ, ...), float64 scalars.
    - `scale`: the map's mean scale (:func:`mean_scale`), a scalar; the energies see `y / scale`.
    - `keep_t`: shape `(t,)`, bool, or None. `keep_v`: shape `(n,)`, bool, or None.
    """

    rest: RestGeometry
    param: MapParam
    params: EnergyParams
    scale: jax.Array
    keep_t: jax.Array | None = None
    keep_v: jax.Array | None = None


def points_energy(energy: str, level: str, y, args: ObjectiveArgs, sigma_method: str = "jacobi", tet_energy=None):
    """The energy of image points ``y``; +inf if any kept tet is inverted (to working precision).

    The energies see the map divided by its mean scale (K is scale-free anyway). The vertex (Eq. 15)
    and tet Jacobians go through one singular-value call, so value and gradient compile one σ kernel,
    not two; the same values as ``vertex_energy`` + ``tet_energy``.

    **Arguments:**

    - `energy`: a name from :data:`voldist_jax.ENERGIES`.
    - `level`: ``"vertex"``, ``"tet"`` or ``"both"`` (:data:`~voldist_jax.optim.LEVELS`).
    - `y`: image points, shape `(n, 3)`, float64.
    - `args`: the :class:`ObjectiveArgs` (`param` is not used).
    - `sigma_method`: the 3×3 singular-value kernel, ``"jacobi"`` or ``"lapack"``.
    - `tet_energy`: with level ``"both"``, another energy for the tet term (None: `energy`); ``target='max'``
      keeps Eq. 28 there as the barrier while the vertex term is the p-norm.

    **Returns:** the energy, a scalar array of `y`'s dtype (`inf` where a kept tet is inverted).
    """
    rest = args.rest
    y = y / args.scale
    jt = mapped_jacobians(rest, y)
    nt = jt.shape[0]
    vertex = level in ("vertex", "both")
    jac = jnp.concatenate([jt, vertex_jacobians_from_points(rest, y, "volume")]) if vertex else jt
    sig, det = singular_values(jac, sigma_method), determinant(jac)
    inv = is_inverted(jax.lax.stop_gradient(sig[:nt]), det[:nt])
    bad = count_true(inv if args.keep_t is None else inv & args.keep_t) > 0
    if tet_energy is None or level != "both":
        per = lift(get_energy(energy))(sig, det, args.params)
        per_t, per_v = per[:nt], per[nt:]
    else:
        per_t = lift(get_energy(tet_energy))(sig[:nt], det[:nt], args.params)
        per_v = lift(get_energy(energy))(sig[nt:], det[nt:], args.params)
    e = jnp.zeros((), per_t.dtype)
    if vertex:
        e = e + weighted_mean(per_v, rest.cell_volumes, args.keep_v)
    if level in ("tet", "both"):
        e = e + weighted_mean(per_t, rest.volumes, args.keep_t)
    return jnp.where(bad, jnp.inf, e)


class Objective(eqx.Module):
    """``fn(x, args) -> (energy, None)`` over the optimization variables (optimistix's contract).

    Only the energy's name and its level are part of the function; everything else is in ``args``.

    **Fields** (all static): `energy`, a name from :data:`voldist_jax.ENERGIES`; `level`, one of
    :data:`~voldist_jax.optim.LEVELS`; `sigma_method`, ``"jacobi"`` or ``"lapack"``; `tet_energy`, the tet
    term's energy at level ``"both"`` where it is not `energy` (None: the same).

    **Call:** `fn(x, args)` with `x` the variables of `args.param` (a dict of `(m, 3)` arrays) and `args`
    an :class:`ObjectiveArgs`; returns `(E, None)`, `E` a float64 scalar.
    """

    energy: str = eqx.field(static=True)
    level: str = eqx.field(static=True)
    sigma_method: str = eqx.field(static=True, default="jacobi")
    tet_energy: str | None = eqx.field(static=True, default=None)

    def __call__(self, x, args: ObjectiveArgs):
        return points_energy(self.energy, self.level, args.param(x), args, self.sigma_method, self.tet_energy), None


@eqx.filter_jit
def objective_value(fn: Objective, x, args: ObjectiveArgs):
    """The objective's value, compiled once per (energy, level, mesh size).

    **Arguments:** `fn`, an :class:`Objective`; `x`, its variables (a dict of `(m, 3)` arrays); `args`, the
    :class:`ObjectiveArgs`.

    **Returns:** `E`, a float64 scalar array.
    """
    return fn(x, args)[0]


def start_energy(fn: Objective, y, args: ObjectiveArgs):
    """The energy of image points ``y`` (the start map itself; +inf if it inverts tets)."""
    return points_value_and_grad(fn, y, points_args(args))[0]


def points_args(args: ObjectiveArgs) -> ObjectiveArgs:
    """``args`` without the map parametrization: what an energy of image points needs. The same for
    every parametrization of one mesh (held or sliding boundary), so they share compiled programs."""
    return ObjectiveArgs(args.rest, None, args.params, args.scale, args.keep_t, args.keep_v)  # type: ignore[arg-type]


@eqx.filter_jit
def points_value_and_grad(fn: Objective, y, pargs: ObjectiveArgs):
    """(E, ∂E/∂y) of image points ``y`` (``pargs`` from :func:`points_args`): compiled once per energy,
    level and mesh size, whatever the optimization variables are."""
    return jax.value_and_grad(lambda yy: points_energy(fn.energy, fn.level, yy, pargs, fn.sigma_method, fn.tet_energy))(
        y
    )


@eqx.filter_jit
def pull_back(param: MapParam, x, gy):
    """∂E/∂x from ∂E/∂y by the chain rule through ``param`` (its VJP at ``x``)."""
    return jax.vjp(param, x)[1](gy)[0]


def value_and_grad_x(fn: Objective, x, args: ObjectiveArgs, pargs: ObjectiveArgs | None = None):
    """(E, ∂E/∂x) of the optimization variables: :func:`points_value_and_grad` at ``param(x)``, pulled back."""
    e, gy = points_value_and_grad(fn, args.param(x), pargs or points_args(args))
    return e, pull_back(args.param, x, gy)


def make_args(
    rest, param, lam: float, delta: float, scale, keep_t=None, keep_v=None, power: float = 1.0, power_scale: float = 1.0
) -> ObjectiveArgs:
    """:class:`ObjectiveArgs` with the energy parameters as float64 arrays (so they are traced).

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry`.
    - `param`: the :class:`MapParam`.
    - `lam`, `delta`: λ of Eq. 28 and the smooth max's δ.
    - `scale`: the map's mean scale (:func:`mean_scale`).
    - `keep_t`, `keep_v`: bool masks `(t,)` and `(n,)` of the tets and vertices that count; None: all.
    - `power`, `power_scale`: p and s of the p-norm energy ``(K+lambda*C_smooth)^p`` (the others ignore them).

    **Returns:** the :class:`ObjectiveArgs`.
    """
    params = EnergyParams(
        lam=jnp.asarray(lam, jnp.float64),
        delta=jnp.asarray(delta, jnp.float64),
        exp_scale=jnp.asarray(1.0, jnp.float64),
        power=jnp.asarray(power, jnp.float64),
        power_scale=jnp.asarray(power_scale, jnp.float64),
    )
    return ObjectiveArgs(rest, param, params, jnp.asarray(scale), keep_t, keep_v)
