"""Ray casting against a boundary surface: the furthest boundary crossing ζ along each ray (Eq. 22–24).

trimesh casts the rays (embree when available, batched); every hit is refined in float64, and rays
that embree's float32 arithmetic misses (through surface edges and vertices) are cast again by
:class:`ExactIntersector`, an exact float64 intersector.
"""

from __future__ import annotations

import numpy as np

from .._errors import MapError


def vector3(value, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64).ravel()
    if v.shape != (3,) or not np.isfinite(v).all():
        raise MapError(f"{what} must be 3 finite numbers, got {value!r}")
    return v


class ExactIntersector:
    """Brute-force float64 ray–triangle intersection (Möller–Trumbore), edges and vertices included.

    Same ``intersects_id`` call as trimesh's intersectors (without needing ``rtree``). Every ray
    is tested against every triangle in chunks, so use it for a few rays (embree's misses) or
    small surfaces. Barycentric coordinates down to ``-1e-9`` count as inside, so a ray through
    an edge or a vertex hits all the triangles there (the caller de-duplicates).

    **Arguments:**

    - `surface`: the triangle surface, a :class:`trimesh.Trimesh` (its `triangles`, shape `(f, 3, 3)`,
      are kept as float64).
    - `chunk`: about how many ray–triangle pairs to test at once (memory: some tens of bytes each).
    """

    def __init__(self, surface, chunk: int = 4_000_000):
        self.tris = np.asarray(surface.triangles, dtype=np.float64)
        self.chunk = chunk

    def intersects_id(self, ray_origins, ray_directions, multiple_hits=True, return_locations=False):
        """Every triangle each ray crosses ahead of its origin (t > 0).

        **Arguments:**

        - `ray_origins`: ray origins, shape `(r, 3)`, float.
        - `ray_directions`: ray directions, shape `(r, 3)`, float (need not be unit).
        - `multiple_hits`, `return_locations`: accepted for trimesh's signature; every hit is returned,
          without locations.

        **Returns:** `(triangle_ids, ray_ids)`: one entry per hit, each shape `(h,)`, int64.
        """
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


def furthest_crossings(surface, origins, dirs, dist, on_boundary, engine, nudge=None):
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

    **Arguments:**

    - `surface`: a closed triangle surface, a :class:`trimesh.Trimesh`.
    - `directions`: ray directions, shape `(r, 3)`, float (normalized here).
    - `center`: the rays' common origin, 3 numbers.
    - `engine`: ``"auto"`` (embree if installed), ``"embree"`` or ``"triangle"`` (:class:`ExactIntersector`).

    **Returns:** `(zeta, crossings)`: ζ per ray, shape `(r,)`, float64 (NaN on a miss), and the number of
    distinct crossings per ray, shape `(r,)`, int64.

    **Raises:** :class:`MapError` for `directions` of another shape, a bad `center` or `engine`, or
    ``engine="embree"`` without embreex.
    """
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise MapError(f"directions must have shape (n, 3), got {d.shape}")
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    c = vector3(center, "center")
    origins = np.broadcast_to(c, d.shape).copy()
    zeta, crossings, missed, _, _ = furthest_crossings(
        surface, origins, d, np.zeros(len(d)), np.zeros(len(d), bool), engine
    )
    zeta = np.where(np.isfinite(zeta) & (crossings > 0), zeta, np.nan)
    return zeta, crossings
