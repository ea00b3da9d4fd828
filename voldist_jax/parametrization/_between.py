"""Maps between two shapes: upper estimates of K(D1, D2) and C(D1, D2) (Eq. 18–19).

:func:`map_between` maps the volume of one tet mesh A injectively onto the volume of another, B:

1. **Both onto the ball** (:func:`~._pipeline.parametrize`, or cached :class:`BallMap` s): g1 on A, g2 on B.
2. **Align the balls** by a rotation R: the identity, or (``align='auto'``) the best of the identity and the
   24 rotations taking A's principal axes onto B's, scored by the composed start below (the mean of
   log K over tets, or with ``target='max'`` their max, capped at log 1000, an inverted tet counting as the
   cap). With ``align='auto'`` each rotation also gives an *affine* candidate: the affine map nearest to its
   composed start, refined by affine ICP of A's boundary onto B's surface, A's boundary vertices then on their
   closest points of B (for B = M·A this is M).
3. **Composed start** f0 = g2⁻¹∘R∘g1 at A's vertices: an interior vertex by point location in g2's image
   mesh (a KD-tree on tet centroids, then the barycentric test; a point outside every tet takes the
   nearest tet's affine extension); a boundary vertex by central projection of R·g1 onto g2's boundary
   triangles, which is a bijection of the sphere because none of them faces the center. A's boundary thus
   lands exactly on B's boundary surface.
4. **Untangle and minimize Eq. 28 with A's boundary held** (:func:`~voldist_jax.optim.untangle_map`,
   :func:`~voldist_jax.optim.optimize_map`, projected Newton), splitting the interior edges of tets left
   inverted where the untangling stalls.
5. **Sliding**: L-BFGS rounds in which A's boundary vertices move in the tangent planes of B's surface and
   are put back on it through g2's sphere coordinates (p → u = g2(p)/|g2(p)| → central projection →
   g2⁻¹(u)), each trial step no longer than the flip-free bound and rejected if the put-back inverts a tet.
6. With ``target='max'``, sliding stages on the p-norm of K (p = 4, 8, ... ``max_p``), from whichever of the
   untangled start and the mean-optimal map has the lower max K; the result is the map of least max K among
   those and the p-stages' maps (all injective, A's boundary on B's), recorded as stage ``max_target``.

The map is *injective* when no tet of A's (refined) mesh has det ≤ 0 under the relative rule of
:func:`~voldist_jax.is_inverted` and A's boundary triangles, seen in g2's sphere coordinates, all face
outwards (so A's boundary covers B's once).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import MapError
from ..core import (
    TetMesh,
    determinant,
    in_float64,
    is_inverted,
    mapped_jacobians,
    measure,
    qc_terms,
    rest_geometry,
    safe_inputs,
    singular_values,
    vertex_jacobians_from_points,
)
from ..geometry import refine_around
from ..optim import (
    Objective,
    OptimizeOptions,
    make_args,
    max_feasible_step,
    mean_scale,
    optimize_map,
    points_energy,
    untangle_map,
)
from ._between_options import BetweenOptions
from ._options import PARAMETRIZE_OPTIMIZE, ParametrizeOptions
from ._pipeline import Stages, folded_boundary, parametrize

logger = logging.getLogger("voldist_jax")

#: log K of an inverted tet, and the cap of log K, in the alignment score.
_SCORE_CAP = float(np.log(1e3))


# ---------------------------------------------------------------------------- ball maps
@dataclasses.dataclass
class BallMap:
    """An injective map of a shape onto a ball: what :func:`map_between` needs of :func:`parametrize`.

    ``mesh`` is the shape's (refined) tet mesh, ``points`` `(n, 3)` its image in the ball of ``center``,
    ``radius``; ``summary`` the :func:`~voldist_jax.measure` summary of that map.
    """

    mesh: TetMesh
    points: np.ndarray
    center: np.ndarray
    radius: float
    injective: bool
    summary: dict
    seconds: float = 0.0

    @classmethod
    def of(cls, result) -> BallMap:
        """The ball map of a :class:`ParametrizeResult`."""
        return cls(
            mesh=result.mesh, points=np.asarray(result.points, np.float64), center=np.asarray(result.center),
            radius=float(result.radius), injective=bool(result.injective), summary=dict(result.summary),
            seconds=float(result.seconds),
        )  # fmt: skip

    def save(self, path) -> None:
        """Write it to ``path`` (an ``.npz``), atomically when ``path`` is a temporary name."""
        with open(path, "wb") as f:
            np.savez(
                f, source=self.mesh.points, tets=self.mesh.tets, points=self.points, center=self.center,
                radius=self.radius, injective=self.injective, seconds=self.seconds,
                summary=json.dumps(self.summary, default=float), name=self.mesh.name,
            )  # fmt: skip

    @classmethod
    def load(cls, path) -> BallMap:
        """Read what :meth:`save` wrote."""
        with np.load(Path(path), allow_pickle=False) as z:
            mesh = TetMesh(z["source"], z["tets"], name=str(z["name"]))
            return cls(
                mesh=mesh, points=z["points"], center=z["center"], radius=float(z["radius"]),
                injective=bool(z["injective"]), summary=json.loads(str(z["summary"])), seconds=float(z["seconds"]),
            )  # fmt: skip


def ball_map_of(
    mesh: TetMesh,
    options: ParametrizeOptions | None = None,
    optimize: OptimizeOptions | None = None,
    *,
    progress: Callable[[str], Any] | None = None,
) -> BallMap:
    """:func:`parametrize` ``mesh`` and keep what :func:`map_between` needs.

    **Arguments:**

    - `mesh`: a :class:`~voldist_jax.TetMesh` whose boundary is one closed genus-0 surface.
    - `options`, `optimize`, `progress`: as for :func:`parametrize`.

    **Returns:** a :class:`BallMap` (raises :class:`~voldist_jax.MapError` if the ball map is not injective).
    """
    res = parametrize(mesh, options, optimize, progress=progress)
    if not res.injective:
        raise MapError(
            f"{mesh.name}: its ball map is not injective ({res.n_inverted_after} tets inverted, "
            f"{res.folded_boundary_after} boundary triangles folded); no composed start can be built on it"
        )
    return BallMap.of(res)


# ---------------------------------------------------------------------------- point location
class _TetLocator:
    """Barycentric coordinates of query points in a tet mesh (KD-tree on tet centroids, then the test)."""

    def __init__(self, points: np.ndarray, tets: np.ndarray):
        from scipy.spatial import cKDTree

        self.points, self.tets = np.asarray(points, np.float64), np.asarray(tets)
        p = self.points[self.tets]
        self.a = p[:, 0]
        self.inv = np.linalg.inv(np.swapaxes(p[:, 1:] - p[:, :1], 1, 2))  # columns: the 3 edges from vertex 0
        self.tree = cKDTree(p.mean(axis=1))

    def locate(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tet ids, barycentrics `(m, 4)`, inside?) of each query point; a point in no tet gets the
        candidate whose smallest barycentric is largest (the affine extension of the nearest tet)."""
        q = np.asarray(q, np.float64)
        tid, bary = np.zeros(len(q), int), np.zeros((len(q), 4))
        todo = np.arange(len(q))
        for k in (16, 64, 256):
            k = min(k, len(self.tets))
            t, b = self._best(q[todo], k)
            tid[todo], bary[todo] = t, b
            todo = todo[b.min(axis=1) < -1e-12]
            if todo.size == 0 or k == len(self.tets):
                break
        return tid, bary, bary.min(axis=1) >= -1e-12

    def _best(self, q, k):
        _, cand = self.tree.query(q, k=k)
        cand = cand.reshape(len(q), -1)
        lam = np.einsum("nkij,nkj->nki", self.inv[cand], q[:, None] - self.a[cand])
        b = np.concatenate([1 - lam.sum(-1, keepdims=True), lam], axis=-1)
        best = np.argmax(b.min(-1), axis=1)
        rows = np.arange(len(q))
        return cand[rows, best], b[rows, best]


