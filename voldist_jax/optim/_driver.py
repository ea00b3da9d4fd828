"""Minimize a distortion energy (default: Eq. 28, ΣK + λC) over interior vertex positions.

Stages of :func:`optimize_map`: (1) optionally refine tets whose four vertices are all on the
boundary (:mod:`._refine`); (2) with ``boundary='sphere'``, unfold the boundary image on the
start's sphere (:mod:`._sphere`); (3) untangle an inverted start (:mod:`._untangle`); (4) minimize
the energy (:mod:`._objective`) with a solver whose line search never steps past a flip
(:mod:`._linesearch`, :mod:`._solvers`). Boundary vertices keep the start map's positions bitwise
(or slide on the sphere).

The library never prints: progress lines go to ``progress`` (a callable) or, without one, to the
``voldist_jax`` logger at INFO level.
"""

from __future__ import annotations

import inspect
import logging
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..core._jacobian import RestGeometry, rest_geometry
from ..core._mesh import TetMesh, signed_volumes
from ..core._precision import in_float64
from ..core._stats import compiled_fields, count_true
from ._linesearch import FlipAvoidingBacktracking
from ._linsolve import linear_solver_name
from ._newton import hessian_blocks, newton_parts, run_newton
from ._objective import (
    MapParam,
    Objective,
    make_args,
    mean_scale,
    objective_value,
    points_args,
    points_value_and_grad,
    start_energy,
    value_and_grad_x,
)
from ._options import OptimizeOptions, OptimizeResult
from ._refine import pinned_vertices, refine_all_boundary_tets
from ._ring_untangle import untangle_rings
from ._sliding import sphere_tangent_blocks
from ._solvers import recorder, run_jaxopt, run_optimistix
from ._sphere import fit_boundary_sphere, report_folded_boundary, untangle_boundary_on_sphere
from ._untangle import untangle_start

logger = logging.getLogger("voldist_jax")


