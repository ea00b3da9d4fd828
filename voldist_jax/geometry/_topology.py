"""Topology of triangle surfaces: components, manifoldness, open edges, Euler characteristic, genus.

A ball map (Eq. 24 of the seed paper, or any bijection onto the unit ball) exists only when the
domain's boundary is one closed, orientable 2-manifold of genus 0 (a topological sphere). These
checks say, with counts and first examples, what a given boundary is instead.

For a closed orientable 2-manifold with ``c`` components, the Euler characteristic
``χ = V − E + F`` equals ``2c − 2g`` (``g`` = total genus), so ``g = (2c − χ) / 2``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from .._errors import SurfaceError
from ..core import TetMesh

N_SHOWN = 5  # how many example edges a report keeps


@dataclasses.dataclass(frozen=True)
class SurfaceTopology:
    """Topological facts of a triangle surface (only the vertices used by faces count)."""

    n_vertices: int  # vertices referenced by at least one face
    n_edges: int
    n_faces: int
    n_components: int  # connected components of the face-adjacency (via shared vertices)
    n_nonmanifold_edges: int  # edges in more than two faces
    nonmanifold_edges: tuple  # the first few, as (a, b) vertex pairs
    n_boundary_edges: int  # edges in exactly one face (open surface)
    boundary_edges: tuple
    n_nonmanifold_vertices: int  # vertices whose face fan is not one disk/half-disk (pinched)
    euler: int  # χ = V − E + F

    @property
    def is_closed_manifold(self) -> bool:
        return self.n_nonmanifold_edges == 0 and self.n_boundary_edges == 0 and self.n_nonmanifold_vertices == 0

    @property
    def genus(self) -> int | None:
        """Total genus ``(2c − χ)/2`` of a closed manifold surface; ``None`` when that formula does not apply."""
        if not self.is_closed_manifold:
            return None
        return (2 * self.n_components - self.euler) // 2

    @property
    def is_sphere(self) -> bool:
        """One closed manifold component of genus 0."""
        return self.is_closed_manifold and self.n_components == 1 and self.genus == 0

    def describe(self) -> str:
        """One line: counts, and what keeps the surface from being a sphere."""
        parts = [
            f"V={self.n_vertices} E={self.n_edges} F={self.n_faces} χ={self.euler}",
            f"{self.n_components} component{'s' if self.n_components != 1 else ''}",
        ]
        if self.n_nonmanifold_edges:
            parts.append(
                f"{self.n_nonmanifold_edges} non-manifold edges (in > 2 faces), first "
                f"{[list(e) for e in self.nonmanifold_edges]}"
            )
        if self.n_boundary_edges:
            parts.append(
                f"{self.n_boundary_edges} open (boundary) edges (in 1 face), first "
                f"{[list(e) for e in self.boundary_edges]}"
            )
        if self.n_nonmanifold_vertices:
            parts.append(f"{self.n_nonmanifold_vertices} non-manifold (pinched) vertices")
        if self.genus is not None:
            parts.append(f"genus {self.genus}")
        return ", ".join(parts)


def _components(n: int, faces: np.ndarray) -> int:
    """Connected components of the vertices used by ``faces`` (graph of the triangle edges)."""
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, lab = sp.csgraph.connected_components(g, directed=False)
    used = np.unique(faces)
    return int(np.unique(lab[used]).size)


def _pinched_vertices(n: int, faces: np.ndarray, edge_count: np.ndarray, inv: np.ndarray) -> int:
    """Vertices whose incident faces form more than one fan (joined through the vertex only).

    Each face contributes, at each of its corners, a link edge between the other two corners; a
    manifold vertex's link is one cycle (closed) or one path (open). Counting link components per
    vertex: link vertices − link edges = number of paths (cycles count 0), and a link with more
    than one component is pinched. Only edges with ≤ 2 faces are used (non-manifold edges are
    reported separately).
    """
    f = len(faces)
    centre = faces.ravel()  # corner vertex of face i at position j
    a = faces[:, [1, 2, 0]].ravel()
    b = faces[:, [2, 0, 1]].ravel()
    # components of the link graph of each vertex: union-find over (centre, a)-(centre, b) pairs
    ka = centre.astype(np.int64) * n + a
    kb = centre.astype(np.int64) * n + b
    keys, idx = np.unique(np.concatenate([ka, kb]), return_inverse=True)
    m = keys.size
    g = sp.coo_matrix((np.ones(3 * f), (idx[: 3 * f], idx[3 * f :])), shape=(m, m))
    _, lab = sp.csgraph.connected_components(g, directed=False)
    owner = keys // n
    n_comp = np.zeros(n, np.int64)
    pairs = np.unique(np.c_[owner, lab], axis=0)
    np.add.at(n_comp, pairs[:, 0], 1)
    del edge_count, inv
    return int(np.sum(n_comp > 1))


def surface_topology(faces, n_vertices: int | None = None) -> SurfaceTopology:
    """Components, non-manifold and open edges, Euler characteristic and genus of a triangle surface.

    ``faces`` is an ``(f, 3)`` integer array (a :class:`trimesh.Trimesh` or :class:`TetMesh` is
    accepted: the trimesh's faces, or the tet mesh's boundary faces). ``n_vertices`` only bounds the
    indices; counts use the vertices that faces reference.

    >>> import trimesh
    >>> t = surface_topology(trimesh.creation.torus(1.0, 0.3).faces)
    >>> (t.n_components, t.euler, t.genus, t.is_sphere)
    (1, 0, 1, False)
    """
    if isinstance(faces, TetMesh):
        faces = faces.boundary_faces
    elif hasattr(faces, "faces"):
        faces = faces.faces
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
        raise SurfaceError(
            f"surface_topology: need a non-empty (f, 3) integer face array, got shape {f.shape} dtype {f.dtype}"
        )
    f = f.astype(np.int64)
    if f.min() < 0 or (n_vertices is not None and f.max() >= n_vertices):
        raise SurfaceError(f"surface_topology: face indices run {f.min()}..{f.max()}, outside [0, {n_vertices})")
    n = int(f.max()) + 1 if n_vertices is None else int(n_vertices)
    key = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    nm = counts > 2
    op = counts == 1
    used = np.unique(f)
    return SurfaceTopology(
        n_vertices=int(used.size),
        n_edges=len(uniq),
        n_faces=len(f),
        n_components=_components(n, f),
        n_nonmanifold_edges=int(nm.sum()),
        nonmanifold_edges=tuple(map(tuple, uniq[nm][:N_SHOWN].tolist())),
        n_boundary_edges=int(op.sum()),
        boundary_edges=tuple(map(tuple, uniq[op][:N_SHOWN].tolist())),
        n_nonmanifold_vertices=_pinched_vertices(n, f, counts, inv.ravel()),
        euler=int(used.size - len(uniq) + len(f)),
    )


def check_ball_topology(mesh_or_faces, name: str = "surface") -> SurfaceTopology:
    """Raise :class:`SurfaceError` unless the boundary is one closed manifold of genus 0; return its topology.

    ``mesh_or_faces`` is a :class:`TetMesh` (its boundary is checked), a trimesh, or an ``(f, 3)``
    face array. The message lists what was found (components, first non-manifold and open edges,
    genus) and says why it matters: a bijective map onto the ball needs one closed genus-0 boundary.
    """
    topo = surface_topology(mesh_or_faces)
    if topo.is_sphere:
        return topo
    raise SurfaceError(
        f"{name}: boundary is not a topological sphere ({topo.describe()}); a ball map needs "
        "one closed, manifold, genus-0 boundary surface"
    )


__all__ = ["SurfaceTopology", "check_ball_topology", "surface_topology"]