class _ConeLocator:
    """Central projection onto triangles inscribed in a sphere about the origin: for a direction u, the
    triangle whose cone contains it and the barycentrics of the ray's hit point on it."""

    def __init__(self, w: np.ndarray):
        from scipy.spatial import cKDTree

        self.inv = np.linalg.inv(np.swapaxes(w, 1, 2))  # columns w0, w1, w2
        c = w.mean(axis=1)
        self.tree = cKDTree(c / np.linalg.norm(c, axis=1, keepdims=True))
        self.n = len(w)

    def locate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.asarray(u, np.float64)
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        fid, bary = np.zeros(len(u), int), np.zeros((len(u), 3))
        todo = np.arange(len(u))
        for k in (8, 32, 128, self.n):
            k = min(k, self.n)
            _, cand = self.tree.query(u[todo], k=k)
            cand = cand.reshape(len(todo), -1)
            lam = np.einsum("nkij,nj->nki", self.inv[cand], u[todo])
            b = lam / lam.sum(-1, keepdims=True)
            score = np.where(lam.sum(-1) > 0, b.min(-1), -np.inf)
            best = np.argmax(score, axis=1)
            rows = np.arange(len(todo))
            fid[todo], bary[todo] = cand[rows, best], b[rows, best]
            todo = todo[score[rows, best] < -1e-12]
            if todo.size == 0 or k == self.n:
                break
        return fid, np.clip(bary, 0.0, None) / np.clip(bary, 0.0, None).sum(-1, keepdims=True)


