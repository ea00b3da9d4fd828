"""The tetrahedral mesh type: validation on construction, orientation, boundary, rings.

A :class:`TetMesh` holds NumPy arrays (``points`` ``(n, 3)`` float, ``tets`` ``(m, 4)`` int).
Everything that depends only on the rest mesh is computed here once; the JAX core
(:mod:`voldist_jax._jacobian` and after) is a pure function of the mapped points.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import numpy as np

from .._errors import MapError, MeshError, first_indices

# The four faces of a tet (v0 v1 v2 v3); face j is opposite vertex j and, for a positively
# oriented tet, ordered so that its right-hand normal points outward.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)


def signed_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed tet volumes ``det[p1-p0, p2-p0, p3-p0] / 6`` (positive = right-handed).

    **Arguments:**

    - `points`: vertex positions, shape `(n, 3)`, float.
    - `tets`: vertex ids, shape `(t, 4)`, int.

    **Returns:** signed volumes, shape `(t,)`, float (float64 for integer `points`, else their dtype).

    >>> signed_volumes(np.eye(4, 3)[[3, 0, 1, 2]], np.array([[0, 1, 2, 3]]))  # unit corner tet
    array([0.16666667])
    """
    p = np.asarray(points)[np.asarray(tets)]
    e = p[:, 1:] - p[:, :1]
    return np.linalg.det(e) / 6.0


class OrientationNotice(UserWarning):
    """Emitted when a consistently negative mesh is re-oriented.

    A :class:`UserWarning`; its message names the mesh and the number of tets.
    """


