"""Topology of triangle surfaces: components, manifoldness, open edges, orientation, Euler characteristic, genus.

A ball map (Eq. 24 of the seed paper, or any bijection onto the unit ball) exists only when the
domain's boundary is one closed, orientable 2-manifold of genus 0 (a topological sphere). These
checks say, with counts and first examples, what a given boundary is instead.

For a closed orientable 2-manifold with ``c`` components, the Euler characteristic
``χ = V − E + F`` equals ``2c − 2g`` (``g`` = total genus), so ``g = (2c − χ) / 2``.

All facts come from one edge table (:func:`edge_table`), which :func:`~voldist_jax.geometry.surface_defects`
shares. It is NumPy rather than libigl's ``is_edge_manifold`` / ``is_vertex_manifold`` /
``euler_characteristic`` / ``facet_components`` / ``bfs_orient``: those agree on the counts, but name no
flipped face (libigl 2.6's ``is_edge_manifold`` passes a surface with one reversed face), and together
they were slower side by side (measured: see docs/benchmarks.md, bench_library_parts).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .._errors import SurfaceError
from ..core import TetMesh

N_SHOWN = 5  # how many example edges a report keeps


class EdgeTable(NamedTuple):
    """The edges of a triangle surface, each directed copy (half-edge) tied to its undirected edge.

    **Fields:**

    - `directed`: half-edges, shape `(3f, 2)`, int64; row ``3 i + j`` runs from ``faces[i, j]`` to
      ``faces[i, (j + 1) % 3]``.
    - `edges`: undirected edges, shape `(e, 2)`, int64, each row sorted, rows in lexicographic order.
    - `inverse`: the undirected edge of each half-edge, shape `(3f,)`, int64 (``edges[inverse]`` is
      ``directed`` with each row sorted).
    - `counts`: faces per undirected edge, shape `(e,)`, int64: 1 on an open (boundary) edge, 2 on a
      manifold edge, more on a non-manifold one.
    """

    directed: np.ndarray
    edges: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray


def edge_table(faces) -> EdgeTable:
    """The half-edges of ``faces``, their undirected edges and how many faces use each.

    **Arguments:**

    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int.

    **Returns:** an :class:`EdgeTable`, all arrays int64.

    One tet's four faces, outward oriented, give six edges, each in two faces:

    >>> t = edge_table([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    >>> t.edges.tolist()
    [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    >>> t.counts.tolist()
    [2, 2, 2, 2, 2, 2]
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    directed = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo, hi = directed.min(axis=1), directed.max(axis=1)
    n = int(hi.max(initial=0)) + 1
    # one int64 key per edge, lo * n + hi, orders as the sorted rows do; np.unique on rows (axis=0) is
    # several times slower (measured: see docs/benchmarks.md, bench_library_parts)
    keys, inverse, counts = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    return EdgeTable(directed, np.c_[keys // n, keys % n], inverse.ravel(), counts)


def _manifold_pairs(table: EdgeTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each edge in exactly two faces: its two half-edges ``(h1, h2)`` and its edge index."""
    order = np.argsort(table.inverse, kind="stable")
    start = np.cumsum(table.counts) - table.counts
    two = np.flatnonzero(table.counts == 2)
    return order[start[two]], order[start[two] + 1], two


class FaceOrientation(NamedTuple):
    """How the faces of a triangle surface agree in orientation.

    **Fields:**

    - `inconsistent_edges`: indices into :attr:`EdgeTable.edges` of the edges in two faces that both
      traverse them in the same direction, shape `(k,)`, int64.
    - `flipped_faces`: faces oriented against the rest of their patch, shape `(p,)`, int64, ascending.
    - `nonorientable_faces`: faces in patches that admit no consistent orientation (a Möbius band, a
      Klein bottle), shape `(q,)`, int64, ascending.
    """

    inconsistent_edges: np.ndarray
    flipped_faces: np.ndarray
    nonorientable_faces: np.ndarray


def face_orientation(faces, table: EdgeTable | None = None) -> FaceOrientation:
    """Edges whose two faces agree in direction, the faces to flip, and faces in non-orientable patches.

    On a consistently oriented surface every edge in two faces is traversed once in each direction.
    Faces joined through such edges form patches; a face's orientation relative to its patch's is a
    2-colouring, found as the connected components of the double cover (nodes ``(face, +)`` and
    ``(face, −)``; an edge whose faces disagree joins ``+`` to ``−``, one whose faces agree joins ``+`` to
    ``+`` and ``−`` to ``−``). Where the two sheets of a patch differ, the smaller is reported as flipped
    (a tie: the sheet of larger component label); where ``(face, +)`` and ``(face, −)`` are joined, the
    patch has no orientation. Edges in one face or in more than two faces are not looked at.
    ``igl.bfs_orient`` reorients patches too, but returns no verdict per face.

    **Arguments:**

    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int.
    - `table`: the :func:`edge_table` of `faces`, when the caller has it already.

    **Returns:** a :class:`FaceOrientation`.

    One tet's boundary with its last face reversed: that face's three edges are each traversed twice
    in one direction.

    >>> o = face_orientation([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 1, 2]])
    >>> (o.flipped_faces.tolist(), o.inconsistent_edges.size, o.nonorientable_faces.size)
    ([3], 3, 0)
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    table = edge_table(f) if table is None else table
    h1, h2, two = _manifold_pairs(table)
    fi, fj = h1 // 3, h2 // 3
    same = table.directed[h1, 0] == table.directed[h2, 0]
    F = len(f)
    rows = np.r_[fi, fi + F]
    cols = np.r_[np.where(same, fj + F, fj), np.where(same, fj, fj + F)]
    g = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(2 * F, 2 * F))
    n_lab, lab = sp.csgraph.connected_components(g, directed=False)
    plus, minus = lab[:F], lab[F:]
    non_orientable = plus == minus
    size = np.bincount(plus, minlength=n_lab)
    flipped = ~non_orientable & ((size[plus] < size[minus]) | ((size[plus] == size[minus]) & (plus > minus)))
    return FaceOrientation(two[same], np.flatnonzero(flipped), np.flatnonzero(non_orientable))


def _components(n: int, faces: np.ndarray) -> int:
    """Connected components of the vertices used by ``faces`` (graph of the triangle edges)."""
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, lab = sp.csgraph.connected_components(g, directed=False)
    used = np.unique(faces)
    return int(np.unique(lab[used]).size)


def _pinched_vertices(n: int, faces: np.ndarray) -> int:
    """Vertices whose incident faces form more than one fan (joined through the vertex only).

    Each face contributes, at each of its corners, a link edge between the other two corners; a
    manifold vertex's link is one cycle (closed) or one path (open), so a vertex whose link graph has
    more than one component is pinched. Non-manifold edges are reported separately.
    """
    f = len(faces)
    center = faces.ravel()  # corner vertex of face i at position j
    a = faces[:, [1, 2, 0]].ravel()
    b = faces[:, [2, 0, 1]].ravel()
    # components of the link graph of each vertex, over the (center, a)-(center, b) pairs
    ka = center.astype(np.int64) * n + a
    kb = center.astype(np.int64) * n + b
    keys, idx = np.unique(np.concatenate([ka, kb]), return_inverse=True)
    m = keys.size
    g = sp.coo_matrix((np.ones(3 * f), (idx[: 3 * f], idx[3 * f :])), shape=(m, m))
    _, lab = sp.csgraph.connected_components(g, directed=False)
    owner = keys // n
    n_comp = np.zeros(n, np.int64)
    pairs = np.unique(owner * m + lab)  # (vertex, link component) pairs, as one int64 key
    np.add.at(n_comp, pairs // m, 1)
    return int(np.sum(n_comp > 1))


@dataclasses.dataclass(frozen=True)
class SurfaceTopology:
    """Topological facts of a triangle surface (only the vertices used by faces count).

    **Fields:**

    - `n_vertices`: vertices referenced by at least one face.
    - `n_edges`, `n_faces`: undirected edges and triangles.
    - `n_components`: connected components (faces joined through shared vertices).
    - `n_nonmanifold_edges`, `nonmanifold_edges`: edges in more than two faces; the first few as
      ``(a, b)`` vertex pairs.
    - `n_boundary_edges`, `boundary_edges`: edges in exactly one face (an open surface); the first few.
    - `n_nonmanifold_vertices`: vertices whose face fan is not one disk or half-disk (pinched).
    - `euler`: χ = V − E + F.
    - `n_inconsistent_edges`, `inconsistent_edges`: edges in two faces that traverse them in the same
      direction; the first few.
    - `n_flipped_faces`, `flipped_faces`: faces oriented against the rest of their patch (the smaller
      side of each disagreement); the first few face indices.
    - `n_nonorientable_faces`: faces in patches that admit no consistent orientation.
    """

    n_vertices: int
    n_edges: int
    n_faces: int
    n_components: int
    n_nonmanifold_edges: int
    nonmanifold_edges: tuple
    n_boundary_edges: int
    boundary_edges: tuple
    n_nonmanifold_vertices: int
    euler: int
    n_inconsistent_edges: int = 0
    inconsistent_edges: tuple = ()
    n_flipped_faces: int = 0
    flipped_faces: tuple = ()
    n_nonorientable_faces: int = 0

    @property
    def is_closed_manifold(self) -> bool:
        """No non-manifold edges or vertices and no open edges."""
        return self.n_nonmanifold_edges == 0 and self.n_boundary_edges == 0 and self.n_nonmanifold_vertices == 0

    @property
    def is_oriented(self) -> bool:
        """Every edge in two faces is traversed once in each direction (outward or inward alike)."""
        return self.n_inconsistent_edges == 0

    @property
    def genus(self) -> int | None:
        """Total genus ``(2c − χ)/2`` of a closed orientable manifold surface; ``None`` where it does not apply."""
        if not self.is_closed_manifold or self.n_nonorientable_faces:
            return None
        return (2 * self.n_components - self.euler) // 2

    @property
    def is_sphere(self) -> bool:
        """One closed, consistently oriented manifold component of genus 0."""
        return self.is_closed_manifold and self.is_oriented and self.n_components == 1 and self.genus == 0

    def describe(self) -> str:
        """One line: counts, and what keeps the surface from being an oriented sphere."""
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
        if self.n_flipped_faces:
            parts.append(
                f"{self.n_flipped_faces} faces oriented against their neighbours, first faces "
                f"{list(self.flipped_faces)} ({self.n_inconsistent_edges} edges traversed twice in one direction)"
            )
        if self.n_nonorientable_faces:
            parts.append(f"{self.n_nonorientable_faces} faces in non-orientable patches")
        if self.genus is not None:
            parts.append(f"genus {self.genus}")
        return ", ".join(parts)


def surface_topology(faces, n_vertices: int | None = None) -> SurfaceTopology:
    """Components, non-manifold and open edges, orientation, Euler characteristic and genus of a triangle surface.

    **Arguments:**

    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int; or a :class:`trimesh.Trimesh` (its
      faces) or a :class:`~voldist_jax.core.TetMesh` (its boundary faces).
    - `n_vertices`: only bounds the indices (`None`: the largest index + 1); counts use the vertices
      that faces reference.

    **Returns:** a :class:`SurfaceTopology`.

    **Raises:** :class:`SurfaceError` when `faces` is not a non-empty integer `(f, 3)` array within bounds.

    >>> import trimesh
    >>> t = surface_topology(trimesh.creation.torus(1.0, 0.3).faces)
    >>> (t.n_components, t.euler, t.genus, t.is_sphere)
    (1, 0, 1, False)

    One tet's boundary is a sphere (V − E + F = 4 − 6 + 4 = 2); reversing one face flips it:

    >>> tet = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]
    >>> surface_topology(tet).is_sphere
    True
    >>> t = surface_topology([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 1, 2]])
    >>> (t.n_flipped_faces, t.flipped_faces, t.n_inconsistent_edges, t.is_sphere)
    (1, (3,), 3, False)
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
    table = edge_table(f)
    uniq, counts = table.edges, table.counts
    nm = counts > 2
    op = counts == 1
    inconsistent, flipped, non_orientable = face_orientation(f, table)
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
        n_nonmanifold_vertices=_pinched_vertices(n, f),
        euler=int(used.size - len(uniq) + len(f)),
        n_inconsistent_edges=int(inconsistent.size),
        inconsistent_edges=tuple(map(tuple, uniq[inconsistent][:N_SHOWN].tolist())),
        n_flipped_faces=int(flipped.size),
        flipped_faces=tuple(flipped[:N_SHOWN].tolist()),
        n_nonorientable_faces=int(non_orientable.size),
    )


def check_ball_topology(mesh_or_faces, name: str = "surface") -> SurfaceTopology:
    """Raise :class:`SurfaceError` unless the boundary is one closed, oriented manifold of genus 0.

    **Arguments:**

    - `mesh_or_faces`: a :class:`~voldist_jax.core.TetMesh` (its boundary is checked), a trimesh, or
      triangle vertex ids of shape `(f, 3)`, int.
    - `name`: what the message calls the surface.

    **Returns:** the surface's :class:`SurfaceTopology`.

    **Raises:** :class:`SurfaceError` whose message lists what was found (components, first non-manifold
    and open edges, first flipped faces, genus) and says why it matters: a bijective map onto the ball
    needs one closed genus-0 boundary, consistently oriented.

    >>> check_ball_topology([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]).genus
    0
    """
    topo = surface_topology(mesh_or_faces)
    if topo.is_sphere:
        return topo
    raise SurfaceError(
        f"{name}: boundary is not a topological sphere ({topo.describe()}); a ball map needs "
        "one closed, manifold, genus-0, consistently oriented boundary surface"
    )


__all__ = [
    "EdgeTable",
    "FaceOrientation",
    "SurfaceTopology",
    "check_ball_topology",
    "edge_table",
    "face_orientation",
    "surface_topology",
]