class _Target:
    """B with its ball map g2: locations in g2's image, central projection onto its boundary, and the
    way back onto B's surface from a point near it."""

    def __init__(self, ball: BallMap):
        self.ball = ball
        self.points = np.asarray(ball.mesh.points, np.float64)
        self.faces = ball.mesh.boundary_faces
        self.image = _TetLocator(ball.points, ball.mesh.tets)
        self.cones = _ConeLocator(ball.points[self.faces] - ball.center)

    def on_surface(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """g2⁻¹ of sphere directions u `(m, 3)`: (points on B's surface, their B boundary triangle)."""
        fid, bary = self.cones.locate(u)
        return np.einsum("mk,mkj->mj", bary, self.points[self.faces[fid]]), fid

    def inside(self, q: np.ndarray) -> np.ndarray:
        """g2⁻¹ of points q `(m, 3)` of the ball."""
        tid, bary, _ = self.image.locate(q)
        return np.einsum("mk,mkj->mj", bary, self.points[self.ball.mesh.tets[tid]])

    def sphere_coords_on_faces(self, p: np.ndarray, fid: np.ndarray) -> np.ndarray:
        """g2(p) − center for points p `(m, 3)` in the planes of B's boundary triangles ``fid`` (the affine map
        of each triangle onto g2's image of it, extended to its plane): exact, without a point location, for
        the tangent moves of the sliding stage (a point on its triangle goes back to itself)."""
        q = self.points[self.faces[fid]]
        e1, e2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
        m = np.stack([e1, e2, np.cross(e1, e2)], axis=2)
        st = np.linalg.solve(m, (p - q[:, 0])[..., None])[..., 0]
        bary = np.stack([1 - st[:, 0] - st[:, 1], st[:, 0], st[:, 1]], axis=1)
        w = self.ball.points[self.faces[fid]] - self.ball.center
        return np.einsum("mk,mkj->mj", bary, w)

    def normals(self, fid: np.ndarray) -> np.ndarray:
        p = self.points[self.faces[fid]]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)


# ---------------------------------------------------------------------------- alignment and start
def candidate_rotations(mesh_a: TetMesh, mesh_b: TetMesh) -> list[tuple[str, np.ndarray]]:
    """The identity and the 24 rotations taking A's principal axes onto B's (every signed permutation of the
    axes with det +1), each with a name.

    **Arguments:**

    - `mesh_a`, `mesh_b`: the two :class:`~voldist_jax.TetMesh` es; their volume-weighted second moments give the axes.

    **Returns:** a list of ``(name, R)``, `R` `(3, 3)` a rotation with B ≈ R·A about the centroids.
    """
    va, vb = _principal_axes(mesh_a), _principal_axes(mesh_b)
    out = [("identity", np.eye(3))]
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            s = np.zeros((3, 3))
            s[list(perm), range(3)] = signs
            r = vb @ s @ va.T
            if np.linalg.det(r) > 0:
                out.append((f"axes perm={''.join(map(str, perm))} signs={''.join('+-'[x < 0] for x in signs)}", r))
    return out