@dataclasses.dataclass(frozen=True, eq=False)
class TetMesh:
    """A validated tetrahedral mesh.

    Construction checks, in this order, and raises :class:`MeshError` naming counts and first
    indices: array shapes and dtypes, finite coordinates, index range, repeated vertices inside
    a tet, unreferenced vertices (unless ``allow_unreferenced``), zero-volume tets and mixed
    orientation. A mesh whose tets are *all* negatively oriented (pytetwild, qc_tool) is
    re-oriented by swapping the last two vertices of every tet; ``reoriented`` records it and
    an :class:`OrientationNotice` warning says so. Re-orienting permutes vertices inside each
    tet only, so a map's image points need no change (``TetMesh.image`` checks them).

    **Fields:**

    - `points`: vertex positions, shape `(n, 3)`, real (stored as given).
    - `tets`: vertex ids, shape `(t, 4)`, int, positively oriented after construction.
    - `name`: what messages call the mesh.
    - `reoriented`: whether the tets were re-oriented (by construction, or already before: pass-through).
    - `allow_unreferenced`: accept vertices that belong to no tet.
    - `volume_tol`: tets with ``|volume| ≤ max(volume_tol, 1e-14 · extent³)`` count as zero-volume (refused).

    **Raises:** :class:`MeshError`, as above.

    >>> m = TetMesh(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 1, 2, 3]]))
    >>> m.n_vertices, m.n_tets, float(m.volumes[0])
    (4, 1, 0.16666666666666666)
    """

    points: np.ndarray
    tets: np.ndarray
    name: str = "mesh"
    reoriented: bool = False
    allow_unreferenced: bool = False
    volume_tol: float = 0.0
    _volumes: np.ndarray = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        pts = np.asarray(self.points)
        tets = np.asarray(self.tets)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise MeshError(f"{self.name}: points must have shape (n, 3), got {pts.shape}")
        if not np.issubdtype(pts.dtype, np.number) or np.issubdtype(pts.dtype, np.complexfloating):
            raise MeshError(f"{self.name}: points must be real numbers, got dtype {pts.dtype}")
        if tets.ndim != 2 or tets.shape[1] != 4:
            raise MeshError(f"{self.name}: tets must have shape (m, 4), got {tets.shape}")
        if tets.shape[0] == 0:
            raise MeshError(f"{self.name}: the mesh has no tets")
        if not np.issubdtype(tets.dtype, np.integer):
            if np.issubdtype(tets.dtype, np.floating) and np.all(np.mod(tets, 1) == 0):
                tets = tets.astype(np.int64)
            else:
                raise MeshError(f"{self.name}: tets must hold integer vertex indices, got dtype {tets.dtype}")
        pts = pts.astype(np.float64) if not np.issubdtype(pts.dtype, np.floating) else pts
        tets = tets.astype(np.int64)
        bad = ~np.isfinite(pts).all(axis=1)
        if bad.any():
            raise MeshError(
                f"{self.name}: {int(bad.sum())} vertices have NaN/inf coordinates, first {first_indices(bad)}"
            )
        n = pts.shape[0]
        out = ((tets < 0) | (tets >= n)).any(axis=1)
        if out.any():
            raise MeshError(
                f"{self.name}: {int(out.sum())} tets reference vertices outside [0, {n}), "
                f"first tets {first_indices(out)} (e.g. {tets[out][0].tolist()})"
            )
        s = np.sort(tets, axis=1)
        rep = (s[:, 1:] == s[:, :-1]).any(axis=1)
        if rep.any():
            raise MeshError(f"{self.name}: {int(rep.sum())} tets repeat a vertex, first tets {first_indices(rep)}")
        _, inv, counts = np.unique(s, axis=0, return_inverse=True, return_counts=True)
        if (counts > 1).any():
            dup = counts[inv.ravel()] > 1
            raise MeshError(
                f"{self.name}: {int((counts - 1).sum())} duplicate tets (the same 4 vertices as another tet); "
                f"tets involved: {first_indices(dup)}"
            )
        used = np.zeros(n, bool)
        used[tets.ravel()] = True
        if not used.all() and not self.allow_unreferenced:
            raise MeshError(
                f"{self.name}: {int((~used).sum())} of {n} vertices belong to no tet, first {first_indices(~used)}"
                " (pass allow_unreferenced=True, or drop them with TetMesh.compact)"
            )
        vol = signed_volumes(pts, tets)
        scale = np.ptp(pts[used], axis=0).max() ** 3 if used.any() else 1.0
        tol = max(self.volume_tol, 1e-14 * scale)
        zero = np.abs(vol) <= tol
        if zero.any():
            raise MeshError(
                f"{self.name}: {int(zero.sum())} of {len(tets)} tets have zero volume (|vol| <= {tol:.3g}), "
                f"first {first_indices(zero)}"
            )
        neg = vol < 0
        reoriented = self.reoriented
        if neg.all():
            tets = tets[:, [0, 1, 3, 2]]
            vol = -vol
            reoriented = True
            warnings.warn(
                f"{self.name}: all {len(tets)} tets were negatively oriented; re-oriented them "
                "(swapped the last two vertices of each tet)",
                OrientationNotice,
                stacklevel=3,
            )
        elif neg.any():
            raise MeshError(
                f"{self.name}: mixed orientation: {int(neg.sum())} tets negative and {int((~neg).sum())} "
                f"positive, first negative {first_indices(neg)}"
            )
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "tets", tets)
        object.__setattr__(self, "reoriented", reoriented)
        object.__setattr__(self, "_volumes", vol)

    # ------------------------------------------------------------------ basic facts
    @property
    def n_vertices(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_tets(self) -> int:
        return int(self.tets.shape[0])

    @property
    def volumes(self) -> np.ndarray:
        """Positive rest volumes of the tets, shape ``(m,)``."""
        return self._volumes

    @functools.cached_property
    def boundary_faces(self) -> np.ndarray:
        """Triangles that belong to exactly one tet, outward oriented, shape ``(f, 3)``."""
        faces = self.tets[:, TET_FACES].reshape(-1, 3)
        key = np.sort(faces, axis=1)
        _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        return faces[counts[inv.ravel()] == 1]

    @functools.cached_property
    def boundary_vertices(self) -> np.ndarray:
        """Sorted indices of the vertices on the boundary surface."""
        return np.unique(self.boundary_faces)

    @functools.cached_property
    def is_boundary_vertex(self) -> np.ndarray:
        mask = np.zeros(self.n_vertices, bool)
        mask[self.boundary_vertices] = True
        return mask

    @functools.cached_property
    def all_boundary_tets(self) -> np.ndarray:
        """Indices of tets whose four vertices all lie on the boundary (no interior move changes them)."""
        return np.flatnonzero(self.is_boundary_vertex[self.tets].all(axis=1))

    @functools.cached_property
    def ring_sizes(self) -> np.ndarray:
        """Number of tets in each vertex's ring."""
        return np.bincount(self.tets.ravel(), minlength=self.n_vertices)

    def surface(self):
        """The boundary as a :class:`trimesh.Trimesh` (vertices re-indexed, outward normals)."""
        import trimesh

        return trimesh.Trimesh(self.points, self.boundary_faces, process=True, validate=False)

    # ------------------------------------------------------------------ maps
    def image(self, points, name: str = "image") -> np.ndarray:
        """Check that ``points`` can be the image of this mesh's vertices and return them as an array."""
        y = np.asarray(points)
        if y.shape != self.points.shape:
            raise MapError(f"{name}: image has shape {y.shape} but {self.name} has {self.points.shape} vertices")
        bad = ~np.isfinite(y).all(axis=1)
        if bad.any():
            raise MapError(f"{name}: {int(bad.sum())} image points are NaN/inf, first {first_indices(bad)}")
        return y

    def compact(self) -> TetMesh:
        """Drop vertices that belong to no tet."""
        used = np.unique(self.tets)
        remap = -np.ones(self.n_vertices, np.int64)
        remap[used] = np.arange(used.size)
        return TetMesh(self.points[used], remap[self.tets], name=self.name)

    def __repr__(self) -> str:
        return f"TetMesh(name={self.name!r}, n_vertices={self.n_vertices}, n_tets={self.n_tets})"


def one_tet() -> TetMesh:
    """The unit corner tet (0,0,0), (1,0,0), (0,1,0), (0,0,1), volume 1/6.

    **Returns:** a :class:`TetMesh` of 4 vertices (float64) and 1 tet.

    >>> one_tet().volumes.tolist()
    [0.16666666666666666]
    """
    return TetMesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 1, 2, 3]]), name="one_tet")
