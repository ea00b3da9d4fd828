"""Maps of a tet mesh's vertices (Sections 2.2–2.3): radial stretchings onto a ball and a
cylinder, the cube's closed-form stretchings, and affine and Möbius maps with known dilatations.

Each map returns the image points ``(n, 3)`` of the mesh's vertices (same tets); the radial maps
can also return a :class:`RadialMapReport`. The radial maps find the boundary radius ζ by ray
casting against the mesh's own boundary surface with trimesh (embree when available, batched),
refine every hit in float64 and fall back to trimesh's exact triangle intersector for rays that
embree's float32 arithmetic misses (rays through surface edges and vertices).

NumPy in, NumPy out: these maps produce starting points; they are not on the autodiff path.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._errors import MapError, first_indices
from ._mesh import TetMesh, signed_volumes

_AXES = {"x": 0, "y": 1, "z": 2}


# ============================================================================ report
@dataclasses.dataclass
class RadialMapReport:
    """What ray casting found for a radial map (one ray per vertex, from the centre / axis).

    ``n_multi_hit``: rays that cross the boundary more than once (the domain is not star-shaped
    there; ζ is the furthest crossing, so those vertices' images may fold). ``n_missed``: rays
    for which no boundary crossing at or beyond the vertex was found even by the exact
    intersector (the vertex is then sent to the sphere/cylinder along its ray). ``n_recast``:
    rays embree missed that the exact float64 intersector re-cast. ``n_inverted``: tets whose
    image has signed volume ≤ 0. ``n_center``: vertices at the centre (or on the axis), sent to it.
    """

    kind: str
    n_rays: int
    n_multi_hit: int
    n_missed: int
    n_recast: int
    n_inverted: int
    n_center: int
    n_tets: int
    center: tuple
    radius: float
    a: float
    engine: str
    first_multi_hit: list = dataclasses.field(default_factory=list)
    first_missed: list = dataclasses.field(default_factory=list)
    first_inverted: list = dataclasses.field(default_factory=list)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def lines(self) -> list[str]:
        c = ", ".join(f"{v:.6g}" for v in self.center)
        return [
            f"{self.kind} map: a={self.a:g}, radius={self.radius:g}, centre ({c}), ray engine {self.engine}",
            f"  rays (one per vertex): {self.n_rays}; at the centre/axis: {self.n_center}",
            f"  multi-hit directions (not star-shaped): {self.n_multi_hit}"
            + (f", first vertices {self.first_multi_hit}" if self.n_multi_hit else ""),
            f"  rays missed: {self.n_missed} (re-cast in float64: {self.n_recast})"
            + (f", first vertices {self.first_missed}" if self.n_missed else ""),
            f"  inverted tets: {self.n_inverted} of {self.n_tets}"
            + (f", first {self.first_inverted}" if self.n_inverted else ""),
        ]

    def __str__(self) -> str:
        return "\n".join(self.lines())


# ============================================================================ helpers
def _points_of(x) -> np.ndarray:
    p = x.points if isinstance(x, TetMesh) else np.asarray(x, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise MapError(f"points must have shape (n, 3), got {p.shape}")
    if not np.isfinite(p).all():
        bad = ~np.isfinite(p).all(axis=1)
        raise MapError(f"{int(bad.sum())} points are NaN/inf, first {first_indices(bad)}")
    return p


def _vector3(value, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64).ravel()
    if v.shape != (3,) or not np.isfinite(v).all():
        raise MapError(f"{what} must be 3 finite numbers, got {value!r}")
    return v


def resolve_center(mesh: TetMesh, center="origin") -> np.ndarray:
    """The centre of a radial map: ``'origin'``, ``'bbox'`` (bounding-box centre), ``'centroid'``
    (the solid's centroid: volume-weighted tet centroids), or 3 numbers."""
    if isinstance(center, str):
        if center == "origin":
            return np.zeros(3)
        if center == "bbox":
            return (mesh.points.min(axis=0) + mesh.points.max(axis=0)) / 2.0
        if center == "centroid":
            tc = mesh.points[mesh.tets].mean(axis=1)
            return (tc * mesh.volumes[:, None]).sum(axis=0) / mesh.volumes.sum()
        raise MapError(f"center must be 'origin', 'bbox', 'centroid' or 3 numbers, got {center!r}")
    return _vector3(center, "center")


def _check_a_radius(a, radius):
    if not (np.isfinite(a) and a > 0):
        raise MapError(f"a must be > 0 (Eq. 23–24), got {a!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise MapError(f"radius must be > 0, got {radius!r}")


class ExactIntersector:
    """Brute-force float64 ray–triangle intersection (Möller–Trumbore), edges and vertices included.

    Same ``intersects_id`` call as trimesh's intersectors (without needing ``rtree``). Every ray
    is tested against every triangle in chunks, so use it for a few rays (embree's misses) or
    small surfaces. Barycentric coordinates down to ``-1e-9`` count as inside, so a ray through
    an edge or a vertex hits all the triangles there (the caller de-duplicates).
    """

    def __init__(self, surface, chunk: int = 4_000_000):
        self.tris = np.asarray(surface.triangles, dtype=np.float64)
        self.chunk = chunk

    def intersects_id(self, ray_origins, ray_directions, multiple_hits=True, return_locations=False):
        o = np.asarray(ray_origins, dtype=np.float64)
        d = np.asarray(ray_directions, dtype=np.float64)
        v0, e1, e2 = self.tris[:, 0], self.tris[:, 1] - self.tris[:, 0], self.tris[:, 2] - self.tris[:, 0]
        rows = max(1, self.chunk // max(1, len(self.tris)))
        out_tri, out_ray = [], []
        for s in range(0, len(o), rows):
            oo, dd = o[s : s + rows, None, :], d[s : s + rows, None, :]
            p = np.cross(dd, e2[None])
            det = np.einsum("rtk,tk->rt", p, e1)
            ok = np.abs(det) > 1e-14 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
            inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
            tv = oo - v0[None]
            u = np.einsum("rtk,rtk->rt", tv, p) * inv
            q = np.cross(tv, e1[None])
            v = np.einsum("rtk,rtk->rt", q, np.broadcast_to(dd, q.shape)) * inv
            t = np.einsum("rtk,tk->rt", q, e2) * inv
            eps = 1e-9
            hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 0)
            r, tr = np.nonzero(hit)
            out_ray.append(r + s)
            out_tri.append(tr)
        tri = np.concatenate(out_tri) if out_tri else np.zeros(0, np.int64)
        ray = np.concatenate(out_ray) if out_ray else np.zeros(0, np.int64)
        return tri, ray


def _intersectors(surface, engine: str):
    """(primary, exact, name): embree when available (``engine='auto'|'embree'``), else the exact one."""
    import trimesh

    exact = ExactIntersector(surface)
    if engine not in ("auto", "embree", "triangle"):
        raise MapError(f"engine must be 'auto', 'embree' or 'triangle', got {engine!r}")
    if engine != "triangle" and trimesh.ray.has_embree:
        from trimesh.ray.ray_pyembree import RayMeshIntersector as Embree

        return Embree(surface), exact, "embree (+ float64 refinement)"
    if engine == "embree":
        raise MapError("engine='embree' asked for, but embreex is not installed")
    return exact, exact, "triangle (float64)"


def _cast(intersector, tris, normals, origins, dirs, tol_dup):
    """All boundary crossings along each ray, refined in float64, de-duplicated.

    Every hit is re-intersected with its triangle's plane in float64 (embree reports float32
    hits). Hits nearly parallel to their triangle are dropped; hits closer than ``tol_dup`` along
    one ray (the same crossing reported by two triangles at an edge) count once.
    Returns ``(t_far, crossings)`` per ray (``t_far = -inf`` where nothing was hit).
    """
    n = len(origins)
    t_far = np.full(n, -np.inf)
    crossings = np.zeros(n, np.int64)
    if n == 0:
        return t_far, crossings
    tri, ray = intersector.intersects_id(origins, dirs, multiple_hits=True, return_locations=False)
    tri, ray = np.asarray(tri, np.int64), np.asarray(ray, np.int64)
    nrm = normals[tri]
    denom = np.einsum("ij,ij->i", nrm, dirs[ray])
    ok = np.abs(denom) > 1e-9
    num = np.einsum("ij,ij->i", nrm[ok], tris[tri[ok], 0] - origins[ray[ok]])
    t, ray = num / denom[ok], ray[ok]
    ahead = t > tol_dup
    t, ray = t[ahead], ray[ahead]
    order = np.lexsort((t, ray))
    t, ray = t[order], ray[order]
    new = np.ones(len(t), bool)
    new[1:] = (ray[1:] != ray[:-1]) | (t[1:] - t[:-1] > tol_dup)
    crossings = np.bincount(ray[new], minlength=n)
    np.maximum.at(t_far, ray, t)
    return t_far, crossings


def _furthest_crossings(surface, origins, dirs, dist, on_boundary, engine, nudge=None):
    """ζ along each vertex ray: the furthest boundary crossing, never nearer than the vertex.

    ``dist`` is each vertex's distance from its ray origin. Rays whose furthest crossing lies
    before the vertex (impossible for a vertex in a closed surface or on it: the primary
    engine missed) are re-cast with the exact intersector; ``nudge`` (an ``(n, 3)`` offset) moves
    their origins first (rays along a planar cap of a cylinder-like domain). A boundary vertex
    lies on the surface, so its own distance is a crossing: ζ ≥ dist, and ζ = dist exactly when
    the furthest crossing found is the vertex itself (within embree's resolution).
    Returns ``(zeta, crossings, missed_mask, n_recast, engine_name)``.
    """
    primary, exact, name = _intersectors(surface, engine)
    tris = np.asarray(surface.triangles, dtype=np.float64)
    cr = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    norm = np.linalg.norm(cr, axis=1, keepdims=True)
    normals = np.divide(cr, norm, out=np.zeros_like(cr), where=norm > 0)
    scale = float(np.ptp(surface.vertices, axis=0).max())
    tol = 2e-6 * scale  # embree's multi-hit step is 1e-6·scale
    t_far, crossings = _cast(primary, tris, normals, origins, dirs, tol)
    suspect = t_far < dist - tol
    n_recast = int(suspect.sum())
    if n_recast and primary is not exact:
        idx = np.flatnonzero(suspect)
        t2, c2 = _cast(exact, tris, normals, origins[idx], dirs[idx], tol)
        t_far[idx], crossings[idx] = np.maximum(t_far[idx], t2), np.maximum(crossings[idx], c2)
    if nudge is not None:
        idx = np.flatnonzero(t_far < dist - tol)
        if idx.size:
            t2, c2 = _cast(exact, tris, normals, origins[idx] + nudge[idx], dirs[idx], tol)
            t_far[idx], crossings[idx] = np.maximum(t_far[idx], t2), np.maximum(crossings[idx], c2)
    missed = t_far < dist - tol
    snap = on_boundary & (t_far <= dist + tol)
    zeta = np.where(snap | missed, dist, t_far)
    return zeta, crossings, missed, n_recast, name


def boundary_radius(surface, directions, center=(0.0, 0.0, 0.0), *, engine: str = "auto"):
    """ζ(φ, θ) of Eq. 24 for given unit ``directions``: the furthest crossing of each ray from
    ``center`` with the closed ``surface`` (a :class:`trimesh.Trimesh`), and the number of crossings.

    Returns ``(zeta, crossings)``; ``zeta`` is NaN where the ray misses the surface. Hits are
    refined in float64 (see the module docstring), so a ray through a surface vertex gets that
    vertex's distance to rounding.
    """
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise MapError(f"directions must have shape (n, 3), got {d.shape}")
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    c = _vector3(center, "center")
    origins = np.broadcast_to(c, d.shape).copy()
    zeta, crossings, missed, _, _ = _furthest_crossings(
        surface, origins, d, np.zeros(len(d)), np.zeros(len(d), bool), engine
    )
    zeta = np.where(np.isfinite(zeta) & (crossings > 0), zeta, np.nan)
    return zeta, crossings


def _report(kind, mesh, y, crossings, missed, n_recast, n_center, center, radius, a, engine):
    inv = signed_volumes(y, mesh.tets) <= 0
    multi = crossings > 1
    return RadialMapReport(
        kind=kind, n_rays=mesh.n_vertices, n_multi_hit=int(multi.sum()), n_missed=int(missed.sum()),
        n_recast=n_recast, n_inverted=int(inv.sum()), n_center=int(n_center), n_tets=mesh.n_tets,
        center=tuple(float(v) for v in center), radius=float(radius), a=float(a), engine=engine,
        first_multi_hit=np.flatnonzero(multi)[:5].tolist(), first_missed=np.flatnonzero(missed)[:5].tolist(),
        first_inverted=np.flatnonzero(inv)[:5].tolist(),
    )  # fmt: skip


# ============================================================================ ball (Eq. 24)
def ball_map(mesh: TetMesh, a: float = 1.0, center="origin", radius: float = 1.0, *, return_report: bool = False,
             engine: str = "auto"):  # fmt: skip
    """Radial stretching of the mesh onto the ball of ``radius`` (Eq. 24).

    In spherical coordinates (r, φ, θ) about ``center`` (see :func:`resolve_center`),
    ``(r, φ, θ) ↦ (radius · (r / ‖ζ(φ, θ)‖)^a, φ, θ)``, where ζ(φ, θ) is the furthest
    intersection of the ray from the centre in direction (φ, θ) with the mesh's own boundary
    surface (:meth:`TetMesh.surface`). The image ball is centred at the origin (the paper's
    B³ and qc_tool's convention): ``y = radius · (r/ζ)^a · d`` for ``x = center + r d``.
    Directions are kept exactly; vertices at the centre go to the origin. For a star-shaped
    domain every boundary vertex lands on the sphere ‖y‖ = radius to rounding (≈1e-15).

    Returns the image points, or ``(points, RadialMapReport)`` with ``return_report=True``.
    """
    _check_a_radius(a, radius)
    c = resolve_center(mesh, center)
    rel = mesh.points - c
    dist = np.linalg.norm(rel, axis=1)
    scale = float(np.ptp(mesh.points, axis=0).max())
    at_center = dist <= 1e-12 * scale
    dirs = np.divide(rel, dist[:, None], out=np.zeros_like(rel), where=~at_center[:, None])
    dirs[at_center] = (1.0, 0.0, 0.0)  # any direction; the vertex maps to the centre
    origins = np.broadcast_to(c, rel.shape).copy()
    zeta, crossings, missed, n_recast, name = _furthest_crossings(
        mesh.surface(), origins, dirs, dist, mesh.is_boundary_vertex, engine
    )
    ratio = np.where(at_center, 0.0, dist / np.where(at_center, 1.0, zeta))
    y = radius * ratio[:, None] ** a * dirs
    y[at_center] = 0.0
    if not return_report:
        return y
    return y, _report("ball", mesh, y, crossings, missed, n_recast, at_center.sum(), c, radius, a, name)


# ============================================================================ cylinder (Eq. 23)
def cylinder_map(mesh: TetMesh, a: float = 1.0, axis: str = "z", center="origin", radius: float = 1.0, *,
                 return_report: bool = False, engine: str = "auto"):  # fmt: skip
    """Radial stretching onto the round cylinder of ``radius`` about ``axis`` (Eq. 23).

    In cylindrical coordinates (r, φ, z) about the line through ``center`` along ``axis``,
    ``(r, φ, z) ↦ (radius · (r / R(φ, z))^a, φ, z)``, where R(φ, z) is the furthest intersection
    of the ray from the axis point at height z in direction φ (perpendicular to the axis) with
    the mesh's boundary surface. The image axis passes through the origin; z (measured from the
    centre) is kept. Rays lying in a planar end cap (the cube's top and bottom faces) are cast
    again from a height nudged 1e-9·size toward the middle, giving R as the limit from inside.
    """
    _check_a_radius(a, radius)
    if axis not in _AXES:
        raise MapError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    e = np.zeros(3)
    e[_AXES[axis]] = 1.0
    c = resolve_center(mesh, center)
    rel = mesh.points - c
    z = rel @ e
    radial = rel - z[:, None] * e
    dist = np.linalg.norm(radial, axis=1)
    scale = float(np.ptp(mesh.points, axis=0).max())
    on_axis = dist <= 1e-12 * scale
    u = np.divide(radial, dist[:, None], out=np.zeros_like(radial), where=~on_axis[:, None])
    u[on_axis] = np.roll(e, 1)  # any perpendicular direction; the vertex maps onto the axis
    origins = c + z[:, None] * e
    zmid = 0.5 * (z.min() + z.max())
    nudge = np.sign(zmid - z)[:, None] * (1e-9 * scale) * e
    zeta, crossings, missed, n_recast, name = _furthest_crossings(
        mesh.surface(), origins, u, dist, mesh.is_boundary_vertex, engine, nudge=nudge
    )
    ratio = np.where(on_axis, 0.0, dist / np.where(on_axis, 1.0, zeta))
    y = z[:, None] * e + radius * ratio[:, None] ** a * u
    if not return_report:
        return y
    return y, _report("cylinder", mesh, y, crossings, missed, n_recast, on_axis.sum(), c, radius, a, name)


# ============================================================================ cube (Eq. 22, l = 1)
def cube_ball_map(points) -> np.ndarray:
    """The radial stretching of the cube [-1, 1]³ onto the unit ball (Fig. 1): ``x ↦ x ‖x‖∞ / ‖x‖₂``.

    This is Eq. 24 with a = 1 for the cube, whose boundary radius along x is ζ = ‖x‖₂/‖x‖∞.
    The origin maps to itself.
    """
    p = _points_of(points)
    n2 = np.linalg.norm(p, axis=1)
    ninf = np.abs(p).max(axis=1)
    f = np.divide(ninf, n2, out=np.zeros_like(n2), where=n2 > 0)
    return p * f[:, None]


def cube_cylinder_map(points) -> np.ndarray:
    """The radial stretching of the cube onto the cylinder B² × [-1, 1] (Eq. 22 with l = 1, Fig. 1).

    In each plane z = const the square of edge 2 goes onto the unit disc: with R(φ) the
    square's radius, ``r ↦ r / R(φ) = max(|x|, |y|)``, i.e. ``(x, y) ↦ (x, y) max(|x|,|y|)/‖(x, y)‖``; z is kept.
    """
    p = _points_of(points)
    xy = p[:, :2]
    n2 = np.linalg.norm(xy, axis=1)
    ninf = np.abs(xy).max(axis=1)
    f = np.divide(ninf, n2, out=np.zeros_like(n2), where=n2 > 0)
    return np.column_stack([xy * f[:, None], p[:, 2]])


# ============================================================================ checking maps
def affine_map(points, matrix, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``x ↦ M x + b``: constant Jacobian M, so every tet and vertex has the dilatations of M's σ.

    Raises :class:`MapError` unless M is a finite 3×3 matrix with det M > 0 (an orientation-
    reversing M would invert every tet).
    """
    p = _points_of(points)
    m = np.asarray(matrix, dtype=np.float64)
    if m.size == 9:
        m = m.reshape(3, 3)
    if m.shape != (3, 3) or not np.isfinite(m).all():
        raise MapError(f"affine matrix must be 9 finite numbers (3×3, row-major), got {np.asarray(matrix).tolist()}")
    d = float(np.linalg.det(m))
    if not d > 1e-14 * max(1.0, np.abs(m).max() ** 3):
        raise MapError(f"affine matrix must have det > 0 (orientation-preserving, invertible), got det = {d:.6g}")
    return p @ m.T + _vector3(offset, "affine offset")


def mobius_map(points, pole=None, radius=None, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """An orientation-preserving Möbius transformation: inversion in a sphere, then a reflection.

    ``y = p + H · ρ² (x − p) / ‖x − p‖²`` with ``H = I − 2 n nᵀ`` (reflection in the plane through
    the pole ``p`` with unit normal ``n``). The inversion's Jacobian is (ρ²/‖x−p‖²)(I − 2uuᵀ), a
    similarity times a reflection; composing with H makes det > 0. The map is conformal, so
    K = C... = 1 in the continuum (Eq. 8) and the measured K of its simplicial approximation
    tends to 1 under refinement.

    Defaults: ``pole`` = bounding-box centre + 2.5 × (half diagonal) along +x (outside the
    points' bounding box, so the map is smooth on the domain), ``radius`` = the distance from the
    pole to that centre. Raises :class:`MapError` if the pole lies inside the bounding box.
    """
    p = _points_of(points)
    lo, hi = p.min(axis=0), p.max(axis=0)
    mid, half = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    pole = mid + np.array([2.5 * max(half, 1e-300), 0.0, 0.0]) if pole is None else _vector3(pole, "mobius pole")
    if np.all(pole >= lo) and np.all(pole <= hi):
        raise MapError(f"mobius pole {pole.tolist()} lies inside the points' bounding box {lo.tolist()}..{hi.tolist()}")
    rho = float(np.linalg.norm(pole - mid)) if radius is None else float(radius)
    if not (np.isfinite(rho) and rho > 0):
        raise MapError(f"mobius radius must be > 0, got {radius!r}")
    n = _vector3(normal, "mobius normal")
    if np.linalg.norm(n) == 0:
        raise MapError("mobius normal must be non-zero")
    n = n / np.linalg.norm(n)
    d = p - pole
    inv = rho**2 * d / np.einsum("ij,ij->i", d, d)[:, None]
    return pole + inv - 2.0 * (inv @ n)[:, None] * n