@in_float64  # the flip test, the +inf guard and the bitwise boundary need it
def optimize_map(
    source: TetMesh,
    init,
    options: OptimizeOptions | None = None,
    *,
    progress: Callable | None = None,
    fixed=None,
    **kwargs,
) -> OptimizeResult:
    """Minimize ``options.energy`` over the movable vertices (by default the interior ones) of ``source → init``.

    Options are an :class:`OptimizeOptions`, or its fields as keywords (``lam=2.0``), which
    replace those of ``options``. ``energy``: a name from :data:`voldist_jax.ENERGIES`; default
    ``K+lambda*C_smooth`` (Eq. 28 with smooth maxima, δ = ``delta``: the max in K and C has a
    kink where its two arguments meet, which stalls quasi-Newton methods, and the smooth max is
    within δ/2 of it). ``level``: ``vertex`` (Eq. 15 Jacobians, the paper's Eq. 28), ``tet``
    (per tet, volume-weighted) or ``both`` (default: their sum). A vertex-averaged Jacobian does
    not see one tet of its ring flattening, so with ``vertex`` alone the descent drives single
    tets towards det = 0, where the flip-free line search can only take tiny steps and the solver
    stalls; the per-tet term is +inf at det = 0 and keeps them open. ``boundary``: ``fixed``
    (bitwise), ``sphere`` (boundary vertices slide on the sphere fitted to the start's
    boundary) or ``free`` (every vertex moves). ``fixed``: vertex ids held bitwise where ``init``
    puts them; every other vertex, boundary included, is a variable (positional constraints, as
    in ABCD; not with ``boundary='sphere'``). ``progress``: a callable that receives each
    progress line (step, energy, K̄, max K, inverted count); without one they go to the ``voldist_jax`` logger.

    Runs in float64 whatever the global JAX setting. Never raises on failure to untangle: the
    result says so (``untangled=False``, ``n_inverted_after``) and holds the best map found.
    """
    opt = OptimizeOptions.from_kwargs(options, **kwargs)
    log = progress if progress is not None else logger.info
    y0 = source.image(init, name="init").astype(np.float64)
    t_start = time.perf_counter()
    mesh, y0, n_split, n_allb = _refine(source, y0, opt, log)
    rest = rest_geometry(mesh, dtype=jnp.float64)
    held = _held_vertices(mesh, opt, fixed, source.n_vertices)
    free = np.flatnonzero(~held)
    bnd = mesh.boundary_vertices
    c, r = (np.zeros(3), 1.0)
    ybase, sphere_repair = y0, None
    if opt.boundary == "fixed" and fixed is None:
        report_folded_boundary(mesh, y0, log)
    elif opt.boundary != "sphere":
        log(f"{int(held.sum())} vertices held fixed; {free.size} vertices (boundary included) move")
    else:
        c, r, sphere_repair = _unfold_on_sphere(mesh, y0, log)
        ybase = sphere_repair.points
    slide = opt.boundary == "sphere"
    param = MapParam(jnp.asarray(ybase), jnp.asarray(free), jnp.asarray(bnd), jnp.asarray(c), jnp.asarray(r), slide)
    x = param.variables()
    movable = np.zeros(mesh.n_vertices, bool)
    movable[free] = True
    held_bnd_movable = movable.copy()  # the sliding boundary is held while untangling
    movable[bnd] |= slide
    pinned = pinned_vertices(mesh, movable)
    k_pinned = _pinned_report(rest, ybase, pinned, log) if opt.level != "tet" else float("nan")
    scale = mean_scale(rest, jnp.asarray(y0))
    fn = Objective(opt.energy, opt.level, opt.sigma_method)
    args = make_args(rest, param, opt.lam, opt.delta, scale)
    n_inv_start = _n_inverted(rest, y0)
    n_inv_now = _n_inverted(rest, param(x))
    untangled, it_unt = True, 0
    if n_inv_now > 0:
        log(f"start map inverts {n_inv_now} tets: untangling (Garanzha et al. 2021, then local LP repair)")
        x, untangled, it_unt = untangle_start(
            mesh,
            rest,
            param,
            x,
            scale,
            opt.boundary,
            opt.untangle_steps,
            opt.untangle_eps0,
            log,
            opt.untangle_patch_rings,
        )
    e_before = float(start_energy(fn, jnp.asarray(y0), args))
    steps = accepted = 0
    converged = False
    keep_t = None
    if free.size and opt.max_steps > 0 and (not untangled or opt.level != "tet"):  # the fields decide what is left out
        f = compiled_fields(rest, param(x))
        # the masks on the host: eager jnp ops would each compile a program
        frozen_t = np.asarray(f["inverted_t"])
        frozen_v = _frozen_vertices(f)
        if not untangled:
            # optimize the rest: what stays inverted is left out of the energy, the guard and the step bound
            log(
                f"optimizing the rest of the map: {int(frozen_t.sum())} inverted tets and {int(frozen_v.sum())} "
                "vertices are left out of the energy"
            )
            keep_t = jax.device_put(~frozen_t)
            args = make_args(rest, param, opt.lam, opt.delta, scale, keep_t, jax.device_put(~frozen_v))
        elif bool(frozen_v.any()) and opt.level != "tet":
            # every tet is positive, but a ring average (Eq. 15) of positive Jacobians can still be
            # inverted; its vertex energy is +inf and would stop every step
            log(
                f"{int(frozen_v.sum())} vertices have an inverted ring-averaged Jacobian (Eq. 15) though no tet "
                "is inverted: untangling them with the tets (Garanzha rounds)"
            )
            x = untangle_rings(rest, param, x, scale, ~pinned_vertices(mesh, held_bnd_movable), log)
            frozen_v = _frozen_vertices(compiled_fields(rest, param(x)))
            if bool(frozen_v.any()):
                n_v = int(frozen_v.sum())
                log(f"{n_v} vertices keep an inverted ring average: they are left out of the vertex energy")
                args = make_args(rest, param, opt.lam, opt.delta, scale, None, jax.device_put(~frozen_v))
    history: list = []

    pargs = points_args(args)

    def value(xx):  # the energy for the record: one program per mesh size, whatever x is (held or sliding)
        return points_value_and_grad(fn, param(xx), pargs)[0]

    def monitor(xx):
        m = _monitor(compiled_fields(rest, param(xx)), rest.cell_volumes)
        return {k: (int(v) if k == "n_inverted" else float(v)) for k, v in m.items()}

    record = recorder(value, monitor, opt.report_every, log, history)
    record(0, 0, x, True)
    if free.size and opt.max_steps > 0:  # max_steps = 0: untangle only
        # Newton's sliding stage: no boundary triangle may fold either (see FlipAvoidingBacktracking's cones)
        cones = jnp.asarray(mesh.boundary_faces) if slide and opt.solver == "newton" else None
        search = FlipAvoidingBacktracking(param, rest.tets, None if keep_t is None else ~keep_t, cones=cones)
        if opt.solver == "newton":
            x, steps, accepted, converged = _run_newton(rest, param, fn, args, free, x, search, opt, record, log)
        elif opt.solver == "jaxopt_lbfgs":
            x, steps, accepted, converged = run_jaxopt(
                lambda xx: objective_value(fn, xx, args), x, search, opt.max_steps, opt.rtol, record
            )
        else:
            x, steps, accepted, converged = run_optimistix(
                opt.solver, fn, args, x, search, opt.max_steps, opt.rtol, opt.atol, record
            )
    y = np.array(param(x), dtype=np.float64)
    if opt.boundary != "sphere":
        y[held] = y0[held]  # already equal bitwise; this makes it explicit
    e_after = float(value(x))
    # inverted by sign, or flat to working precision (the measure's definition): count both
    n_after = max(int(np.sum(signed_volumes(y, mesh.tets) <= 0)), monitor(x)["n_inverted"])
    msg = "converged" if converged else "step budget reached"
    if not untangled:
        msg = "could not untangle the start map (the inverted tets were left out; the rest was optimized: " + msg + ")"
    if n_after:
        msg += f"; {n_after} tets inverted in the result"
    return OptimizeResult(
        mesh=mesh,
        points=y,
        init=y0,
        options=opt,
        energy_before=e_before,
        energy_after=e_after,
        steps=steps,
        accepted_steps=accepted,
        seconds=time.perf_counter() - t_start,
        solver=opt.solver,
        converged=bool(converged),
        n_inverted_after=n_after,
        n_inverted_start=n_inv_start,
        untangled=untangled,
        untangle_iterations=it_unt,
        n_split=n_split,
        all_boundary_tets=n_allb,
        sphere_repair=sphere_repair,
        n_pinned_vertices=int(pinned.sum()),
        K_max_pinned=k_pinned,
        history=history,
        message=msg,
        rest=rest,
    )


