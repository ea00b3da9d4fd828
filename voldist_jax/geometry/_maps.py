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

from .._errors import MapError, first_indices
from ..core import TetMesh, signed_volumes
from ._raycast import ExactIntersector as ExactIntersector
from ._raycast import boundary_radius as boundary_radius
from ._raycast import furthest_crossings, vector3

_AXES = {"x": 0, "y": 1, "z": 2}


# ============================================================================ report
@dataclasses.dataclass
class RadialMapReport:
    """What ray casting found for a radial map (one ray per vertex, from the center / axis).

    ``n_multi_hit``: rays that cross the boundary more than once (the domain is not star-shaped
    there; ζ is the furthest crossing, so those vertices' images may fold). ``n_missed``: rays
    for which no boundary crossing at or beyond the vertex was found even by the exact
    intersector (the vertex is then sent to the sphere/cylinder along its ray). ``n_recast``:
    rays embree missed that the exact float64 intersector re-cast. ``n_inverted``: tets whose
    image has signed volume ≤ 0. ``n_center``: vertices at the center (or on the axis), sent to it.

    **Fields:**

    - `kind`: ``"ball"`` or ``"cylinder"``.
    - `n_rays`: rays cast, one per vertex.
    - `n_multi_hit`, `n_missed`, `n_recast`, `n_inverted`, `n_center`: counts, as above.
    - `n_tets`: tets of the mesh.
    - `center`: the center used (after :func:`resolve_center`), 3 floats.
    - `radius`, `a`: the map's radius and exponent a (Eq. 23–24).
    - `engine`: the ray engine that ran, in words.
    - `first_multi_hit`, `first_missed`: the first (up to 5) vertex ids of those rays.
    - `first_inverted`: the first (up to 5) inverted tet ids.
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
        """The fields as a plain dict (``dataclasses.asdict``)."""
        return dataclasses.asdict(self)

    def lines(self) -> list[str]:
        """The report as lines of text for a terminal (``str(report)`` joins them)."""
        c = ", ".join(f"{v:.6g}" for v in self.center)
        return [
            f"{self.kind} map: a={self.a:g}, radius={self.radius:g}, center ({c}), ray engine {self.engine}",
            f"  rays (one per vertex): {self.n_rays}; at the center/axis: {self.n_center}",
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


def resolve_center(mesh: TetMesh, center="origin") -> np.ndarray:
    """The center of a radial map: ``'origin'``, ``'bbox'`` (bounding-box center), ``'centroid'``
    (the solid's centroid: volume-weighted tet centroids), or 3 numbers.

    **Arguments:**

    - `mesh`: the mesh to be mapped.
    - `center`: ``"origin"``, ``"bbox"``, ``"centroid"``, or 3 finite numbers.

    **Returns:** the center, shape `(3,)`, float64.

    **Raises:** :class:`MapError` for another string or not 3 finite numbers.
    """
    if isinstance(center, str):
        if center == "origin":
            return np.zeros(3)
        if center == "bbox":
            return (mesh.points.min(axis=0) + mesh.points.max(axis=0)) / 2.0
        if center == "centroid":
            tc = mesh.points[mesh.tets].mean(axis=1)
            return (tc * mesh.volumes[:, None]).sum(axis=0) / mesh.volumes.sum()
        raise MapError(f"center must be 'origin', 'bbox', 'centroid' or 3 numbers, got {center!r}")
    return vector3(center, "center")


#: A center closer than this times the bounding-box diagonal to the boundary counts as on it.
CENTER_TOL = 1e-6  # a center this close to the boundary (relative to the bounding-box diagonal) is on it


def check_center_inside(mesh: TetMesh, c, kind: str = "radial") -> None:
    """Raise :class:`MapError` unless ``c`` lies inside the domain, off its boundary.

    Inside: in some tet (barycentric coordinates). On the boundary: within ``CENTER_TOL`` times
    the bounding-box diagonal of a boundary triangle (exact point-triangle distances).

    **Arguments:**

    - `mesh`: the mesh to be mapped.
    - `c`: the center, 3 numbers.
    - `kind`: the map's name, for the message.

    **Returns:** `None`.

    **Raises:** :class:`MapError` if `c` is on the boundary or outside.
    """
    import trimesh

    c = np.asarray(c, dtype=np.float64)
    p = mesh.points
    q = p[mesh.tets]
    m = np.linalg.inv(np.transpose(q[:, 1:] - q[:, :1], (0, 2, 1)))  # x = q0 + M^-1 lam
    lam = np.einsum("tij,tj->ti", m, c - q[:, 0])
    bary = np.concatenate([1.0 - lam.sum(axis=1, keepdims=True), lam], axis=1)
    inside = bool((bary.min(axis=1) >= -1e-12).any())
    diag = float(np.linalg.norm(np.ptp(p, axis=0)))
    tri = p[mesh.boundary_faces]
    near = trimesh.triangles.closest_point(tri, np.broadcast_to(c, (len(tri), 3)))
    dist = float(np.linalg.norm(near - c, axis=1).min())
    where = f"center ({', '.join(f'{v:.6g}' for v in c)})"
    if dist <= CENTER_TOL * diag:
        raise MapError(
            f"{kind} map: the {where} is on the boundary of {mesh.name} (distance {dist:.3g}); "
            "choose a center inside the domain (e.g. center='centroid')"
        )
    if not inside:
        raise MapError(
            f"{kind} map: the {where} is outside {mesh.name} (distance {dist:.3g} to its boundary); "
            "choose a center inside the domain (e.g. center='centroid')"
        )


def _check_a_radius(a, radius):
    if not (np.isfinite(a) and a > 0):
        raise MapError(f"a must be > 0 (Eq. 23–24), got {a!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise MapError(f"radius must be > 0, got {radius!r}")


def _report(kind, mesh, y, crossings, missed, n_recast, n_center, center, radius, a, engine):
    inv = signed_volumes(y, mesh.tets) <= 0
    multi = crossings > 1
    return RadialMapReport(
        kind=kind,
        n_rays=mesh.n_vertices,
        n_multi_hit=int(multi.sum()),
        n_missed=int(missed.sum()),
        n_recast=n_recast,
        n_inverted=int(inv.sum()),
        n_center=int(n_center),
        n_tets=mesh.n_tets,
        center=tuple(float(v) for v in center),
        radius=float(radius),
        a=float(a),
        engine=engine,
        first_multi_hit=np.flatnonzero(multi)[:5].tolist(),
        first_missed=np.flatnonzero(missed)[:5].tolist(),
        first_inverted=np.flatnonzero(inv)[:5].tolist(),
    )


# ============================================================================ ball (Eq. 24)
def ball_map(
    mesh: TetMesh,
    a: float = 1.0,
    center="origin",
    radius: float = 1.0,
    *,
    return_report: bool = False,
    engine: str = "auto",
):
    """Radial stretching of the mesh onto the ball of ``radius`` (Eq. 24).

    In spherical coordinates (r, φ, θ) about ``center`` (see :func:`resolve_center`),
    ``(r, φ, θ) ↦ (radius · (r / ‖ζ(φ, θ)‖)^a, φ, θ)``, where ζ(φ, θ) is the furthest
    intersection of the ray from the center in direction (φ, θ) with the mesh's own boundary
    surface (:meth:`TetMesh.surface`). The image ball is centered at the origin (the paper's
    B³ and qc_tool's convention): ``y = radius · (r/ζ)^a · d`` for ``x = center + r d``.
    Directions are kept exactly; vertices at the center go to the origin. For a star-shaped
    domain every boundary vertex lands on the sphere ‖y‖ = radius to rounding (≈1e-15).

    Returns the image points, or ``(points, RadialMapReport)`` with ``return_report=True``.

    **Arguments:**

    - `mesh`: the source mesh.
    - `a`: the exponent a of Eq. 24, > 0 (1: the plain radial stretching).
    - `center`: the center, as :func:`resolve_center` takes it; it must lie inside the domain.
    - `radius`: the image ball's radius, > 0.
    - `return_report`: also return a :class:`RadialMapReport`.
    - `engine`: the ray engine, ``"auto"``, ``"embree"`` or ``"triangle"`` (:func:`boundary_radius`).

    **Returns:** the image points, shape `(n, 3)`, float64 (and the report, with `return_report`).

    **Raises:** :class:`MapError` for a bad `a`, `radius`, `center` or `engine`.
    """
    _check_a_radius(a, radius)
    c = resolve_center(mesh, center)
    check_center_inside(mesh, c, "ball")
    rel = mesh.points - c
    dist = np.linalg.norm(rel, axis=1)
    scale = float(np.ptp(mesh.points, axis=0).max())
    at_center = dist <= 1e-12 * scale
    dirs = np.divide(rel, dist[:, None], out=np.zeros_like(rel), where=~at_center[:, None])
    dirs[at_center] = (1.0, 0.0, 0.0)  # any direction; the vertex maps to the center
    origins = np.broadcast_to(c, rel.shape).copy()
    zeta, crossings, missed, n_recast, name = furthest_crossings(
        mesh.surface(), origins, dirs, dist, mesh.is_boundary_vertex, engine
    )
    ratio = np.where(at_center, 0.0, dist / np.where(at_center, 1.0, zeta))
    y = radius * ratio[:, None] ** a * dirs
    y[at_center] = 0.0
    if not return_report:
        return y
    return y, _report("ball", mesh, y, crossings, missed, n_recast, at_center.sum(), c, radius, a, name)


# ============================================================================ cylinder (Eq. 23)
def cylinder_map(
    mesh: TetMesh,
    a: float = 1.0,
    axis: str = "z",
    center="origin",
    radius: float = 1.0,
    *,
    return_report: bool = False,
    engine: str = "auto",
):
    """Radial stretching onto the round cylinder of ``radius`` about ``axis`` (Eq. 23).

    In cylindrical coordinates (r, φ, z) about the line through ``center`` along ``axis``,
    ``(r, φ, z) ↦ (radius · (r / R(φ, z))^a, φ, z)``, where R(φ, z) is the furthest intersection
    of the ray from the axis point at height z in direction φ (perpendicular to the axis) with
    the mesh's boundary surface. The image axis passes through the origin; z (measured from the
    center) is kept. Rays lying in a planar end cap (the cube's top and bottom faces) are cast
    again from a height nudged 1e-9·size toward the middle, giving R as the limit from inside.

    **Arguments:**

    - `mesh`: the source mesh.
    - `a`: the exponent a of Eq. 23, > 0.
    - `axis`: the cylinder's axis direction, ``"x"``, ``"y"`` or ``"z"``.
    - `center`: a point of the axis, as :func:`resolve_center` takes it; it must lie inside the domain.
    - `radius`: the image cylinder's radius, > 0.
    - `return_report`: also return a :class:`RadialMapReport`.
    - `engine`: the ray engine, ``"auto"``, ``"embree"`` or ``"triangle"`` (:func:`boundary_radius`).

    **Returns:** the image points, shape `(n, 3)`, float64 (and the report, with `return_report`).

    **Raises:** :class:`MapError` for a bad `a`, `radius`, `axis`, `center` or `engine`.
    """
    _check_a_radius(a, radius)
    if axis not in _AXES:
        raise MapError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    e = np.zeros(3)
    e[_AXES[axis]] = 1.0
    c = resolve_center(mesh, center)
    check_center_inside(mesh, c, "cylinder")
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
    zeta, crossings, missed, n_recast, name = furthest_crossings(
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

    **Arguments:**

    - `points`: positions in [-1, 1]³, shape `(n, 3)`, float, or a :class:`TetMesh`.

    **Returns:** the image points, shape `(n, 3)`, float64.

    **Raises:** :class:`MapError` for another shape or non-finite points.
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

    **Arguments:**

    - `points`: positions in [-1, 1]³, shape `(n, 3)`, float, or a :class:`TetMesh`.

    **Returns:** the image points, shape `(n, 3)`, float64.

    **Raises:** :class:`MapError` for another shape or non-finite points.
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

    **Arguments:**

    - `points`: positions, shape `(n, 3)`, float, or a :class:`TetMesh`.
    - `matrix`: M, shape `(3, 3)` or 9 numbers (row-major), float.
    - `offset`: b, 3 numbers.

    **Returns:** the image points, shape `(n, 3)`, float64.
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
    return p @ m.T + vector3(offset, "affine offset")


def mobius_map(points, pole=None, radius=None, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """An orientation-preserving Möbius transformation: inversion in a sphere, then a reflection.

    ``y = p + H · ρ² (x − p) / ‖x − p‖²`` with ``H = I − 2 n nᵀ`` (reflection in the plane through
    the pole ``p`` with unit normal ``n``). The inversion's Jacobian is (ρ²/‖x−p‖²)(I − 2uuᵀ), a
    similarity times a reflection; composing with H makes det > 0. The map is conformal, so
    K = C... = 1 in the continuum (Eq. 8) and the measured K of its simplicial approximation
    tends to 1 under refinement.

    Defaults: ``pole`` = bounding-box center + 2.5 × (half diagonal) along +x (outside the
    points' bounding box, so the map is smooth on the domain), ``radius`` = the distance from the
    pole to that center. Raises :class:`MapError` if the pole lies inside the bounding box.

    **Arguments:**

    - `points`: positions, shape `(n, 3)`, float, or a :class:`TetMesh`.
    - `pole`: p, 3 numbers outside the points' bounding box; `None` for the default.
    - `radius`: ρ > 0; `None` for the default.
    - `normal`: n, 3 numbers, non-zero (normalized here).

    **Returns:** the image points, shape `(n, 3)`, float64.

    **Raises:** :class:`MapError` as above, and for a bad `radius` or `normal`.
    """
    p = _points_of(points)
    lo, hi = p.min(axis=0), p.max(axis=0)
    mid, half = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    pole = mid + np.array([2.5 * max(half, 1e-300), 0.0, 0.0]) if pole is None else vector3(pole, "mobius pole")
    if np.all(pole >= lo) and np.all(pole <= hi):
        raise MapError(f"mobius pole {pole.tolist()} lies inside the points' bounding box {lo.tolist()}..{hi.tolist()}")
    rho = float(np.linalg.norm(pole - mid)) if radius is None else float(radius)
    if not (np.isfinite(rho) and rho > 0):
        raise MapError(f"mobius radius must be > 0, got {radius!r}")
    n = vector3(normal, "mobius normal")
    if np.linalg.norm(n) == 0:
        raise MapError("mobius normal must be non-zero")
    n = n / np.linalg.norm(n)
    d = p - pole
    inv = rho**2 * d / np.einsum("ij,ij->i", d, d)[:, None]
    return pole + inv - 2.0 * (inv @ n)[:, None] * n
