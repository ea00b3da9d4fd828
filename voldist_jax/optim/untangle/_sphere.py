"""The sphere of a ball map, and untangling the boundary on it before the volume.

A radial map (Eq. 24) of a domain that is not star-shaped folds its boundary image: some rays
cross the surface more than once, so boundary triangles land on the sphere flipped, and
boundary vertices whose ray crosses the surface again further out land inside the ball. No
interior move can unfold a folded boundary, so with ``boundary='sphere'`` the optimizer first
repairs it here.

Every boundary vertex is projected onto the sphere and the boundary triangulation is untangled
there. A boundary triangle (a, b, c) with outward orientation is unfolded on the sphere exactly
when its *cone tet* (center, a, b, c) has positive volume, and a tet whose four vertices are
all on the boundary is positive only if the boundary places them so. Both kinds of element go
into the regularized barrier energy of Garanzha et al. 2021 (:func:`untangle_energy`), with the
boundary vertices as the variables, normalized onto the sphere.

The reference shape of each cone tet is its source triangle, scaled so that the surface has
the sphere's area, with its apex at the sphere's radius along the inward normal. The energy
therefore prefers spherical triangles shaped like the source triangles.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._errors import MapError
from ...core import RestGeometry, TetMesh, barycentric_gradients, in_float64, least_squares_sphere, signed_volumes
from ._untangle import untangle


@dataclasses.dataclass
class SphereRepair:
    """What :func:`untangle_boundary_on_sphere` did.

    **Fields:**

    - `points`: the map with every boundary vertex on the sphere, shape `(n, 3)`, float64.
    - `n_off_sphere`: boundary vertices the start map left off the sphere (projected onto it).
    - `n_folded_before`, `n_folded_after`: boundary triangles flipped on the sphere, after the projection
      and after the untangling.
    - `n_boundary_tets_inverted_before`, `n_boundary_tets_inverted_after`: inverted tets with all four
      vertices on the boundary, before and after.
    - `iterations`: the Garanzha ε rounds run (0: nothing to repair).

    ``ok``: nothing is folded or inverted after.
    """

    points: np.ndarray
    n_off_sphere: int
    n_folded_before: int
    n_folded_after: int
    n_boundary_tets_inverted_before: int
    n_boundary_tets_inverted_after: int
    iterations: int

    def as_dict(self) -> dict:
        """The counts (everything but ``points``), for JSON reports."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "points"}

    @property
    def ok(self) -> bool:
        """No boundary triangle folded and no all-boundary tet inverted after the repair."""
        return self.n_folded_after == 0 and self.n_boundary_tets_inverted_after == 0

    def __str__(self) -> str:
        return (
            f"boundary on the sphere: {self.n_off_sphere} vertices projected onto it; folded triangles "
            f"{self.n_folded_before} → {self.n_folded_after}; inverted all-boundary tets "
            f"{self.n_boundary_tets_inverted_before} → {self.n_boundary_tets_inverted_after} "
            f"({self.iterations} rounds)"
        )


class UnitSphereParam(eqx.Module):
    """Variables → points: the center (row 0), then the boundary directions normalized onto the unit sphere.

    No fields. **Call:** `param({"boundary": v})` with `v` shape `(b, 3)`, float, nonzero rows; returns
    shape `(b + 1, 3)`: the origin, then `v / |v|` row by row.
    """

    @eqx.filter_jit  # one program when called outside jit, as MapParam
    def __call__(self, x):
        v = x["boundary"]
        return jnp.concatenate([jnp.zeros((1, 3), v.dtype), v / jnp.linalg.norm(v, axis=1, keepdims=True)])