def _run_newton(rest, param, fn, args, free, x, search, opt, record, log):
    """Projected Newton (:mod:`._newton`) on ``fn``'s energy and level; with a sliding boundary its
    vertices are unknowns too, in the sphere's tangent directions (:func:`~._sliding.sphere_tangent_blocks`)."""
    slide = "boundary" in x
    unknowns = np.concatenate([free, np.asarray(param.bnd)]) if slide else free
    system, t_pattern = newton_parts(rest, param, opt.energy, opt.level, args, unknowns, opt.newton_hessian)
    log(
        f"newton: {3 * system.n_free} unknowns{' (boundary sliding)' if slide else ''}, {system.n_blocks} 3x3 "
        f"blocks ({opt.newton_hessian} Hessian, {t_pattern:.2f} s), "
        f"linear solver {linear_solver_name(opt.linear_solver)}"
    )

    pargs = points_args(args)

    def vg(xx):
        return value_and_grad_x(fn, xx, args, pargs)

    def hess(xx):
        y = param(xx)
        h = np.asarray(hessian_blocks(opt.energy, system.groups, y, args.scale, args.params, system.n_blocks))
        return sphere_tangent_blocks(system, h, np.asarray(xx["boundary"]), float(param.radius)) if slide else h

    step_bound = lambda xx, dx: _max_step(search, xx, dx)
    return run_newton(system, vg, hess, step_bound, x, opt.max_steps, opt.rtol, opt.atol, record, opt.linear_solver)


@eqx.filter_jit
def _max_step(search, x, dx):
    return search.max_step(x, dx)


def _signature():
    """``optimize_map``'s signature, with every option as a keyword (derived from :class:`OptimizeOptions`)."""
    import dataclasses

    params = [
        inspect.Parameter("source", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation="TetMesh"),
        inspect.Parameter("init", inspect.Parameter.POSITIONAL_OR_KEYWORD),
        inspect.Parameter("options", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=None),
        inspect.Parameter("progress", inspect.Parameter.KEYWORD_ONLY, default=None),
        inspect.Parameter("fixed", inspect.Parameter.KEYWORD_ONLY, default=None),
    ]
    params += [
        inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=f.type)
        for f in dataclasses.fields(OptimizeOptions)
    ]
    return inspect.Signature(params, return_annotation="OptimizeResult")


optimize_map.__signature__ = _signature()  # type: ignore[attr-defined]


def _held_vertices(mesh: TetMesh, opt: OptimizeOptions, fixed, n_source: int) -> np.ndarray:
    """Mask of the vertices that keep the start's position: ``fixed`` if given, else per ``opt.boundary``."""
    from .._errors import VoldistError

    held = np.zeros(mesh.n_vertices, bool)
    if fixed is None:
        if opt.boundary in ("fixed", "sphere"):
            held[mesh.boundary_vertices] = True
        return held
    if opt.boundary == "sphere":
        raise VoldistError("fixed vertices go with boundary='fixed' or 'free', not 'sphere'")
    ids = np.asarray(fixed)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer) or ids.size == 0:
        raise VoldistError(f"fixed must be a non-empty 1-D array of vertex ids, got {ids.dtype} shape {ids.shape}")
    if ids.min() < 0 or ids.max() >= n_source:
        raise VoldistError(f"fixed vertex ids must lie in 0..{n_source - 1}, got range {ids.min()}..{ids.max()}")
    held[ids] = True
    return held


