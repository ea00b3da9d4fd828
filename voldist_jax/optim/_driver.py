"""Minimize a distortion energy (default: Eq. 28, ΣK + λC) over interior vertex positions.

Stages of :func:`optimize_map`: (1) optionally refine tets whose four vertices are all on the
boundary (:func:`~voldist_jax.geometry.refine_all_boundary_tets`); (2) with ``boundary='sphere'``, unfold
the boundary image on the start's sphere (:func:`~voldist_jax.optim.untangle.untangle_boundary_on_sphere`);
(3) untangle an inverted start (:func:`~voldist_jax.optim.untangle.untangle_start`); (4) minimize
the energy (:mod:`._objective`) with a solver whose line search never steps past a flip
(:mod:`._linesearch`, :mod:`._solvers`). Boundary vertices keep the start map's positions bitwise
(or slide on the sphere).

The library never prints: progress lines go to ``progress`` (a callable) or, without one, to the
``voldist_jax`` logger at INFO level.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import time
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp

from ..core import (
    RestGeometry,
    TetMesh,
    compiled_fields,
    count_true,
    in_float64,
    pad_rest_geometry,
    rest_geometry,
    signed_volumes,
)
from ..geometry import pinned_vertices, refine_all_boundary_tets
from ._linesearch import FlipAvoidingBacktracking
from ._objective import (
    MapParam,
    Objective,
    ObjectiveArgs,
    make_args,
    mean_scale,
    points_args,
    points_value_and_grad,
    start_energy,
    value_and_grad_x,
)
from ._options import OptimizeOptions, OptimizeResult
from ._padding import (
    Layout,
    layout,
    newton_parts_padded,
    pad_bnd,
    pad_faces,
    pad_free,
    pad_mask,
    pad_points,
    pad_variables,
)
from ._solvers import JaxoptLBFGS, OptimistixSolver, Problem, Solver, minimise, progress_bar, recorder
from .newton import (
    ProjectedNewton,
    hessian_blocks,
    linear_solver_name,
    newton_parts,
    openblas_one_thread,
    sphere_tangent_blocks,
)
from .untangle import (
    fit_boundary_sphere,
    report_folded_boundary,
    untangle_boundary_on_sphere,
    untangle_rings,
    untangle_start,
)

logger = logging.getLogger("voldist_jax")


@dataclasses.dataclass
class _Run:
    """What the stages of :func:`optimize_map` hand on: the problem as prepared, and the variables."""

    opt: OptimizeOptions
    log: Callable[[str], Any]
    mesh: TetMesh
    y0: np.ndarray
    rest: RestGeometry
    held: np.ndarray
    param: MapParam
    x: dict
    fn: Objective
    args: ObjectiveArgs
    scale: Any
    pinned: np.ndarray
    k_pinned: float
    n_split: int
    n_allb: int
    n_inv_start: int
    sphere_repair: Any = None
    untangled: bool = True
    untangle_iterations: int = 0
    keep_t: Any = None
    t_start: float = 0.0
    lay: Layout | None = None  # the size bucket (pad_buckets): rest, param, x and args are padded to it
    rest0: RestGeometry | None = None  # the real mesh's rest geometry (rest itself without padding)
    newton: Any = None  # Newton's (system, pattern seconds, spare blocks), built once per run

    @property
    def free(self) -> np.ndarray:
        return np.flatnonzero(~self.held)

    @property
    def y0_padded(self) -> np.ndarray:
        return np.asarray(self.param.y0) if self.lay is not None else self.y0

    def real_view(self, x: dict | None = None) -> tuple[RestGeometry, MapParam, dict]:
        """The rest geometry, the map parametrization and the variables (``x``, default the run's) without the
        bucket's padding."""
        x = self.x if x is None else x
        if self.lay is None:
            return self.rest, self.param, x
        lay, p = self.lay, self.param
        param = MapParam(jax.device_put(np.asarray(p.y0)[: lay.n]), jax.device_put(self.free),
                         jax.device_put(self.mesh.boundary_vertices), p.center, p.radius, p.slide)  # fmt: skip
        assert self.rest0 is not None
        real = {"movable": lay.m, "boundary": lay.b}
        return self.rest0, param, {k: jax.device_put(np.asarray(v)[: real[k]]) for k, v in x.items()}

    def from_real(self, x: dict) -> dict:
        """Variables of :meth:`real_view` padded again (the spare rows as they were)."""
        if self.lay is None:
            return x
        return pad_variables(x, self.lay, self.x)


@in_float64  # the flip test, the +inf guard and the bitwise boundary need it
def optimize_map(
    source: TetMesh,
    init,
    options: OptimizeOptions | None = None,
    *,
    progress: Callable[[str], Any] | None = None,
    fixed=None,
    **overrides: Any,
) -> OptimizeResult:
    """Minimize ``options.energy`` over the movable vertices (by default the interior ones) of ``source → init``.

    The stages: prepare (refine, hold, sphere) → untangle → leave out what stays inverted → solve → result.
    ``energy``: a name from :data:`voldist_jax.ENERGIES`; default ``K+lambda*C_smooth`` (Eq. 28 with smooth
    maxima, δ = ``delta``: the max in K and C has a kink where its two arguments meet, which stalls
    quasi-Newton methods, and the smooth max is within δ/2 of it). ``level``: ``vertex`` (Eq. 15 Jacobians,
    the paper's Eq. 28), ``tet`` (per tet, volume-weighted) or ``both`` (default: their sum). A
    vertex-averaged Jacobian does not see one tet of its ring flattening, so with ``vertex`` alone the descent
    drives single tets towards det = 0, where the flip-free line search can only take tiny steps; the per-tet
    term is +inf at det = 0 and keeps them open. ``boundary``: ``fixed`` (bitwise), ``sphere`` (boundary
    vertices slide on the sphere fitted to the start's boundary) or ``free`` (every vertex moves).

    Runs in float64 whatever the global JAX setting. Never raises on failure to untangle: the result says so
    (``untangled=False``, ``n_inverted_after``) and holds the best map found.

    **Arguments:**

    - `source`: the source :class:`~voldist_jax.TetMesh` (`n` vertices).
    - `init`: the start map's image points, `(n, 3)` float.
    - `options`: an :class:`OptimizeOptions`; default `OptimizeOptions()`.
    - `progress`: a callable receiving each progress line (step, energy, K̄, max K, inverted count); without
      one they go to the `voldist_jax` logger at INFO level.
    - `fixed`: vertex ids `(m,)` int held bitwise where `init` puts them; every other vertex, boundary
      included, is a variable (positional constraints, as in ABCD; not with `boundary='sphere'`).
    - `**overrides`: fields of :class:`OptimizeOptions` (`lam=2.0`), replacing those of `options`.

    **Returns:** an :class:`OptimizeResult`; its `points` `(n', 3)` float64 are the optimized image of its
    `mesh` (`n' > n` where tets were split).
    """
    opt = OptimizeOptions.from_kwargs(options, **overrides)
    run = _prepare(source, init, opt, fixed, progress if progress is not None else logger.info)
    _untangle(run)
    solve = bool(run.free.size) and opt.max_steps > 0
    if solve and (not run.untangled or opt.level != "tet"):
        _leave_out_inverted(run)
    history: list = []
    bar = progress_bar(progress) if solve else None
    record = recorder(_value_fn(run), _monitor_fn(run), opt.report_every, run.log, history, bar)
    if bar is not None:
        bar.begin(f"{opt.solver}, {opt.boundary} boundary", opt.max_steps)
    record(0, 0, run.x, True)
    maxed = None
    try:
        steps, accepted, converged = _solve(run, record, opt.max_steps) if solve else (0, 0, False)
        if solve and opt.target == "max":
            maxed, steps, accepted = _lower_the_max(run, record, bar, steps, accepted)
    finally:
        if bar is not None:
            bar.end()
    return _result(run, steps, accepted, converged, history, maxed)


@in_float64
def untangle_map(
    source: TetMesh,
    init,
    options: OptimizeOptions | None = None,
    *,
    progress: Callable[[str], Any] | None = None,
    fixed=None,
    **overrides: Any,
) -> OptimizeResult:
    """Untangle the map ``source → init`` without minimizing the energy: :func:`optimize_map`'s first two stages.

    **Arguments:** as for :func:`optimize_map` (the untangling options are `untangle_steps`,
    `untangle_eps0` and `untangle_patch_rings`; `boundary` and `fixed` say what may move).

    **Returns:** an :class:`OptimizeResult` with `steps = 0`; `untangled` and `n_inverted_after` say whether
    it worked.
    """
    opt = OptimizeOptions.from_kwargs(options, **overrides)
    run = _prepare(source, init, opt, fixed, progress if progress is not None else logger.info)
    _untangle(run)
    history: list = []
    recorder(_value_fn(run), _monitor_fn(run), opt.report_every, run.log, history)(0, 0, run.x, True)
    return _result(run, 0, 0, False, history)


def _prepare(source: TetMesh, init, opt: OptimizeOptions, fixed, log) -> _Run:
    """Refine, choose what is held, unfold the boundary on its sphere if it slides, and build the objective."""
    t_start = time.perf_counter()
    y0 = source.image(init, name="init").astype(np.float64)
    mesh, y0, n_split, n_allb = _refine(source, y0, opt, log)
    padded = opt.pad_buckets  # the size buckets
    rest0 = rest_geometry(mesh, dtype=jnp.float64, bucket=padded)
    held = _held_vertices(mesh, opt, fixed, source.n_vertices)
    free, bnd = np.flatnonzero(~held), mesh.boundary_vertices
    c, r, ybase, sphere_repair = np.zeros(3), 1.0, y0, None
    if opt.boundary == "fixed" and fixed is None:
        report_folded_boundary(mesh, y0, log)
    elif opt.boundary != "sphere":
        log(f"{int(held.sum())} vertices held fixed; {free.size} vertices (boundary included) move")
    else:
        c, r, sphere_repair = _unfold_on_sphere(mesh, y0, log)
        ybase = sphere_repair.points
    slide = opt.boundary == "sphere"
    # the size bucket: every compiled program sees the padded sizes
    lay = layout(mesh.n_vertices, mesh.n_tets, free.size, bnd.size if slide else 0) if padded else None
    rest = rest0 if lay is None else pad_rest_geometry(rest0, lay.n_pad, lay.t_pad)
    scale = mean_scale(rest, jax.device_put(pad_points(y0, lay)))  # the padding tets weigh nothing
    s = float(scale)
    ybase_p = pad_points(ybase, lay, s)
    if lay is not None:  # padded: the boundary rows are variables only with a sliding boundary
        bnd = pad_bnd(bnd, lay) if slide else np.zeros(0, np.int64)
        ybase_p[lay.spare_b] = c + r * np.eye(3)[0]  # the spare boundary variables: on the sphere, u ≠ 0
    put = jax.device_put
    param = MapParam(put(ybase_p), put(pad_free(free, lay)), put(bnd), put(c), put(np.float64(r)), slide)
    movable = ~held
    movable[mesh.boundary_vertices] |= slide
    pinned = pinned_vertices(mesh, movable)
    k_pinned = float("nan")
    if opt.level != "tet":
        k_pinned = _pinned_report(rest, ybase_p, pad_mask(pinned, lay), log)
    fn = Objective(opt.energy, opt.level, opt.sigma_method)
    args = make_args(rest, param, opt.lam, opt.delta, scale)
    return _Run(opt, log, mesh, y0, rest, held, param, param.variables(), fn, args, scale, pinned, k_pinned,
                n_split, n_allb, _n_inverted(rest, pad_points(y0, lay, s)), sphere_repair, t_start=t_start,
                lay=lay, rest0=rest0)  # fmt: skip


def _untangle(run: _Run) -> None:
    """Untangle an inverted start (Garanzha et al. 2021, then local repair), the sliding boundary held."""
    n_inv = _n_inverted(run.rest, run.param(run.x))
    if n_inv == 0:
        return
    opt = run.opt
    run.log(f"start map inverts {n_inv} tets: untangling (Garanzha et al. 2021, then local LP repair)")
    rest, param, x = run.real_view()  # the local moves and patches work on the mesh itself, without padding
    # the global rounds (compiled programs) on the bucket's padded problem
    bucket = None if run.lay is None else (run.rest, run.param, run.from_real, lambda xx: run.real_view(xx)[2])
    x, run.untangled, run.untangle_iterations = untangle_start(
        run.mesh, rest, param, x, run.scale, opt.boundary, opt.untangle_steps, opt.untangle_eps0,
        run.log, opt.untangle_patch_rings, bucket,
    )  # fmt: skip
    run.x = run.from_real(x)


def _leave_out_inverted(run: _Run) -> None:
    """What stays inverted is left out of the energy, the guard and the step bound; an inverted ring average
    (Eq. 15) of positive tets is untangled first, and left out of the vertex energy if it stays."""
    opt, f = run.opt, compiled_fields(run.rest, run.param(run.x))
    frozen_t, frozen_v = np.asarray(f["inverted_t"]), _frozen_vertices(f)  # on the host: eager jnp would compile
    mk = lambda keep_t, keep_v: make_args(run.rest, run.param, opt.lam, opt.delta, run.scale, keep_t, keep_v)
    if not run.untangled:
        run.log(
            f"optimizing the rest of the map: {int(frozen_t.sum())} inverted tets and {int(frozen_v.sum())} "
            "vertices are left out of the energy"
        )
        run.keep_t = jax.device_put(~frozen_t)
        run.args = mk(run.keep_t, jax.device_put(~frozen_v))
    elif bool(frozen_v.any()) and opt.level != "tet":
        # every tet is positive, but a ring average of positive Jacobians can still be inverted; its vertex
        # energy is +inf and would stop every step
        run.log(
            f"{int(frozen_v.sum())} vertices have an inverted ring-averaged Jacobian (Eq. 15) though no tet "
            "is inverted: untangling them with the tets (Garanzha rounds)"
        )
        counted = pad_mask(~pinned_vertices(run.mesh, ~run.held), run.lay)
        run.x = untangle_rings(run.rest, run.param, run.x, run.scale, counted, run.log)
        frozen_v = _frozen_vertices(compiled_fields(run.rest, run.param(run.x)))
        if bool(frozen_v.any()):
            run.log(
                f"{int(frozen_v.sum())} vertices keep an inverted ring average: they are left out of the vertex energy"
            )
            run.args = mk(None, jax.device_put(~frozen_v))


def _solve(run: _Run, record, max_steps: int) -> tuple[int, int, bool]:
    """Hand the problem to the chosen solver (every backend is a :class:`~._solvers.Solver`)."""
    opt = run.opt
    slide = opt.boundary == "sphere"
    # Newton's sliding stage: no boundary triangle may fold either (see FlipAvoidingBacktracking's cones)
    cones = jnp.asarray(pad_faces(run.mesh.boundary_faces, run.lay)) if slide and opt.solver == "newton" else None
    search = FlipAvoidingBacktracking(
        run.param, run.rest.tets, None if run.keep_t is None else ~run.keep_t, cones=cones
    )
    pargs = points_args(run.args)
    problem = Problem(
        value_and_grad=lambda xx: value_and_grad_x(run.fn, xx, run.args, pargs),
        max_step=lambda xx, dx: _max_step(search, xx, dx),
        fn=run.fn,
        args=run.args,
        search=search,
    )
    solver: Solver
    if opt.solver == "newton":
        solver = _newton_solver(run)
    elif opt.solver == "jaxopt_lbfgs":
        solver = JaxoptLBFGS(max_steps, opt.rtol)
    else:
        solver = OptimistixSolver(opt.solver, opt.rtol, opt.atol)
    with openblas_one_thread() if opt.solver == "newton" else contextlib.nullcontext():
        run.x, steps, accepted, converged = minimise(solver, problem, run.x, max_steps, record)
    return steps, accepted, converged


#: The energy of the max-targeting stages (``target='max'``): Eq. 28's smooth summand over a scale, to the p.
POWER_ENERGY = "(K+lambda*C_smooth)^p"


def _lower_the_max(run: _Run, record, bar, steps: int, accepted: int) -> tuple[dict, int, int]:
    """``target='max'``: from the mean-optimal map, minimize the cell average of ((K_δ + λ C_δ)/s)^p over the
    vertices (Eq. 15) for p = 2, 4, ... ≤ ``max_p`` (one solve of ``max_steps_per_p`` steps each; s the p-norm at
    the stage's start, so that term starts at 1), at level ``both`` plus the tet term of the mean energy (the
    barrier against flat tets), and keep the variables of the lowest max K. Returns (the report, steps and
    accepted steps in all)."""
    opt, monitor = run.opt, _monitor_fn(run)
    mean_fn, mean_args = run.fn, run.args
    m = monitor(run.x)
    kept_p: str | int
    report: dict = {
        "mean_optimal": {"K_mean": m["K_mean"], "K_max": m["K_max"], "C_mean": m["C_mean"],
                         "energy": float(_value_fn(run)(run.x))},
        "stages": [],
    }  # fmt: skip
    best, kept_p = (m["K_max"], run.x, run.param), "mean"
    if "boundary" in run.x:
        # a sliding boundary is held where the mean stage put it: near-flat boundary triangles on the sphere (a
        # thin limb's) bound every sliding step to almost nothing, while the interior can still move
        run.param, run.x, run.newton = run.param.held(run.x), {"movable": run.x["movable"]}, None
    stage_args = eqx.tree_at(lambda a: a.param, mean_args, run.param)
    # at level both the tet term stays Eq. 28's mean (the barrier against flat tets); the p-norm is the vertices'
    run.fn = Objective(POWER_ENERGY, opt.level, opt.sigma_method, opt.energy if opt.level == "both" else None)
    if opt.solver == "newton" and opt.newton_hessian == "tet" and opt.level != "tet":
        # the per-tet proxy cannot stand for the vertices' p-norm: a tet's K is larger than its vertices' ring
        # averages, and (K/s)^p of the tets would weigh the steps down by orders of magnitude
        run.opt, run.newton = dataclasses.replace(opt, newton_hessian="full"), None
    p = 2
    try:
        while p <= opt.max_p:
            s = _p_norm(run, p)  # the p-norm term starts at 1
            params = mean_args.params._replace(power=jnp.asarray(float(p)), power_scale=jnp.asarray(s))
            run.args = eqx.tree_at(lambda a: a.params, stage_args, params)
            if bar is not None:
                bar.end()
                bar.begin(f"max K: p = {p}", opt.max_steps_per_p)
            stage_record = functools.partial(_shifted, record, steps, accepted)
            n, acc, conv = _solve(run, stage_record, opt.max_steps_per_p)
            steps, accepted = steps + n, accepted + acc
            m = monitor(run.x)
            report["stages"].append({"p": p, "steps": n, "converged": bool(conv), "K_mean": m["K_mean"],
                                     "K_max": m["K_max"], "C_mean": m["C_mean"]})  # fmt: skip
            run.log(f"target max, p = {p}: {n} steps, K̄ {m['K_mean']:.4f}, max K {m['K_max']:.4g}")
            if m["n_inverted"] == 0 and m["K_max"] < best[0]:
                best, kept_p = (m["K_max"], run.x, run.param), p
            p *= 2
    finally:
        run.fn, run.args, run.opt = mean_fn, mean_args, opt
    run.x, run.param = best[1], best[2]
    report["kept"] = kept_p
    return report, steps, accepted


def _p_norm(run: _Run, p: int) -> float:
    """(Σ w (K + λC)^p / Σ w)^(1/p) over the kept vertices (over the tets at level ``tet``), from the exact
    maxima of the measure's fields (within δ of the smooth ones), in logs (no overflow)."""
    f = compiled_fields(run.rest, run.param(run.x))
    lvl = "t" if run.opt.level == "tet" else "v"
    e = np.asarray(f[f"K_{lvl}"], np.float64) + run.opt.lam * np.asarray(f[f"C_{lvl}"], np.float64)
    w = np.asarray(run.rest.volumes if lvl == "t" else run.rest.cell_volumes, np.float64)
    keep = run.args.keep_t if lvl == "t" else run.args.keep_v
    ok = np.isfinite(e) & (e > 0) & (w > 0) & (True if keep is None else np.asarray(keep))
    if not ok.any():
        return 1.0
    return float(np.exp(logsumexp(p * np.log(e[ok]), b=w[ok] / w[ok].sum()) / p))


def _shifted(record, steps: int, accepted: int, i: int, acc: int, x, force: bool = False) -> None:
    """``record`` of a later stage: its steps counted after the ``steps`` (``accepted``) of the earlier ones."""
    record(steps + i, accepted + acc, x, force)


def _result(run: _Run, steps: int, accepted: int, converged: bool, history: list, maxed=None) -> OptimizeResult:
    """The optimized points, the energies and the counts."""
    opt, mesh = run.opt, run.mesh
    y = np.array(run.param(run.x), dtype=np.float64)[: mesh.n_vertices]  # without the bucket's padding
    if opt.boundary != "sphere":
        y[run.held] = run.y0[run.held]  # already equal bitwise; this makes it explicit
    e_before = float(start_energy(run.fn, jax.device_put(run.y0_padded), run.args))
    # inverted by sign, or flat to working precision (the measure's definition): count both
    final = _monitor_fn(run)(run.x)  # one measure of the result for the count and the message
    n_after = max(int(np.sum(signed_volumes(y, mesh.tets) <= 0)), final["n_inverted"])
    msg = "converged" if converged else "step budget reached"
    if not run.untangled:
        msg = "could not untangle the start map (the inverted tets were left out; the rest was optimized: " + msg + ")"
    if maxed is not None:
        k0, k1 = maxed["mean_optimal"]["K_max"], final["K_max"]
        which = "the mean-optimal map kept" if maxed["kept"] == "mean" else f"p = {maxed['kept']} kept"
        msg += f"; target max: max K {k0:.4g} → {k1:.4g} ({which})"
    if n_after:
        msg += f"; {n_after} tets inverted in the result"
    return OptimizeResult(
        mesh=mesh, points=y, init=run.y0, options=opt, energy_before=e_before,
        energy_after=float(_value_fn(run)(run.x)), steps=steps, accepted_steps=accepted,
        seconds=time.perf_counter() - run.t_start, solver=opt.solver, converged=bool(converged),
        n_inverted_after=n_after, n_inverted_start=run.n_inv_start, untangled=run.untangled,
        untangle_iterations=run.untangle_iterations, n_split=run.n_split, all_boundary_tets=run.n_allb,
        sphere_repair=run.sphere_repair, n_pinned_vertices=int(run.pinned.sum()), K_max_pinned=run.k_pinned,
        history=history, message=msg, rest=run.rest if run.rest0 is None else run.rest0, target_max=maxed,
    )  # fmt: skip


def _value_fn(run: _Run):
    """The energy for the record: one program per mesh size, whatever the variables are (held or sliding)."""
    pargs = points_args(run.args)
    return lambda xx: points_value_and_grad(run.fn, run.param(xx), pargs)[0]


def _monitor_fn(run: _Run):
    """K̄, max K, C̄ and the inverted tets of the variables ``x``, as Python numbers."""

    def monitor(xx):
        m = _monitor(compiled_fields(run.rest, run.param(xx)), run.rest.cell_volumes)
        return {k: (int(v) if k == "n_inverted" else float(v)) for k, v in m.items()}

    return monitor


def _newton_solver(run: _Run) -> ProjectedNewton:
    """Projected Newton on the run's energy and level; with a sliding boundary its vertices are unknowns too,
    in the sphere's tangent directions (:func:`~voldist_jax.optim.newton.sphere_tangent_blocks`)."""
    opt, param, args, energy, tet_energy = run.opt, run.param, run.args, run.fn.energy, run.fn.tet_energy
    slide = "boundary" in run.x
    unknowns = np.concatenate([np.asarray(param.free), np.asarray(param.bnd)]) if slide else np.asarray(param.free)
    n_real = run.free.size + (run.mesh.boundary_vertices.size if slide else 0)  # without the bucket's spares
    if run.newton is not None:  # a later stage (target max): the same unknowns and pattern
        system, t_pattern, spare = run.newton
    elif run.lay is None:
        system, t_pattern = newton_parts(run.rest, param, energy, opt.level, args, unknowns, opt.newton_hessian)
        spare = None
    else:  # the spare variables of the bucket are unknowns too: an identity block, a zero gradient, no move
        assert run.rest0 is not None
        system, t_pattern, spare = newton_parts_padded(
            run.rest0, run.lay, opt.level, args, unknowns, opt.newton_hessian
        )
    if run.newton is None:
        run.log(
            f"newton: {3 * n_real} unknowns{' (boundary sliding)' if slide else ''}, {system.n_blocks} 3x3 "
            f"blocks ({opt.newton_hessian} Hessian, {t_pattern:.2f} s), "
            f"linear solver {linear_solver_name(opt.linear_solver)}"
        )
    run.newton = (system, t_pattern, spare)

    def hess(xx):
        y = param(xx)
        blocks = functools.partial(hessian_blocks, y=y, scale=args.scale, params=args.params, n_blocks=system.n_blocks)
        if tet_energy is None or opt.level != "both":
            h = np.asarray(blocks(energy, system.groups))
        elif len(system.groups) > 1:  # the tet group first (newton_parts), then the vertex rings
            h = np.asarray(blocks(tet_energy, system.groups[:1])) + np.asarray(blocks(energy, system.groups[1:]))
        else:  # the per-tet proxy stands for both terms (weight 2): half of it for each energy
            h = 0.5 * (np.asarray(blocks(tet_energy, system.groups)) + np.asarray(blocks(energy, system.groups)))
        if spare is not None:
            h[spare] = np.eye(3)
        if not slide:
            return h
        return sphere_tangent_blocks(system, h, np.asarray(xx["boundary"]), float(param.radius), ignore=spare)

    return ProjectedNewton(system, hess, opt.rtol, opt.atol, opt.linear_solver)


@eqx.filter_jit
def _max_step(search, x, dx):
    return search.max_step(x, dx)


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
            f"using the least-squares sphere, center {np.round(c, 6).tolist()}, radius {r:.6g}"
        )
    else:
        log(
            f"sphere of the start map: center {np.round(c, 6).tolist()}, radius {r:.6g} "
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