def fit_boundary_sphere(yb: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
    """The sphere a ball map put most boundary points ``yb`` on: (center, radius, on-sphere mask, tolerance).

    A least-squares fit, refitted to the points within a shrinking relative tolerance of it (a
    radial map of a domain that is not star-shaped leaves some boundary vertices inside the
    ball). ``tolerance`` is the last one that kept at least half of the points (inf if none did).

    **Arguments:**

    - `yb`: the boundary image points, shape `(b, 3)`, float.

    **Returns:** `(center, radius, on, tolerance)`: shape `(3,)` float64, a float, a bool mask `(b,)` of
    the points on the sphere to `tolerance · radius`, and that tolerance (a float, `inf` if no refit kept
    half of the points).
    """
    on = np.ones(len(yb), bool)
    c, r = least_squares_sphere(yb)
    reached = np.inf
    for tol in (1e-1, 1e-2, 1e-3, 1e-5, 1e-7):
        near = np.abs(np.linalg.norm(yb - c, axis=1) - r) <= tol * r
        if near.sum() < max(4, len(yb) // 2):
            break
        on, reached = near, tol
        c, r = least_squares_sphere(yb[on])
    return c, r, on, reached


def cone_volumes(u: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """6 × signed volume of the cone tets (0, a, b, c) over outward triangles of points ``u`` around 0.

    Positive where the triangle faces away from the center (unfolded on a sphere around 0).

    **Arguments:**

    - `u`: points around the origin, shape `(n, 3)`, float.
    - `faces`: outward triangles, shape `(f, 3)`, int.

    **Returns:** det[a, b, c] per triangle, shape `(f,)`, float64.

    >>> u = np.eye(3); float(cone_volumes(u, np.array([[0, 1, 2]]))[0])   # e1·(e2 × e3)
    1.0
    """
    a, b, c = (u[faces[:, i]] for i in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c))


def _cone_rest(points: np.ndarray, faces: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference cone tets: the source triangle scaled to the sphere's total area, apex at depth ``radius``."""
    p = points[faces]  # (f, 3, 3)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    s = np.sqrt(4.0 * np.pi * radius**2 / area.sum())
    base = s * (p - p.mean(1, keepdims=True))
    apex = -radius * n / (2.0 * area[:, None])  # inward normal, from the base centroid at 0
    xt = np.concatenate([apex[:, None], base], axis=1)  # corners (apex, a, b, c)
    vol = np.abs(signed_volumes(xt.reshape(-1, 3), np.arange(4 * len(faces)).reshape(-1, 4)))
    return xt, vol


@in_float64  # the boundary must land on the sphere to round-off
def untangle_boundary_on_sphere(
    mesh: TetMesh, y: np.ndarray, center, radius: float, max_outer: int = 80, inner_steps: int = 300, log=None
) -> SphereRepair:
    """Project every boundary vertex of the map ``y`` onto the sphere and unfold the boundary there.

    Returns a :class:`SphereRepair` whose ``points`` equal ``y`` on interior vertices. If the
    boundary was already unfolded (no projection needed, no flipped triangle, no inverted
    all-boundary tet), ``points`` is ``y`` unchanged.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.TetMesh` (`n` vertices).
    - `y`: image points, shape `(n, 3)`, float.
    - `center`: the sphere's center, shape `(3,)`, float; `radius`: its radius.
    - `max_outer`, `inner_steps`: the Garanzha ε rounds, and L-BFGS steps per round, at most.
    - `log`: a callable receiving each progress line, or None.

    **Returns:** the :class:`SphereRepair`. **Raises:** :class:`~voldist_jax.MapError` if a boundary vertex
    maps to the center.

    >>> import voldist_jax as vj
    >>> m = vj.cube_mesh(2); y = vj.cube_ball_map(m.points)
    >>> rep = untangle_boundary_on_sphere(m, y, np.zeros(3), 1.0)
    >>> rep.ok, rep.n_folded_before, bool(np.all(rep.points == y))
    (True, 0, True)
    """
    log = log or (lambda s: None)
    center = np.asarray(center, dtype=np.float64)
    y = np.array(y, dtype=np.float64)
    bnd = mesh.boundary_vertices
    local = np.full(mesh.n_vertices, -1)
    local[bnd] = np.arange(bnd.size) + 1  # 0 is the center
    faces = local[mesh.boundary_faces]
    allb = mesh.all_boundary_tets
    d = y[bnd] - center
    rad = np.linalg.norm(d, axis=1)
    if np.any(rad == 0):
        raise MapError(
            f"{int(np.sum(rad == 0))} boundary vertices map to the sphere's center (first: "
            f"{bnd[rad == 0][:5].tolist()}): they have no direction to project along"
        )
    off = int(np.sum(np.abs(rad - radius) > 1e-7 * radius))
    u = np.vstack([np.zeros(3), d / rad[:, None]])  # unit sphere around 0
    inv_allb = lambda u: int(np.sum(signed_volumes(u, local[mesh.tets[allb]]) <= 0)) if allb.size else 0
    fold0, inv0 = int(np.sum(cone_volumes(u, faces) <= 0)), inv_allb(u)
    if off == 0 and fold0 == 0 and inv0 == 0:
        return SphereRepair(y, 0, 0, 0, 0, 0, 0)
    log(
        f"boundary image: {off} of {bnd.size} vertices off the sphere, {fold0} of {len(faces)} triangles folded, "
        f"{inv0} of {allb.size} all-boundary tets inverted: untangling it on the sphere"
    )
    # elements: cone tets over the boundary triangles, and the all-boundary tets (source shape,
    # scaled to the ball's size); reference volumes as weights
    s = (4.0 * np.pi / 3.0 / mesh.volumes.sum()) ** (1.0 / 3.0)
    extra = (local[mesh.tets[allb]], s * mesh.points[mesh.tets[allb]], s**3 * mesh.volumes[allb])
    u, it = _untangle_cones(mesh.points, mesh.boundary_faces, faces, u, extra, max_outer, inner_steps, log)
    out = y.copy()
    out[bnd] = center + radius * u[1:]
    rep = SphereRepair(out, off, fold0, int(np.sum(cone_volumes(u, faces) <= 0)), inv0, inv_allb(u), it)
    log(str(rep))
    return rep


def report_folded_boundary(mesh: TetMesh, y, log) -> int:
    """Say when a start that looks like a ball map has boundary triangles facing its sphere's center.

    If every boundary vertex is on the sphere, such a triangle is folded: the boundary image then
    covers part of the sphere more than once, and no injective map has this boundary. If some
    boundary vertices are inside the ball, it only shows that the boundary image is not a star
    about the center (as a radial map of a domain that is not star-shaped leaves it).

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.TetMesh` (`n` vertices).
    - `y`: the start map's image points, shape `(n, 3)`, float.
    - `log`: a callable receiving the line (nothing is logged when no triangle faces the center).

    **Returns:** the number of boundary triangles facing the center (int; 0 where the boundary image is
    not on one sphere to 10⁻³).
    """
    bnd = mesh.boundary_vertices
    c, r, on, tol = fit_boundary_sphere(y[bnd])
    if not tol <= 1e-3:
        return 0  # not a ball map's boundary
    n = int(np.sum(cone_volumes(y - c, mesh.boundary_faces) <= 0))
    off = int(np.sum(np.abs(np.linalg.norm(y[bnd] - c, axis=1) - r) > 1e-5 * r))
    if n and off == 0:
        log(
            f"the start map folds its boundary on its sphere: {n} of {len(mesh.boundary_faces)} boundary triangles "
            "face its center, so no injective map has this boundary (boundary='sphere' unfolds it)"
        )
    elif n:
        log(
            f"the start map's boundary image is not a star about its sphere's center: {off} boundary vertices lie "
            f"inside the ball and {n} boundary triangles face the center (boundary='sphere' projects and unfolds "
            "them)"
        )
    return n


def _untangle_cones(points, faces_src, faces, u, extra, max_outer, inner_steps, log):
    """Garanzha untangling of cone tets (center = row 0 of ``u``, then the triangles ``faces``) and of the
    ``extra`` tets (local tets, reference corners, reference volumes), with the vertices on the unit sphere.

    Returns (points on the unit sphere with the center as row 0, outer rounds).
    """
    xt_cone, vol_cone = _cone_rest(points, faces_src, 1.0)
    tets = np.c_[np.zeros(len(faces), int), faces]
    xt, vol = xt_cone, vol_cone
    if extra is not None:
        tets = np.concatenate([tets, extra[0]])
        xt = np.concatenate([xt_cone, extra[1].reshape(-1, 4, 3)])
        vol = np.concatenate([vol_cone, extra[2]])
    rest = _reference_geometry(tets, xt, vol, len(u))
    param = UnitSphereParam()
    x, _, it = untangle(
        rest,
        param,
        {"boundary": jnp.asarray(u[1:])},
        1.0,
        max_outer=max_outer,
        inner_steps=inner_steps,
        log=lambda m: log("sphere " + m),
    )
    return np.asarray(param(x)), it


@in_float64
def unfold_surface_on_sphere(vertices, faces, u, max_outer: int = 40, inner_steps: int = 300, log=None):
    """Unfold a sphere image ``u`` of a closed triangle surface (``vertices``, outward ``faces``).

    The Garanzha et al. 2021 barrier over the cone tets (0, a, b, c), whose reference shapes are the
    source triangles scaled to the sphere's area with the apex at depth 1, so the energy also evens out
    the area. The variables are the vertices, normalized onto the unit sphere.

    **Arguments:**

    - `vertices`: the source surface's vertices, shape `(n, 3)`, float.
    - `faces`: its outward triangles, shape `(f, 3)`, int.
    - `u`: the sphere image, shape `(n, 3)`, float, on the unit sphere.
    - `max_outer`, `inner_steps`: the Garanzha ε rounds, and L-BFGS steps per round, at most.
    - `log`: a callable receiving each progress line, or None.

    **Returns:** `(u, rounds)`: shape `(n, 3)`, float64, on the unit sphere, and the ε rounds run.
    """
    log = log or (lambda s: None)
    f = np.asarray(faces, np.int64)
    u0 = np.vstack([np.zeros(3), np.asarray(u, np.float64)])
    out, it = _untangle_cones(np.asarray(vertices, np.float64), f, f + 1, u0, None, max_outer, inner_steps, log)
    return out[1:], it


def cone_rest_geometry(
    vertices: np.ndarray, faces: np.ndarray, n_pad: int | None = None, f_pad: int | None = None
) -> RestGeometry:
    """The cone tets (center = vertex 0, then triangle ``faces`` + 1) with the reference shapes of
    :func:`_cone_rest` (source triangle scaled to the unit sphere's area, apex at depth 1).

    With ``n_pad`` / ``f_pad`` (a size bucket, :func:`~voldist_jax.core.bucket_size`): padded to that many
    vertices and tets, the padding tets copies of the first cone tet with volume 0 (they weigh nothing and
    bound no step the first does not), the padding vertices in no tet.

    **Arguments:**

    - `vertices`: the source surface's vertices, shape `(n, 3)`, float.
    - `faces`: its outward triangles, shape `(f, 3)`, int.
    - `n_pad`, `f_pad`: the padded vertex count (≥ the real one, `max(faces) + 2`) and tet count (≥ `f`), or
      None: no padding.

    **Returns:** a :class:`~voldist_jax.core.RestGeometry` of `f` (`f_pad`) tets over `n + 1` (`n_pad`)
    vertices (float64; no vertex weights: only the per-tet energy applies).
    """
    xt, vol = _cone_rest(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), 1.0)
    tets = np.c_[np.zeros(len(faces), int), np.asarray(faces) + 1]
    nv = int(np.max(faces)) + 2
    if f_pad is not None and f_pad > len(faces):
        k = f_pad - len(faces)
        tets = np.concatenate([tets, np.repeat(tets[:1], k, axis=0)])
        xt = np.concatenate([xt, np.repeat(xt[:1], k, axis=0)])
        vol = np.concatenate([vol, np.zeros(k)])
    return _reference_geometry(tets, xt, vol, max(nv, n_pad or 0))


def _reference_geometry(tets, xt, vol, nv: int) -> RestGeometry:
    """A RestGeometry of ``tets`` whose reference corners are ``xt`` (t, 4, 3) with volumes ``vol``
    (tets that share no rest mesh: cone tets); no vertex weights (the per-tet energy needs none)."""
    # transfers, not jnp: called eagerly, every jnp op was a program of its own (13 compiles with the
    # gradients, each paid again per process), and jnp.asarray of a NumPy array compiles one too (a
    # "stage" program per shape and dtype); jax.device_put compiles nothing
    put = jax.device_put
    return RestGeometry(
        tets=put(tets.astype(np.int32)),
        grads=barycentric_gradients(put(np.asarray(xt, np.float64))),
        volumes=put(np.asarray(vol, np.float64)),
        w_volume=put(np.zeros(tets.shape)),
        w_uniform=put(np.zeros(tets.shape)),
        cell_volumes=put(np.zeros(nv)),
        is_boundary=put(np.zeros(nv, bool)),
        n_vertices=nv,
    )