def _refine(source: TetMesh, y0, opt: OptimizeOptions, log):
    """Split the all-boundary tets if asked, and say what they mean for the run."""
    n_allb = int(source.all_boundary_tets.size)
    mesh, n_split = source, 0
    if opt.split_boundary_tets and n_allb:
        mesh, y0, n_split = refine_all_boundary_tets(source, y0)
        log(
            f"split_boundary_tets: added {n_split} interior vertices (interior-edge midpoints, centroids) to the "
            f"{n_allb} tets with all four vertices on the boundary: {source.n_tets} → {mesh.n_tets} tets"
        )
    elif n_allb:
        log(
            f"note: {n_allb} tets have all four vertices on the boundary; with a fixed boundary they cannot change "
            "(the option split_boundary_tets refines them)"
        )
    inv_allb = int(np.sum(signed_volumes(y0, source.tets[source.all_boundary_tets]) <= 0)) if n_allb else 0
    if inv_allb:
        if n_split:
            how = "they were split, so their pieces can untangle if the boundary image is not folded"
        elif opt.boundary == "sphere":
            how = "no interior move can fix them (boundary vertices will slide on the sphere)"
        else:
            how = "no interior move can fix them; boundary='sphere' lets their vertices slide"
        log(f"{inv_allb} of the {n_allb} all-boundary tets are inverted in the start map: {how}")
    return mesh, y0, n_split, n_allb


def _unfold_on_sphere(mesh: TetMesh, y0, log):
    """The sphere the start put most boundary vertices on, and the boundary projected and unfolded on it.

    A radial map of a domain that is not star-shaped leaves some boundary vertices inside the ball
    and folds the boundary image, so every boundary vertex is projected onto the sphere and the
    boundary unfolded there first.
    """
    bnd = mesh.boundary_vertices
    c, r, on, tol = fit_boundary_sphere(y0[bnd])
    if not np.isfinite(tol):
        log(
            f"the start map puts no half of its {bnd.size} boundary vertices within 10% of one sphere; "
            f"using the least-squares sphere, centre {np.round(c, 6).tolist()}, radius {r:.6g}"
        )
    else:
        log(
            f"sphere of the start map: centre {np.round(c, 6).tolist()}, radius {r:.6g} "
            f"({int(on.sum())} of {bnd.size} boundary vertices on it to {tol:g}·r)"
        )
    repair = untangle_boundary_on_sphere(mesh, y0, c, r, log=log)
    log(f"all {bnd.size} boundary vertices slide on that sphere")
    return c, r, repair


def _pinned_report(rest: RestGeometry, y, pinned, log) -> float:
    """Log the vertices whose K no allowed move can change; return their largest K (nan if none)."""
    if not pinned.any():
        return float("nan")
    f = compiled_fields(rest, jnp.asarray(y))
    k = np.asarray(f["K_v"])
    w = np.asarray(rest.cell_volumes)
    ok = np.isfinite(k)
    kp = float(np.max(k[pinned & ok])) if (pinned & ok).any() else float("inf")
    total = float(np.sum(w[ok]))
    share = float(np.sum((w * np.where(ok, k, 0))[pinned]) / total) if total > 0 else float("nan")
    log(
        f"{int(pinned.sum())} vertices are pinned: all their neighbours are fixed, so their Eq. 15 Jacobian "
        f"cannot change; their largest K is {kp:.4g} and they contribute {share:.4g} to K̄ "
        "(split_boundary_tets gives them interior neighbours)"
    )
    return kp


def _frozen_vertices(f: dict) -> np.ndarray:
    """Vertices whose Eq. 15 Jacobian is inverted or whose K overflows (their vertex energy is +inf), on the host."""
    return np.asarray(f["inverted_v"]) | ~np.isfinite(np.asarray(f["K_v"]))


def _n_inverted(rest: RestGeometry, y) -> int:
    """Tets inverted by the measure's rule (its compiled program: no other one per mesh size)."""
    return int(np.count_nonzero(np.asarray(compiled_fields(rest, jnp.asarray(y))["inverted_t"])))  # no eager program


@jax.jit
def _monitor(f: dict, cell_volumes):
    """K̄, max K, C̄ over the non-inverted vertices, and the inverted tets, of the fields ``f``."""
    ok = ~f["inverted_v"]
    w = jnp.where(ok, cell_volumes, 0.0)
    return {
        "K_mean": jnp.sum(w * jnp.where(ok, f["K_v"], 0.0)) / jnp.sum(w),
        "K_max": jnp.max(jnp.where(ok, f["K_v"], -jnp.inf)),
        "C_mean": jnp.sum(w * jnp.where(ok, f["C_v"], 0.0)) / jnp.sum(w),
        "n_inverted": count_true(f["inverted_t"]),
    }
