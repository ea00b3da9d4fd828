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
    vertices, or every vertex but the fixed ones) and, on a sphere, the boundary rows (``x["boundary"]``)."""

    y0: jax.Array
    free: jax.Array  # indices of the movable vertices (interior ones, or all but the fixed); the "movable" rows
    bnd: jax.Array  # indices of boundary vertices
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
        x = {"movable": self.y0[self.free]}
        if self.slide:
            x["boundary"] = self.y0[self.bnd] - self.center
        return x

    def held(self, x) -> MapParam:
        """The same variables with the boundary held where ``x`` puts it."""
        return MapParam(self(x), self.free, self.bnd, self.center, self.radius, False)


@jax.jit
def mean_scale(rest: RestGeometry, y) -> jax.Array:
    """(total image volume / total rest volume)^(1/3), the map's mean linear scale."""
    yt = y[rest.tets]
    v = determinant(yt[:, 1:] - yt[:, :1]) / 6.0
    return (jnp.abs(jnp.sum(v)) / jnp.sum(rest.volumes)) ** (1.0 / 3.0)


class ObjectiveArgs(eqx.Module):
    """The data of the objective (all arrays: traced, not baked into the compiled step).

    ``keep_t`` / ``keep_v``: tets / vertices that count (None: all). Those inverted beyond repair
    are left out of the energy and of the +inf guard, so the rest of the map can be optimized.
    """

    rest: RestGeometry
    param: MapParam
    params: EnergyParams
    scale: jax.Array
    keep_t: jax.Array | None = None
    keep_v: jax.Array | None = None


def points_energy(energy: str, level: str, y, args: ObjectiveArgs, sigma_method: str = "jacobi"):
    """The energy of image points ``y``; +inf if any kept tet is inverted (to working precision).

    The energies see the map divided by its mean scale (K is scale-free anyway). The vertex (Eq. 15)
    and tet Jacobians go through one singular-value call (one compiled kernel: 8.2 → 5.5 s to
    compile value and gradient at 29k tets); the same values as ``vertex_energy`` + ``tet_energy``.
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
    per = lift(get_energy(energy))(sig, det, args.params)
    e = jnp.zeros((), per.dtype)
    if vertex:
        e = e + weighted_mean(per[nt:], rest.cell_volumes, args.keep_v)
    if level in ("tet", "both"):
        e = e + weighted_mean(per[:nt], rest.volumes, args.keep_t)
    return jnp.where(bad, jnp.inf, e)


class Objective(eqx.Module):
    """``fn(x, args) -> (energy, None)`` over the optimization variables (optimistix's contract).

    Only the energy's name and its level are part of the function; everything else is in ``args``.
    """

    energy: str = eqx.field(static=True)
    level: str = eqx.field(static=True)
    sigma_method: str = eqx.field(static=True, default="jacobi")

    def __call__(self, x, args: ObjectiveArgs):
        return points_energy(self.energy, self.level, args.param(x), args, self.sigma_method), None


@eqx.filter_jit
def objective_value(fn: Objective, x, args: ObjectiveArgs):
    """The objective's value, compiled once per (energy, level, mesh size)."""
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
    return jax.value_and_grad(lambda yy: points_energy(fn.energy, fn.level, yy, pargs, fn.sigma_method))(y)


@eqx.filter_jit
def pull_back(param: MapParam, x, gy):
    """∂E/∂x from ∂E/∂y by the chain rule through ``param`` (its VJP at ``x``)."""
    return jax.vjp(param, x)[1](gy)[0]


def value_and_grad_x(fn: Objective, x, args: ObjectiveArgs, pargs: ObjectiveArgs | None = None):
    """(E, ∂E/∂x) of the optimization variables: :func:`points_value_and_grad` at ``param(x)``, pulled back."""
    e, gy = points_value_and_grad(fn, args.param(x), pargs or points_args(args))
    return e, pull_back(args.param, x, gy)


def make_args(rest, param, lam: float, delta: float, scale, keep_t=None, keep_v=None) -> ObjectiveArgs:
    """:class:`ObjectiveArgs` with the energy parameters as float64 arrays (so they are traced)."""
    params = EnergyParams(
        lam=jnp.asarray(lam, jnp.float64),
        delta=jnp.asarray(delta, jnp.float64),
        exp_scale=jnp.asarray(1.0, jnp.float64),
    )
    return ObjectiveArgs(rest, param, params, jnp.asarray(scale), keep_t, keep_v)
