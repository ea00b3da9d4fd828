"""Minimize a distortion energy (default: Eq. 28, ΣK + λC) over interior vertex positions.

Pipeline: (1) optionally split tets whose four vertices are all on the boundary; (2) untangle an
inverted start with the regularized barrier energy of Garanzha et al. 2021 ("Foldover-free maps
in 50 lines of code") and a decreasing ε; (3) minimize the chosen energy with an optimistix
minimiser whose line search never steps past a flip (:class:`FlipAvoidingBacktracking`).
Boundary vertices keep the start map's positions bitwise (or slide on the fitted sphere).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from equinox.internal import ω

from ._energies import EnergyParams, get_energy, tet_energy, vertex_energy
from ._errors import VoldistError
from ._flips import max_feasible_step
from ._jacobian import RestGeometry, mapped_jacobians, rest_geometry
from ._mesh import TetMesh, signed_volumes
from ._singular import singular_values
from ._precision import in_float64
from ._sphere import untangle_boundary_on_sphere
from ._stats import is_inverted

SOLVERS = ("lbfgs", "bfgs", "nonlinear_cg", "gradient_descent", "jaxopt_lbfgs")


# --------------------------------------------------------------------------- line search
class _SearchState(eqx.Module):
    step_size: jax.Array


class FlipAvoidingBacktracking(optx.AbstractSearch):
    """Backtracking Armijo search that never accepts a step crossing a tet flip.

    ``max_step(y, y_diff)`` returns the largest t with every tet positive on y + [0, t)·y_diff.
    A trial is accepted only if t > 1 (the whole segment is flip-free), the energy is finite and
    the Armijo condition holds. After a rejection the step shrinks by ``decrease_factor``, or to
    ``safety · t`` of the trial if that is smaller, so the next trial lies before the first flip.
    """

    max_step: Callable = eqx.field(static=True)
    decrease_factor: float = 0.5
    slope: float = 1e-4
    step_init: float = 1.0
    safety: float = 0.8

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


def make_solver(name: str, max_step: Callable, rtol: float = 1e-7, atol: float = 1e-9):
    """An optimistix minimiser by name, with the flip-avoiding search swapped in."""
    search = FlipAvoidingBacktracking(max_step=max_step)
    if name == "lbfgs":
        s = optx.LBFGS(rtol=rtol, atol=atol)
    elif name == "bfgs":
        s = optx.BFGS(rtol=rtol, atol=atol)
    elif name == "nonlinear_cg":
        return optx.NonlinearCG(rtol=rtol, atol=atol, search=search)
    elif name == "gradient_descent":
        s = optx.GradientDescent(learning_rate=1.0, rtol=rtol, atol=atol)
    else:
        raise VoldistError(f"unknown solver {name!r}; choose one of {list(SOLVERS)}")
    return eqx.tree_at(lambda m: m.search, s, search)


# --------------------------------------------------------------------------- problem setup
def split_all_boundary_tets(mesh: TetMesh, init: np.ndarray, tet_ids=None):
    """Split each tet whose four vertices are on the boundary into 4, around a new interior vertex.

    The new vertex sits at the tet's centroid in the source and at the centroid of the four image
    points in the map, so the map (affine on each tet) is unchanged. Returns (mesh, init, n_split).
    """
    ids = mesh.all_boundary_tets if tet_ids is None else np.asarray(tet_ids)
    if ids.size == 0:
        return mesh, init, 0
    n = mesh.n_vertices
    new = n + np.arange(ids.size)
    t = mesh.tets[ids]
    subs = [t.copy() for _ in range(4)]
    for j in range(4):
        subs[j][:, j] = new
    keep = np.ones(mesh.n_tets, bool)
    keep[ids] = False
    tets = np.concatenate([mesh.tets[keep]] + subs)
    pts = np.concatenate([mesh.points, mesh.points[t].mean(1)])
    y = np.concatenate([init, init[t].mean(1)])
    return TetMesh(pts, tets, name=mesh.name), y, int(ids.size)


def refine_all_boundary_tets(mesh: TetMesh, init: np.ndarray):
    """Give every tet whose four vertices are on the boundary an interior vertex: split its interior edges.

    An edge between two boundary vertices that is not a boundary-surface edge runs through the
    interior; a new vertex at its midpoint splits each tet around it in two. Splitting these
    edges (one after another) removes every all-boundary tet that has one; a tet whose six edges
    are all on the surface is split at its centroid (:func:`split_all_boundary_tets`). Midpoints
    sit at the edge midpoints in the source and in the map, so the map is unchanged.

    Unlike a centroid alone (whose Eq. 15 ring is the four pieces of one tet, so its vertex
    Jacobian is fixed by the boundary: the ring-averaged gradient is a boundary integral), an
    edge midpoint's ring is the star of its edge, which usually contains other free vertices;
    :func:`pinned_vertices` tells which vertices stay pinned.
    Returns (mesh, init, number of new vertices).
    """
    ids = mesh.all_boundary_tets
    if ids.size == 0:
        return mesh, init, 0
    pairs = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
    f = mesh.boundary_faces
    surf = {tuple(e) for e in np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [0, 2]]]), axis=1).tolist()}
    cand = np.unique(np.sort(mesh.tets[ids][:, pairs].reshape(-1, 2), axis=1), axis=0)
    edges = [e for e in cand.tolist() if tuple(e) not in surf]
    tets, pts, y = mesh.tets.copy(), [mesh.points], [np.asarray(init, dtype=np.float64)]
    n = mesh.n_vertices
    for a, b in edges:
        around = (tets == a).any(1) & (tets == b).any(1)
        t = tets[around]
        t1, t2 = t.copy(), t.copy()
        t1[t1 == a] = n  # the half next to b, and the half next to a: orientation is kept
        t2[t2 == b] = n
        tets = np.concatenate([tets[~around], t1, t2])
        pts.append(0.5 * (mesh.points[a] + mesh.points[b])[None])
        y.append(0.5 * (y[0][a] + y[0][b])[None])
        n += 1
    out = TetMesh(np.concatenate(pts), tets, name=mesh.name)
    yy = np.concatenate(y)
    out, yy, k = split_all_boundary_tets(out, yy)  # tets with no interior edge
    return out, yy, len(edges) + k


def pinned_vertices(mesh: TetMesh, movable: np.ndarray) -> np.ndarray:
    """Vertices whose Eq. 15 Jacobian (volume weights) no move of the ``movable`` vertices can change.

    The ring-averaged gradient of a vertex v is ∫_{star v} ∇f / |star v| = ∮_{∂ star v} f ⊗ n / |star v|,
    so it depends only on the vertices of its star other than v itself, and also on v when v is
    on the boundary. With the boundary fixed, a vertex whose ring has only boundary vertices is
    pinned: its K and C are whatever the start map gave it.
    """
    t = mesh.tets
    mv = movable[t]
    others_free = (mv.sum(1, keepdims=True) - mv) > 0  # (tets, 4): some other corner can move
    free_ring = np.zeros(mesh.n_vertices, bool)
    np.logical_or.at(free_ring, t.ravel(), others_free.ravel())
    self_matters = movable & mesh.is_boundary_vertex
    return ~free_ring & ~self_matters


def fit_sphere(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through points: ‖p − c‖² = R² is linear in (c, R² − ‖c‖²)."""
    a = np.c_[2 * p, np.ones(len(p))]
    sol = np.linalg.lstsq(a, np.sum(p * p, 1), rcond=None)[0]
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def boundary_sphere(yb: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
    """The sphere a ball map put most boundary points ``yb`` on: (centre, radius, on-sphere mask, tolerance).

    A least-squares fit, refitted to the points within a shrinking relative tolerance of it (a
    radial map of a domain that is not star-shaped leaves some boundary vertices inside the
    ball). ``tolerance`` is the last one that kept at least half of the points (inf if none did).
    """
    on = np.ones(len(yb), bool)
    c, r = fit_sphere(yb)
    reached = np.inf
    for tol in (1e-1, 1e-2, 1e-3, 1e-5, 1e-7):
        near = np.abs(np.linalg.norm(yb - c, axis=1) - r) <= tol * r
        if near.sum() < max(4, len(yb) // 2):
            break
        on, reached = near, tol
        c, r = fit_sphere(yb[on])
    return c, r, on, reached


class MapParam(eqx.Module):
    """Full image points from the optimization variable: interior rows (and boundary rows on a sphere)."""

    y0: jax.Array
    free: jax.Array  # indices of interior vertices
    bnd: jax.Array  # indices of boundary vertices
    centre: jax.Array
    radius: jax.Array
    slide: bool = eqx.field(static=True)

    def __call__(self, x):
        y = self.y0.at[self.free].set(x["interior"])
        if self.slide:
            u = x["boundary"]
            y = y.at[self.bnd].set(self.centre + self.radius * u / jnp.linalg.norm(u, axis=1, keepdims=True))
        return y

    def variables(self):
        x = {"interior": self.y0[self.free]}
        if self.slide:
            x["boundary"] = self.y0[self.bnd] - self.centre
        return x


def _scale(rest: RestGeometry, y) -> jax.Array:
    """(total image volume / total rest volume)^(1/3), the map's mean linear scale."""
    yt = y[rest.tets]
    v = jnp.linalg.det(yt[:, 1:] - yt[:, :1]) / 6.0
    return (jnp.abs(jnp.sum(v)) / jnp.sum(rest.volumes)) ** (1.0 / 3.0)


def points_objective(rest, energy: str, params: EnergyParams, level: str, scale, frozen_t=None, frozen_v=None):
    """``f(y) -> energy`` of the image points ``y``; +inf if any tet is inverted (to working precision).

    ``frozen_t`` / ``frozen_v``: tets / vertices inverted beyond repair; they are left out of the
    energy and of the +inf guard (so the rest of the map can still be optimized).
    """
    keep_t = None if frozen_t is None else ~frozen_t
    keep_v = None if frozen_v is None else ~frozen_v

    def f(y):
        y = y / scale  # energies see the map divided by its mean scale (K is scale-free anyway)
        jt = mapped_jacobians(rest, y)
        det = jnp.linalg.det(jt)
        inv = is_inverted(singular_values(jt), det)
        bad = jnp.any(inv if keep_t is None else inv & keep_t)
        if level == "vertex":
            e = vertex_energy(rest, y, energy, params, mask=keep_v)
        elif level == "tet":
            e = tet_energy(rest, y, energy, params, mask=keep_t)
        else:
            e = vertex_energy(rest, y, energy, params, mask=keep_v) + tet_energy(rest, y, energy, params, mask=keep_t)
        return jnp.where(bad, jnp.inf, e)

    return f


def objective_fn(rest, param: MapParam, energy: str, params: EnergyParams, level: str, scale,
                 frozen_t=None, frozen_v=None):  # fmt: skip
    """``fn(x, args) -> (energy, None)`` over the optimization variables (see :func:`points_objective`)."""
    f = points_objective(rest, energy, params, level, scale, frozen_t, frozen_v)
    return lambda x, args: (f(param(x)), None)


# --------------------------------------------------------------------------- untangling
def _chi(d, eps):
    return 0.5 * (d + jnp.sqrt(eps**2 + d**2))


def untangle_energy(rest: RestGeometry, y, eps, theta: float = 1.0 / 128):
    """Garanzha et al. 2021: Σ vol·[(1−θ) tr(JᵀJ)/(3 χ^{2/3}) + θ (det² + 1)/(2χ)], χ(D,ε) = (D + √(ε² + D²))/2.

    χ > 0 for every D, so the energy is finite on inverted tets; as ε → 0 it becomes a barrier.
    """
    jt = mapped_jacobians(rest, y)
    d = jnp.linalg.det(jt)
    c = _chi(d, eps)
    f = (1 - theta) * jnp.sum(jt**2, axis=(1, 2)) / (3.0 * c ** (2.0 / 3.0)) + theta * (d**2 + 1.0) / (2.0 * c)
    w = rest.volumes.astype(f.dtype)
    return jnp.sum(w * f) / jnp.sum(w)


def untangle(rest, param: MapParam, x, scale, max_outer: int = 40, inner_steps: int = 300, log=None,
             eps0: float | None = None):  # fmt: skip
    """Make every tet positive, if possible. Returns (x, n_inverted, outer iterations).

    ``eps0``: the first ε; by default Garanzha et al.'s rule ε₀ = √(10⁻¹² + 0.04 min(det, 0)²),
    which is small when the start is nearly untangled, so the first round cannot undo it.
    """

    def dets(x):
        y = param(x) / scale
        jt = mapped_jacobians(rest, y)
        return jnp.linalg.det(jt), singular_values(jt)

    dets = jax.jit(dets)

    def n_inv(x):
        d, s = dets(x)
        return int(jnp.sum(is_inverted(s, d))), float(jnp.min(d))

    fn = lambda x, eps: untangle_energy(rest, param(x) / scale, eps)  # noqa: E731
    solver = optx.LBFGS(rtol=1e-8, atol=1e-10)
    n, dmin = n_inv(x)
    eps = float(np.sqrt(1e-12 + 0.04 * min(dmin, 0.0) ** 2)) if eps0 is None else eps0
    it = 0
    for it in range(1, max_outer + 1):
        if n == 0:
            break
        e_prev = float(fn(x, eps))
        sol = optx.minimise(fn, solver, x, args=jnp.asarray(eps), max_steps=inner_steps, throw=False)
        x = sol.value
        e = float(fn(x, eps))
        n, dmin = n_inv(x)
        if log:
            log(f"untangle {it}: ε={eps:.3g} energy={e:.6g} inverted={n} min det={dmin:.3g} "
                f"({int(sol.stats['num_steps'])} steps{'' if sol.result == optx.RESULTS.successful else ', not converged'})")
        sigma = max(1.0 - e / e_prev, 0.1) if np.isfinite(e_prev) and e_prev > 0 else 0.1
        mu = (1.0 - sigma) * float(_chi(dmin, eps))
        eps = 2.0 * np.sqrt(mu * (mu - dmin)) if dmin < mu else 1e-12
        eps = max(eps, 1e-12)
    return x, n, it


def _ring_lp(y, tets_ring, v, box):
    """Best position of vertex ``v`` with its ring's other vertices fixed: maximize the smallest
    normalized det over the ring (a 4-variable LP: det is affine in v's position)."""
    from scipy.optimize import linprog

    a_rows, b_rows = [], []
    def det_at(q, j, pos):
        q = q.copy()
        q[j] = pos
        return np.linalg.det(np.stack([q[1] - q[0], q[2] - q[0], q[3] - q[0]]))

    for t in tets_ring:
        j = int(np.flatnonzero(t == v)[0])
        q = y[t]
        h = det_at(q, j, np.zeros(3))  # det is affine in the vertex position: g·p + h, exactly
        g = np.array([det_at(q, j, e) - h for e in np.eye(3)])
        scale = np.linalg.norm(g)
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(h)):
            continue  # a degenerate ring tet gives no usable constraint
        a_rows.append(np.r_[-g / scale, 1.0])  # t <= (g·p + h)/|g|: signed distance to the face plane
        b_rows.append(h / scale)
    if not a_rows:
        return None, -np.inf
    lo, hi = box
    res = linprog(c=[0, 0, 0, -1.0], A_ub=np.array(a_rows), b_ub=np.array(b_rows),
                  bounds=[(lo[0], hi[0]), (lo[1], hi[1]), (lo[2], hi[2]), (None, None)], method="highs")  # fmt: skip
    return (res.x[:3], res.x[3]) if res.status == 0 else (None, -np.inf)


def _slide_on_sphere(y, ring, v, sphere, rng, n_cand=400):
    """Best of random positions of boundary vertex ``v`` on the sphere near its own (ring min det)."""
    c, r = sphere
    u = (y[v] - c) / np.linalg.norm(y[v] - c)
    spread = np.linalg.norm(y[np.unique(ring)] - y[v], axis=1).max() / r
    cand = u + spread * rng.uniform(-1, 1, size=(n_cand, 3)) * rng.uniform(0, 1, size=(n_cand, 1))
    cand = c + r * cand / np.linalg.norm(cand, axis=1, keepdims=True)
    best, best_val = y[v].copy(), signed_volumes(y, ring).min()
    for p in cand:
        y[v] = p
        val = signed_volumes(y, ring).min()
        if val > best_val:
            best, best_val = p.copy(), val
    y[v] = best
    return best_val


def local_untangle(mesh: TetMesh, y: np.ndarray, movable: np.ndarray, passes: int = 5, log=None, sphere=None,
                   slidable=None, n_orig=None):  # fmt: skip
    """Reposition single vertices of inverted tets, one at a time, a few passes.

    Free (interior) vertices: a small LP maximizes the smallest det of the vertex's ring with the
    other vertices fixed. With ``sphere=(centre, radius)``, instead, the ``slidable`` boundary
    vertices of inverted tets that no interior move can fix (no movable vertex, or only vertices
    with index >= ``n_orig`` if that is given) move on that sphere (best of random nearby positions).
    Returns (points, n_inverted).
    """
    rng = np.random.default_rng(0)
    y = np.array(y, dtype=np.float64)
    t2v = [[] for _ in range(mesh.n_vertices)]
    for i, t in enumerate(mesh.tets):
        for v in t:
            t2v[v].append(i)
    for p in range(passes):
        inv = np.flatnonzero(signed_volumes(y, mesh.tets) <= 0)
        if inv.size == 0:
            break
        if sphere is None:
            verts = [v for v in np.unique(mesh.tets[inv]) if movable[v]]
        else:  # slide boundary vertices of inverted tets that no interior move can fix
            # stuck: no movable vertex, or only the centroids of split all-boundary tets (index >= n_orig)
            t = mesh.tets[inv]
            stuck = inv[~(movable[t] & (t < (n_orig or mesh.n_vertices))).any(axis=1)]
            sl = slidable if slidable is not None else ~movable
            verts = [v for v in np.unique(mesh.tets[stuck]) if sl[v]]
        moved = 0
        for v in verts:
            ring = mesh.tets[t2v[v]]
            before = signed_volumes(y, ring).min()
            if sphere is not None:
                moved += int(_slide_on_sphere(y, ring, v, sphere, rng) > before)
                continue
            pts = y[np.unique(ring)]
            pad = 0.5 * np.ptp(pts, axis=0).max()
            pos, t = _ring_lp(y, ring, v, (pts.min(0) - pad, pts.max(0) + pad))
            if pos is None:
                continue
            old = y[v].copy()
            y[v] = pos
            if signed_volumes(y, ring).min() <= before:
                y[v] = old
            else:
                moved += 1
        n = int((signed_volumes(y, mesh.tets) <= 0).sum())
        if log:
            log(f"local untangle pass {p + 1}: moved {moved} vertices, inverted {n}")
        if moved == 0:
            break
    return y, int((signed_volumes(y, mesh.tets) <= 0).sum())


# --------------------------------------------------------------------------- driver
@dataclasses.dataclass
class OptimizeResult:
    """What :func:`optimize_map` returns."""

    mesh: TetMesh  # the source mesh (with split tets, if any were split)
    points: np.ndarray  # optimized image points
    init: np.ndarray  # the start map on ``mesh``
    energy_before: float
    energy_after: float
    steps: int
    accepted_steps: int
    seconds: float
    solver: str
    converged: bool
    n_inverted_after: int
    n_inverted_start: int
    untangled: bool
    untangle_iterations: int
    n_split: int  # interior vertices added by split_boundary_tets (refine_all_boundary_tets)
    all_boundary_tets: int
    sphere_repair: object  # a SphereRepair (boundary='sphere'), else None
    n_pinned_vertices: int  # vertices whose Eq. 15 Jacobian no allowed move changes (see pinned_vertices)
    K_max_pinned: float  # their largest K (a floor for max K; nan if there are none)
    history: list
    message: str


def _untangle_start(mesh, rest, param: MapParam, x, scale, boundary, untangle_steps, untangle_eps0, log):
    """Make every tet of the start positive: LP moves, boundary slides (sphere mode), Garanzha rounds.

    The global rounds hold the boundary fixed, also in sphere mode (sliding while tangled folds
    the boundary); there the boundary only moves by local slides. Returns (x, untangled, rounds).
    """
    if param.free.size == 0:
        return x, False, 0
    free, bnd = np.asarray(param.free), np.asarray(param.bnd)
    slide = boundary == "sphere"
    interior = ~mesh.is_boundary_vertex
    slidable = np.zeros(mesh.n_vertices, bool)
    slidable[bnd] = slide
    sphere = (np.asarray(param.centre), float(param.radius))

    def fixed_at(xx):  # the map with x's boundary held fixed
        return MapParam(param(xx), param.free, param.bnd, param.centre, param.radius, False)

    def repair(xx):
        """Single-vertex LP moves (cheap, fix most start-map inversions); then boundary slides."""
        yl = np.array(param(xx))
        yl, n = local_untangle(mesh, yl, interior, log=log)
        if n and slide:
            yl, n = local_untangle(mesh, yl, interior, log=log, sphere=sphere, passes=10, slidable=slidable)
            yl, n = local_untangle(mesh, yl, interior, log=log)
        out = {"interior": jnp.asarray(yl[free])}
        if slide:
            out["boundary"] = jnp.asarray(yl[bnd]) - param.centre
        return out, n

    x, n_left = repair(x)
    it = 0
    for rnd in range(3 if n_left else 0):
        pfix = fixed_at(x)
        xi, n_left, k = untangle(rest, pfix, {"interior": x["interior"]}, scale,
                                 max_outer=untangle_steps if rnd == 0 else 10, log=log, eps0=untangle_eps0)  # fmt: skip
        it += k
        x = {**x, "interior": xi["interior"]}
        if n_left == 0:
            break
        x, n_left = repair(x)
        if n_left == 0:
            break
    if n_left:
        log(f"could not untangle: {n_left} tets still inverted after {it} rounds")
    return x, n_left == 0, it


@in_float64  # the flip test, the +inf guard and the bitwise boundary need it
def optimize_map(
    source: TetMesh,
    init,
    energy: str = "K+lambda*C_smooth",
    lam: float = 1.0,
    solver: str = "lbfgs",
    max_steps: int = 500,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    level: str = "both",
    boundary: str = "fixed",
    split_boundary_tets: bool = False,
    untangle_steps: int = 20,
    untangle_eps0: float = 0.01,
    report_every: int = 10,
    progress: bool | Callable = False,
    delta: float = 1e-2,
) -> OptimizeResult:
    """Minimize ``energy`` over the interior vertices of the map ``source → init``.

    ``energy``: a name from :data:`voldist_jax.ENERGIES`; default ``K+lambda*C_smooth`` (Eq. 28
    with smooth maxima, δ = ``delta``: the max in K and C has a kink where its two arguments
    meet, which stalls quasi-Newton methods, and the smooth max is within δ/2 of it).
    ``level``: ``vertex`` (Eq. 15 Jacobians, the paper's Eq. 28), ``tet`` (per tet, volume-weighted)
    or ``both`` (default: their sum). A vertex-averaged Jacobian does not see one tet of its ring
    flattening, so with ``vertex`` alone the descent drives single tets towards det = 0, where the
    flip-free line search can only take tiny steps and the solver stalls; the per-tet term is
    +inf at det = 0 and keeps them open.
    ``boundary``: ``fixed`` (bitwise) or ``sphere`` (boundary vertices slide on the sphere fitted
    to the start's boundary). ``progress``: True to print progress lines (step, energy, K̄, max K,
    inverted count) to stderr, or a callable that receives each line. Runs in float64 whatever
    the global JAX setting. Never raises on failure to untangle: the result says so
    (``untangled=False``, ``n_inverted_after``) and holds the best map found.
    """
    if solver not in SOLVERS:
        raise VoldistError(f"unknown solver {solver!r}; choose one of {list(SOLVERS)}")
    if level not in ("vertex", "tet", "both"):
        raise VoldistError(f"level must be 'vertex', 'tet' or 'both', got {level!r}")
    if boundary not in ("fixed", "sphere"):
        raise VoldistError(f"boundary must be 'fixed' or 'sphere', got {boundary!r}")
    if max_steps < 0:
        raise VoldistError(f"max_steps must be >= 0, got {max_steps}")
    get_energy(energy)
    y0 = source.image(init, name="init").astype(np.float64)
    t_start = time.perf_counter()
    n_allb = int(source.all_boundary_tets.size)
    mesh, n_split = source, 0
    if split_boundary_tets and n_allb:
        mesh, y0, n_split = refine_all_boundary_tets(source, y0)
    log = _logger(progress)
    if n_split:
        log(f"split_boundary_tets: added {n_split} interior vertices (interior-edge midpoints, centroids) to the "
            f"{n_allb} tets with all four vertices on the boundary: {source.n_tets} → {mesh.n_tets} tets")  # fmt: skip
    elif n_allb:
        log(f"note: {n_allb} tets have all four vertices on the boundary; with a fixed boundary they cannot change "
            "(use split_boundary_tets / --split-boundary-tets)")  # fmt: skip
    inv_allb = int(np.sum(signed_volumes(y0, source.tets[source.all_boundary_tets]) <= 0)) if n_allb else 0
    if inv_allb:
        log(f"{inv_allb} of the {n_allb} all-boundary tets are inverted in the start map: " + (
            "they were split, so their pieces can untangle if the boundary image is not folded" if n_split else
            "no interior move can fix them" + (" (boundary vertices will slide on the sphere)" if boundary == "sphere"
                                               else "; boundary='sphere' lets their vertices slide")))  # fmt: skip
    rest = rest_geometry(mesh, dtype=jnp.float64)
    free = np.flatnonzero(~mesh.is_boundary_vertex)
    bnd = mesh.boundary_vertices
    c, r = (np.zeros(3), 1.0)
    ybase, sphere_repair = y0, None
    if boundary == "fixed":
        _warn_folded_sphere_boundary(mesh, y0, log)
    if boundary == "sphere":
        # the sphere: fitted to the boundary vertices that the start map put on one; a radial map of
        # a domain that is not star-shaped leaves others inside the ball and folds the boundary image,
        # so every boundary vertex is projected onto the sphere and the boundary unfolded there first
        c, r, on, tol = boundary_sphere(y0[bnd])
        if not np.isfinite(tol):
            log(f"the start map puts no half of its {bnd.size} boundary vertices within 10% of one sphere; "
                f"using the least-squares sphere, centre {np.round(c, 6).tolist()}, radius {r:.6g}")  # fmt: skip
        else:
            log(f"sphere of the start map: centre {np.round(c, 6).tolist()}, radius {r:.6g} "
                f"({int(on.sum())} of {bnd.size} boundary vertices on it to {tol:g}·r)")  # fmt: skip
        sphere_repair = untangle_boundary_on_sphere(mesh, y0, c, r, log=log)
        ybase = sphere_repair.points
        log(f"all {bnd.size} boundary vertices slide on that sphere")
    param = MapParam(jnp.asarray(ybase), jnp.asarray(free), jnp.asarray(bnd), jnp.asarray(c), jnp.asarray(r), boundary == "sphere")
    x = param.variables()
    movable = np.zeros(mesh.n_vertices, bool)
    movable[free] = True
    movable[bnd] = boundary == "sphere"
    pinned = pinned_vertices(mesh, movable)
    k_pinned = _pinned_report(rest, ybase, pinned, log)
    scale = _scale(rest, jnp.asarray(y0))
    params = EnergyParams(lam=float(lam), delta=float(delta))
    fn = objective_fn(rest, param, energy, params, level, scale)
    fn_j = jax.jit(lambda x: fn(x, None)[0])
    monitor = _monitor(rest, param)
    n_inv_start = _n_inverted(rest, y0)
    n_inv_now = monitor(x)["n_inverted"]
    history: list = []
    untangled, it_unt = True, 0
    if n_inv_now > 0:
        log(f"start map inverts {n_inv_now} tets: untangling (Garanzha et al. 2021, then local LP repair)")
        x, untangled, it_unt = _untangle_start(mesh, rest, param, x, scale, boundary, untangle_steps, untangle_eps0, log)
    # energy of the start map itself (inf if it inverts tets)
    e_before = float(jax.jit(points_objective(rest, energy, params, level, scale))(jnp.asarray(y0)))
    steps = accepted = 0
    converged = False
    frozen_t = None
    if not untangled and free.size:
        # optimize the rest: what stays inverted is left out of the energy, the guard and the step bound
        from ._stats import distortion_fields

        f = distortion_fields(rest, param(x))
        frozen_t, frozen_v = f["inverted_t"], f["inverted_v"] | ~jnp.isfinite(f["K_v"])
        log(f"optimizing the rest of the map: {int(frozen_t.sum())} inverted tets and {int(frozen_v.sum())} "
            "vertices are left out of the energy")  # fmt: skip
        fn = objective_fn(rest, param, energy, params, level, scale, frozen_t, frozen_v)
        fn_j = jax.jit(lambda x: fn(x, None)[0])
    if free.size:
        tets = rest.tets

        def max_step(xa, dx):
            ya = param(xa)
            yb = param((xa**ω + dx**ω).ω)
            return max_feasible_step(tets, ya, yb - ya, ignore=frozen_t)

        x, steps, accepted, converged, history = _run(
            solver, fn, fn_j, x, max_step, max_steps, rtol, atol, monitor, report_every, log, history
        )
    y = np.array(param(x), dtype=np.float64)
    if boundary == "fixed":
        y[bnd] = y0[bnd]  # already equal bitwise; this makes it explicit
    e_after = float(fn_j(x))
    # inverted by sign, or flat to working precision (the measure's definition): count both
    n_after = max(int(np.sum(signed_volumes(y, mesh.tets) <= 0)), monitor(x)["n_inverted"])
    msg = "converged" if converged else "step budget reached"
    if not untangled:
        msg = "could not untangle the start map (the inverted tets were left out; the rest was optimized: " + msg + ")"
    if n_after:
        msg += f"; {n_after} tets inverted in the result"
    return OptimizeResult(
        mesh=mesh, points=y, init=y0, energy_before=e_before, energy_after=e_after, steps=steps,
        accepted_steps=accepted, seconds=time.perf_counter() - t_start, solver=solver, converged=bool(converged),
        n_inverted_after=n_after, n_inverted_start=n_inv_start, untangled=untangled, untangle_iterations=it_unt,
        n_split=n_split, all_boundary_tets=n_allb, sphere_repair=sphere_repair,
        n_pinned_vertices=int(pinned.sum()), K_max_pinned=k_pinned, history=history, message=msg,
    )  # fmt: skip


def _warn_folded_sphere_boundary(mesh: TetMesh, y, log) -> int:
    """Say when a start that looks like a ball map has boundary triangles facing its sphere's centre.

    If every boundary vertex is on the sphere, such a triangle is folded: the boundary image then
    covers part of the sphere more than once, and no injective map has this boundary. If some
    boundary vertices are inside the ball, it only shows that the boundary image is not a star
    about the centre (as a radial map of a domain that is not star-shaped leaves it).
    """
    from ._sphere import cone_volumes

    bnd = mesh.boundary_vertices
    c, r, on, tol = boundary_sphere(y[bnd])
    if not tol <= 1e-3:
        return 0  # not a ball map's boundary
    n = int(np.sum(cone_volumes(y - c, mesh.boundary_faces) <= 0))
    off = int(np.sum(np.abs(np.linalg.norm(y[bnd] - c, axis=1) - r) > 1e-5 * r))
    if n and off == 0:
        log(f"the start map folds its boundary on its sphere: {n} of {len(mesh.boundary_faces)} boundary triangles "
            "face its centre, so no injective map has this boundary (boundary='sphere' unfolds it)")  # fmt: skip
    elif n:
        log(f"the start map's boundary image is not a star about its sphere's centre: {off} boundary vertices lie "
            f"inside the ball and {n} boundary triangles face the centre (boundary='sphere' projects and unfolds "
            "them)")  # fmt: skip
    return n


def _pinned_report(rest, y, pinned, log) -> float:
    """Log the vertices whose K no allowed move can change; return their largest K (nan if none)."""
    if not pinned.any():
        return float("nan")
    from ._stats import distortion_fields

    f = distortion_fields(rest, jnp.asarray(y))
    k = np.asarray(f["K_v"])
    w = np.asarray(rest.cell_volumes)
    ok = np.isfinite(k)
    kp = float(np.max(k[pinned & ok])) if (pinned & ok).any() else float("inf")
    share = float(np.sum((w * np.where(ok, k, 0))[pinned]) / np.sum(w[ok]))
    log(f"{int(pinned.sum())} vertices are pinned: all their neighbours are fixed, so their Eq. 15 Jacobian "
        f"cannot change; their largest K is {kp:.4g} and they contribute {share:.4g} to K̄ "
        "(split_boundary_tets gives them interior neighbours)")  # fmt: skip
    return kp


def _n_inverted(rest, y) -> int:
    jt = mapped_jacobians(rest, jnp.asarray(y))
    return int(jnp.sum(is_inverted(singular_values(jt), jnp.linalg.det(jt))))


def _logger(progress):
    if callable(progress):
        return progress
    if progress:
        from rich.console import Console

        con = Console(stderr=True)
        return lambda s: con.print(s)
    return lambda s: None


def _monitor(rest, param):
    from ._stats import distortion_fields

    @jax.jit
    def m(x):
        f = distortion_fields(rest, param(x))
        ok = ~f["inverted_v"]
        w = jnp.where(ok, rest.cell_volumes, 0.0)
        return {
            "K_mean": jnp.sum(w * jnp.where(ok, f["K_v"], 0.0)) / jnp.sum(w),
            "K_max": jnp.max(jnp.where(ok, f["K_v"], -jnp.inf)),
            "C_mean": jnp.sum(w * jnp.where(ok, f["C_v"], 0.0)) / jnp.sum(w),
            "n_inverted": jnp.sum(f["inverted_t"]),
        }

    return lambda x: {k: (int(v) if k == "n_inverted" else float(v)) for k, v in m(x).items()}


def _run(solver_name, fn, fn_j, x, max_step, max_steps, rtol, atol, monitor, report_every, log, history):
    t0 = time.perf_counter()

    def record(i, acc, xx, force=False):
        if force or i % report_every == 0:
            row = {"step": i, "accepted": acc, "energy": float(fn_j(xx)), **monitor(xx), "seconds": time.perf_counter() - t0}
            history.append(row)
            log(f"step {i:5d}  energy {row['energy']:.6g}  K̄ {row['K_mean']:.4f}  max K {row['K_max']:.4g}  "
                f"inverted {row['n_inverted']}")  # fmt: skip

    record(0, 0, x, force=True)
    if solver_name == "jaxopt_lbfgs":
        return _run_jaxopt(fn, fn_j, x, max_step, max_steps, rtol, record, history)
    solver = make_solver(solver_name, max_step, rtol=rtol, atol=atol)
    f_struct = jax.ShapeDtypeStruct((), jnp.float64)
    state = solver.init(fn, x, None, {}, f_struct, None, frozenset())
    step = eqx.filter_jit(lambda x, s: solver.step(fn, x, None, {}, s, frozenset())[:2])
    term = eqx.filter_jit(lambda x, s: solver.terminate(fn, x, None, {}, s, frozenset()))
    converged = False
    i = 0
    for i in range(1, max_steps + 1):
        x, state = step(x, state)
        done, result = term(x, state)
        record(i, int(getattr(state, "num_accepted_steps", i)), x)
        if bool(done):
            converged = result == optx.RESULTS.successful
            break
    if not history or history[-1]["step"] != i:
        record(i, int(getattr(state, "num_accepted_steps", i)), x, force=True)
    return x, i, int(getattr(state, "num_accepted_steps", i)), bool(converged), history


def _run_jaxopt(fn, fn_j, x, max_step, max_steps, tol, record, history):
    """jaxopt.LBFGS backend: its own zoom line search on the +inf-guarded energy; any step that
    crosses a flip is cut back to 0.8× the first flip and the solver restarted from there."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import jaxopt

    solver = jaxopt.LBFGS(fun=lambda x: fn(x, None)[0], maxiter=max_steps, tol=tol)
    state = solver.init_state(x)
    update = jax.jit(solver.update)
    ms = jax.jit(max_step)
    i, converged = 0, False
    for i in range(1, max_steps + 1):
        x_new, state_new = update(x, state)
        dx = (x_new**ω - x**ω).ω
        t = float(ms(x, dx))
        if t <= 1.0 or not np.isfinite(float(fn_j(x_new))):
            x = (x**ω + (0.8 * min(t, 1.0)) * dx**ω).ω
            state = solver.init_state(x)
        else:
            x, state = x_new, state_new
        record(i, i, x)
        if float(state.error) <= tol:
            converged = True
            break
    record(i, i, x, force=True)
    return x, i, i, converged, history