def _principal_axes(mesh: TetMesh) -> np.ndarray:
    c = mesh.points[mesh.tets].mean(axis=1)
    w = mesh.volumes / mesh.volumes.sum()
    d = c - w @ c
    _, v = np.linalg.eigh((d * w[:, None]).T @ d)
    return v[:, ::-1]  # largest axis first


def _composed(ball_a: BallMap, target: _Target, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f0 = g2⁻¹∘R∘g1 at A's vertices, and the sphere directions of A's boundary vertices."""
    mesh, g1 = ball_a.mesh, ball_a.points
    x = (g1 - ball_a.center) / ball_a.radius @ r.T  # R·g1 in the unit ball
    bnd = mesh.boundary_vertices
    interior = np.setdiff1d(np.arange(mesh.n_vertices), bnd)
    y = np.empty_like(g1)
    y[bnd], _ = target.on_surface(x[bnd])
    b = target.ball
    y[interior] = target.inside(b.center + b.radius * x[interior])
    return y, x[bnd]


def _affine_candidate(
    mesh: TetMesh, target: _Target, y_ref: np.ndarray, iterations: int = 30
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """An affine start: the affine map x ↦ Mx + t nearest to the start ``y_ref`` (least squares over A's
    vertices), refined by affine ICP of A's boundary onto B's surface (closest points, then the least-squares
    fit again), A's boundary vertices then put on their closest points. Returns (map, the boundary vertices'
    sphere directions, the rotation of M's polar decomposition), or None when det M ≤ 0. For B = M·A it finds
    M itself, which a composed start only approaches."""
    import igl

    x = np.asarray(mesh.points, np.float64)
    x1 = np.hstack([x, np.ones((len(x), 1))])
    fit, *_ = np.linalg.lstsq(x1, np.asarray(y_ref, np.float64), rcond=None)
    bnd = mesh.boundary_vertices
    pts, faces = np.ascontiguousarray(target.points), np.ascontiguousarray(target.faces)
    for _ in range(iterations):
        if np.linalg.det(fit[:3]) <= 0:
            return None
        _, fid, closest = igl.point_mesh_squared_distance(np.ascontiguousarray(x1[bnd] @ fit), pts, faces)
        new, *_ = np.linalg.lstsq(x1[bnd], closest, rcond=None)
        done = np.abs(new - fit).max() <= 1e-12 * max(np.abs(fit).max(), 1.0)
        fit = new
        if done:
            break
    if np.linalg.det(fit[:3]) <= 0:
        return None
    y = x1 @ fit
    _, fid, closest = igl.point_mesh_squared_distance(np.ascontiguousarray(y[bnd]), pts, faces)
    y[bnd] = closest
    u = target.sphere_coords_on_faces(closest, np.asarray(fid))
    w, _, vt = np.linalg.svd(fit[:3].T)
    return y, u / np.linalg.norm(u, axis=1, keepdims=True), w @ vt


def _tet_log_k(inv_edges: np.ndarray, tets: np.ndarray, y: np.ndarray) -> np.ndarray:
    """log K per tet of the map (numpy; inverted tets get the cap), for the alignment score."""
    p = y[tets]
    j = np.swapaxes(p[:, 1:] - p[:, :1], 1, 2) @ inv_edges
    det = np.linalg.det(j)
    s = np.linalg.svd(j, compute_uv=False)
    ok = det > 1e-12 * s[:, 0] ** 3
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.maximum(s[:, 0] ** 3 / det, det / s[:, 2] ** 3)
        logk = np.where(ok, np.minimum(np.log(k), _SCORE_CAP), _SCORE_CAP)
    return logk


# ---------------------------------------------------------------------------- the result
@dataclasses.dataclass
class BetweenResult:
    """What :func:`map_between` returns; :meth:`as_dict` is the JSON report."""

    mesh: TetMesh  # A's mesh the map is defined on (refined where tets were split)
    points: np.ndarray  # the map's image points, on B (boundary on B's boundary surface)
    start_points: np.ndarray  # the composed start g2⁻¹∘R∘g1 on ``mesh``
    injective: bool
    n_inverted: int
    folded_boundary: int  # A's boundary triangles facing inwards in g2's sphere coordinates
    rotation: np.ndarray
    alignment: str  # which candidate R is
    alignment_scores: dict  # candidate name → score (mean capped log K of its composed start)
    summary: dict  # measure() summaries: the result, the composed start, the held stage's map
    summary_start: dict
    summary_held: dict
    summary_mean: dict  # the map after the mean-targeting stages (the result's own with target='mean')
    via_ball: dict  # K_max of both ball maps and their product, the via-ball bound of K(A, B)
    stages: dict
    seconds: float

    def as_dict(self) -> dict:
        s, s0 = self.summary, self.summary_start
        keys = ("K_mean", "K_max", "C_mean", "C_max", "n_inverted", "K_p50", "C_p50")
        return {
            "injective": self.injective,
            "K_AB_upper": s["K_max"] if self.injective else None,
            "C_AB_upper": s["C_max"] if self.injective else None,
            "K_mean": s["K_mean"],
            "C_mean": s["C_mean"],
            "K_max": s["K_max"],
            "C_max": s["C_max"],
            "n_tets": s["n_tets"],
            "n_inverted": self.n_inverted,
            "folded_boundary": self.folded_boundary,
            "start": {k: s0.get(k) for k in keys},
            "held": {k: self.summary_held.get(k) for k in keys},
            "mean_optimal": {k: self.summary_mean.get(k) for k in keys},
            "via_ball": self.via_ball,
            "alignment": self.alignment,
            "rotation": self.rotation.tolist(),
            "alignment_scores": self.alignment_scores,
            "stages": self.stages,
            "seconds": self.seconds,
        }


# ---------------------------------------------------------------------------- the pipeline
@in_float64
def map_between(
    mesh_a: TetMesh | BallMap,
    mesh_b: TetMesh | BallMap,
    options: BetweenOptions | None = None,
    optimize: OptimizeOptions | None = None,
    *,
    parametrize_options: ParametrizeOptions | None = None,
    progress: Callable[[str], Any] | None = None,
) -> BetweenResult:
    """An injective map of A's volume onto B's, and the upper estimates of K(A, B), C(A, B) it gives.

    See the module docstring for the stages. Never raises because the result is not injective:
    ``injective`` says so.

    **Arguments:**

    - `mesh_a`, `mesh_b`: the two shapes, each a :class:`~voldist_jax.TetMesh` (parametrized here) or the
      :class:`BallMap` of one (cached, e.g. across the pairs of a distance matrix).
    - `options`: a :class:`BetweenOptions`; default `BetweenOptions()`.
    - `optimize`: the optimizer's :class:`~voldist_jax.OptimizeOptions` (energy, λ, δ, level, untangling);
      default :data:`PARAMETRIZE_OPTIMIZE`. The boundary is held, then slides on B's surface, whatever its
      ``boundary`` says.
    - `parametrize_options`: the :class:`ParametrizeOptions` of the ball maps made here.
    - `progress`: a callable receiving each progress line; default the `voldist_jax` logger.

    **Returns:** a :class:`BetweenResult`: `points` `(n, 3)` on its `mesh` (A's, refined), the verdict, the
    summaries of the result, of the composed start and of the held stage, the via-ball bound, the stages.

    **Raises:** :class:`~voldist_jax.SurfaceError` if a boundary is not one closed genus-0 manifold;
    :class:`~voldist_jax.MapError` if a ball map is not injective.
    """
    opt = options or BetweenOptions()
    oopt = optimize or PARAMETRIZE_OPTIMIZE
    log = progress if progress is not None else logger.info
    t0, st = time.perf_counter(), Stages()
    balls = []
    for name, m in (("ball_a", mesh_a), ("ball_b", mesh_b)):
        if isinstance(m, BallMap):
            st.record[name] = {"seconds": 0.0, "cached": True}
            balls.append(m)
            continue
        with st.time(name) as entry:
            log(f"{name[-1].upper()} ({m.name}, {m.n_tets} tets) onto the ball")
            balls.append(ball_map_of(m, parametrize_options, optimize, progress=log))
            entry["cached"] = False
    ball_a, ball_b = balls
    for b in balls:
        if not b.injective:
            raise MapError(f"{b.mesh.name}: its ball map is not injective; no composed start can be built on it")
    target = _Target(ball_b)
    mesh = ball_a.mesh

    with st.time("align") as entry:
        cands = candidate_rotations(ball_a.mesh, ball_b.mesh) if opt.align == "auto" else [("identity", np.eye(3))]
        inv_edges = np.linalg.inv(np.swapaxes(mesh.points[mesh.tets][:, 1:] - mesh.points[mesh.tets][:, :1], 1, 2))
        pick = np.max if opt.target == "max" else np.mean  # the candidates' score: the target's criterion
        scores: dict[str, float] = {}
        best: tuple | None = None
        for name, r in cands:
            y, u = _composed(ball_a, target, r)
            trials = [(name, r, y, u)]
            fit = _affine_candidate(mesh, target, y) if opt.affine_candidates and opt.align == "auto" else None
            if fit is not None:
                trials.append((f"{name}, affine fit", fit[2], fit[0], fit[1]))
            for cname, cr, cy, cu in trials:
                scores[cname] = float(pick(_tet_log_k(inv_edges, mesh.tets, cy)))
                if best is None or scores[cname] < best[0]:
                    best = (scores[cname], cname, cr, cy, cu)
        assert best is not None
        _, align_name, rot, y0, u_bnd = best
        entry.update(candidates=len(scores), chosen=align_name, score=best[0])
    log(f"alignment: {align_name} (score {scores[align_name]:.4g} of {len(scores)} candidates)")
    summary_start = measure(mesh, y0).summary
    log(
        f"composed start: {summary_start['n_inverted']} of {mesh.n_tets} tets inverted, "
        f"K̄ {summary_start['K_mean']:.4g}, max K {summary_start['K_max']:.4g}"
    )

    held_opt = dataclasses.replace(oopt, boundary="fixed", split_boundary_tets=False)
    mesh, y, y0 = _untangle_held(mesh, y0, held_opt, st, log)
    if opt.held_steps:
        res = optimize_map(mesh, y, dataclasses.replace(held_opt, max_steps=opt.held_steps, untangle_steps=0),
                           progress=log)  # fmt: skip
        st.result("optimize_held", res)
        if res.n_inverted_after == 0:
            y = np.asarray(res.points)
    summary_held = measure(mesh, y).summary
    log(f"held boundary: K̄ {summary_held['K_mean']:.4g}, max K {summary_held['K_max']:.4g}")

    y_untangled, u_untangled = y, u_bnd
    if opt.slide_rounds and summary_held["n_inverted"] == 0:
        with st.time("slide") as entry:
            y, u_bnd, info = _slide(mesh, y, u_bnd, target, opt, oopt, log)
            entry.update(info)
    summary_mean = measure(mesh, y).summary
    if opt.target == "max" and summary_mean["n_inverted"] == 0:
        # every map here is injective with A's boundary on B's: the estimate is the least max K among the
        # untangled start, the mean-optimal map and the p-norm stages' maps, and they start from the lower
        found = [(summary_mean["K_max"], "mean-optimal", y, u_bnd)]
        k0 = measure(mesh, y_untangled).summary
        if k0["n_inverted"] == 0:
            found.append((k0["K_max"], "start", y_untangled, u_untangled))
        y, u_bnd = min(found, key=lambda f: f[0])[2:]
        p = 4
        while p <= opt.max_p:
            with st.time(f"slide_p{p}") as entry:
                y, u_bnd, info = _slide(mesh, y, u_bnd, target, opt, oopt, log, p=p)
                entry.update(info)
            sp = measure(mesh, y).summary
            if sp["n_inverted"] == 0:
                found.append((sp["K_max"], f"p = {p}", y, u_bnd))
            p *= 2
        k_best, which, y, u_bnd = min(found, key=lambda f: f[0])
        st.record["max_target"] = {"seconds": 0.0, "chosen": which, "K_max": float(k_best)}
        log(f"target max: the least max K is the {which} map's, {k_best:.4g}")

    with st.time("verdict"):
        summary = measure(mesh, y).summary
        sph = np.zeros_like(y)
        sph[mesh.boundary_vertices] = u_bnd
        fold = folded_boundary(mesh, sph, np.zeros(3))
        n_inv = int(summary["n_inverted"])
        injective = n_inv == 0 and fold == 0
    ka, kb = float(ball_a.summary["K_max"]), float(ball_b.summary["K_max"])
    log(
        f"{'injective' if injective else 'NOT injective'}: K̄ {summary['K_mean']:.4g}, max K {summary['K_max']:.4g}, "
        f"C̄ {summary['C_mean']:.4g}, max C {summary['C_max']:.4g} (via-ball bound of K: {ka * kb:.4g})"
    )
    return BetweenResult(
        mesh=mesh, points=y, start_points=y0, injective=injective, n_inverted=n_inv, folded_boundary=fold,
        rotation=rot, alignment=align_name, alignment_scores=scores, summary=summary, summary_start=summary_start,
        summary_held=summary_held, summary_mean=summary_mean,
        via_ball={"K_A_B3": ka, "K_B_B3": kb, "bound": ka * kb}, stages=st.record,
        seconds=time.perf_counter() - t0,
    )  # fmt: skip


def _untangle_held(mesh: TetMesh, y0, held_opt: OptimizeOptions, st: Stages, log, tries: int = 3):
    """Untangle with A's boundary held; where that stalls split the interior edges of the tets left inverted
    and try again (at most ``tries`` times). Returns (mesh, map, composed start on that mesh)."""
    y, init = np.asarray(y0), np.asarray(y0)
    with st.time("untangle_held") as entry:
        for k in range(tries + 1):
            unt = untangle_map(mesh, y, held_opt, progress=log)
            mesh, y = unt.mesh, np.asarray(unt.points)
            bad: Any = np.flatnonzero(np.asarray(measure(mesh, y).fields["inverted_t"])) if unt.n_inverted_after else []
            if len(bad) == 0 or k == tries:
                break
            mesh, ry, n_new = refine_around(mesh, np.hstack([y, init]), np.asarray(bad))
            log(f"{len(bad)} tets still inverted: split their {n_new} interior edges and untangle again")
            y, init = ry[:, :3], ry[:, 3:]
        entry.update(tries=k + 1, n_inverted=int(unt.n_inverted_after), tets=mesh.n_tets)
    return mesh, y, init


@eqx.filter_jit
def _value_and_grad(fn: Objective, y, args):
    return jax.value_and_grad(lambda yy: points_energy(fn.energy, fn.level, yy, args, fn.sigma_method))(y)


@eqx.filter_jit
def _pnorm_value_and_grad(y, rest, p, scale):
    """(E, ∂E/∂y) of E = ‖K‖_p over tets + ‖K‖_p over Eq. 15 vertices (volume-weighted means of K^p, then the
    p-th root, in logs so K^p cannot overflow); +inf if a tet is inverted."""

    def energy(yy):
        yy = yy / scale
        total, bad = jnp.zeros(()), jnp.zeros((), bool)
        for jac, w in (
            (mapped_jacobians(rest, yy), rest.volumes),
            (vertex_jacobians_from_points(rest, yy, "volume"), rest.cell_volumes),
        ):
            sig, det = singular_values(jac), determinant(jac)
            ok, s, d = safe_inputs(sig, det)
            logk = jnp.log(jnp.maximum(*qc_terms(s, d)))
            lse = jax.scipy.special.logsumexp(p * logk, b=w / jnp.sum(w))
            total = total + jnp.exp(lse / p)
            bad = bad | jnp.any(~ok)
        inv = jnp.any(
            is_inverted(
                jax.lax.stop_gradient(singular_values(mapped_jacobians(rest, yy))),
                determinant(mapped_jacobians(rest, yy)),
            )
        )
        return jnp.where(bad | inv, jnp.inf, total)

    return jax.value_and_grad(energy)(y)


def _slide(mesh: TetMesh, y, u_bnd, target: _Target, opt: BetweenOptions, oopt: OptimizeOptions, log, p=None):
    """L-BFGS on the interior vertices and the tangent moves of the boundary ones (B's surface), each trial
    point put back on B's surface through g2's sphere coordinates (the affine chart of each vertex's B
    triangle at the round's start, so an unmoved point goes back to itself exactly); the optimizer's energy,
    or with ``p`` the p-norm of K. Returns (map, sphere directions, stats)."""
    rest = rest_geometry(mesh)
    y = np.asarray(y, np.float64)
    scale = mean_scale(rest, jnp.asarray(y))
    args = make_args(rest, None, oopt.lam, oopt.delta, scale)
    fn = Objective(oopt.energy, oopt.level, oopt.sigma_method)
    tets = jnp.asarray(mesh.tets)
    bnd = mesh.boundary_vertices
    free = np.setdiff1d(np.arange(mesh.n_vertices), bnd)
    nf = free.size

    def evaluate(yy):
        if p is None:
            e, g = _value_and_grad(fn, jnp.asarray(yy), args)
        else:
            e, g = _pnorm_value_and_grad(jnp.asarray(yy), rest, jnp.asarray(float(p)), scale)
        return float(e), np.asarray(g)

    def put_back(pb, fid):
        u = target.sphere_coords_on_faces(pb, fid)
        p, fid = target.on_surface(u)
        return p, fid, u / np.linalg.norm(u, axis=1, keepdims=True)

    e, g = evaluate(y)
    e_start, steps, rounds = e, 0, 0
    _, fid = target.on_surface(u_bnd)  # the boundary vertices' triangles of B
    for rounds in range(1, opt.slide_rounds + 1):
        n = target.normals(fid)
        t1 = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
        frames = np.stack([t1, np.cross(n, t1)], axis=2)  # (nb, 3, 2)
        yb0, e_round, fid0 = y[bnd].copy(), e, fid.copy()
        zt = np.zeros((bnd.size, 2))

        def grad_z(gy, frames=frames):
            return np.concatenate([gy[free].ravel(), np.einsum("kij,ki->kj", frames, gy[bnd]).ravel()])

        gz = grad_z(g)
        mem: list[tuple[np.ndarray, np.ndarray]] = []
        for _ in range(opt.slide_steps):
            d = -_lbfgs_direction(gz, mem)
            dy = np.zeros_like(y)
            dy[free] = d[: 3 * nf].reshape(-1, 3)
            dy[bnd] = np.einsum("kij,kj->ki", frames, d[3 * nf :].reshape(-1, 2))
            tmax = float(max_feasible_step(tets, jnp.asarray(y), jnp.asarray(dy)))
            if not mem:  # steepest descent: the first trial moves a vertex by a tenth of a mean edge
                alpha = min(1.0, 0.1 * _mean_edge(mesh, y) / max(np.abs(dy).max(), 1e-300))
            else:
                alpha = 1.0
            alpha = min(alpha, 0.9 * tmax)
            slope = float(gz @ d)
            accepted = False
            for _ in range(30):
                yt = y + alpha * dy
                yt[bnd], fid_t, u_t = put_back(
                    yb0 + np.einsum("kij,kj->ki", frames, zt + alpha * d[3 * nf :].reshape(-1, 2)), fid0
                )
                et, gt = evaluate(yt)
                if np.isfinite(et) and et <= e + 1e-4 * alpha * slope:
                    accepted = True
                    break
                alpha *= 0.5
            steps += 1
            if not accepted:
                break
            zt = zt + alpha * d[3 * nf :].reshape(-1, 2)
            gzt = grad_z(gt)
            s_vec, y_vec = alpha * d, gzt - gz
            if s_vec @ y_vec > 1e-12 * np.linalg.norm(s_vec) * np.linalg.norm(y_vec):
                mem = (mem + [(s_vec, y_vec)])[-8:]
            y, e, g, gz, fid, u_bnd = yt, et, gt, gzt, fid_t, u_t
        log(f"sliding round {rounds}{f' (p = {p})' if p else ''}: energy {e_round:.6g} → {e:.6g}")
        if e_round - e <= opt.slide_rtol * abs(e_round):
            break
    return y, u_bnd, {"rounds": rounds, "steps": steps, "energy": [e_start, e]}


def _lbfgs_direction(g: np.ndarray, mem: list) -> np.ndarray:
    """The L-BFGS two-loop recursion: H·g from the stored (s, y) pairs."""
    q = g.copy()
    alphas = []
    for s, yv in reversed(mem):
        a = (s @ q) / (yv @ s)
        alphas.append(a)
        q -= a * yv
    if mem:
        s, yv = mem[-1]
        q *= (s @ yv) / (yv @ yv)
    for (s, yv), a in zip(mem, reversed(alphas), strict=True):
        b = (yv @ q) / (yv @ s)
        q += (a - b) * s
    return q


def _mean_edge(mesh: TetMesh, y) -> float:
    p = y[mesh.tets]
    return float(np.mean(np.linalg.norm(p[:, 1:] - p[:, :1], axis=-1)))
