"""Refinement of tets whose four vertices are all on the boundary and of interior edges between two
boundary vertices (:func:`split_boundary_chords`), and the vertices no move can change.

With a fixed boundary, such a tet cannot change, and neither can the Eq. 15 Jacobian of a vertex
whose neighbours are all fixed (:func:`pinned_vertices`). :func:`refine_all_boundary_tets` gives
each such tet an interior vertex without changing the map.
"""

from __future__ import annotations

import numpy as np

from ..core import TetMesh


def _split_at_centroids(mesh: TetMesh, init: np.ndarray, tet_ids=None):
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


_PAIRS = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def _surface_edges(mesh: TetMesh) -> set:
    f = mesh.boundary_faces
    return {tuple(e) for e in np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [0, 2]]]), axis=1).tolist()}


def refine_all_boundary_tets(mesh: TetMesh, init: np.ndarray):
    """Give every tet whose four vertices are on the boundary an interior vertex: split its interior edges.

    An edge between two boundary vertices that is not a boundary-surface edge runs through the
    interior; a new vertex at its midpoint splits each tet around it in two. Splitting these
    edges (one after another) removes every all-boundary tet that has one; a tet whose six edges
    are all on the surface is split at its centroid (:func:`_split_at_centroids`). Midpoints
    sit at the edge midpoints in the source and in the map, so the map is unchanged.

    Unlike a centroid alone (whose Eq. 15 ring is the four pieces of one tet, so its vertex
    Jacobian is fixed by the boundary: the ring-averaged gradient is a boundary integral), an
    edge midpoint's ring is the star of its edge, which usually contains other free vertices;
    :func:`pinned_vertices` tells which vertices stay pinned.
    Returns (mesh, init, number of new vertices).

    **Arguments:**

    - `mesh`: the source mesh.
    - `init`: the map's image points, shape `(n, 3)`, float.

    **Returns:** `(mesh, init, k)`: the refined :class:`TetMesh` (n + k vertices, the first n as before),
    its image points, shape `(n + k, 3)`, float64 (`init` itself when nothing is split), and k, an int.
    """
    ids = mesh.all_boundary_tets
    if ids.size == 0:
        return mesh, init, 0
    out, yy, n_edges = refine_around(mesh, init, ids)
    out, yy, k = _split_at_centroids(out, yy)  # tets with no interior edge
    return out, yy, n_edges + k


def split_edges(mesh: TetMesh, init: np.ndarray, edges) -> tuple[TetMesh, np.ndarray]:
    """Split each edge (a, b) of ``edges`` (of the original vertices) at its midpoint, one after another:
    every tet around it becomes two, orientation kept. The midpoint sits at the edge midpoints in the
    source and in the map, so the map is unchanged.

    **Arguments:**

    - `mesh`: the source mesh.
    - `init`: the map's image points, shape `(n, 3)`, float.
    - `edges`: the edges to split, k pairs of vertex ids below n (each an edge of the mesh).

    **Returns:** `(mesh, init)`: the refined :class:`TetMesh` (vertex n + i is the midpoint of edge i) and
    its image points, shape `(n + k, 3)`, float64.

    >>> import numpy as np
    >>> from voldist_jax import one_tet, signed_volumes
    >>> m, y = split_edges(one_tet(), one_tet().points, [(0, 1)])
    >>> m.n_tets, m.points[4].tolist(), bool((signed_volumes(m.points, m.tets) > 0).all())
    (2, [0.5, 0.0, 0.0], True)
    """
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
    return TetMesh(np.concatenate(pts), tets, name=mesh.name), np.concatenate(y)


def refine_around(mesh: TetMesh, init: np.ndarray, tet_ids) -> tuple[TetMesh, np.ndarray, int]:
    """Split every edge of the tets ``tet_ids`` that is not a boundary-surface edge (:func:`split_edges`).

    Where an untangling stalls on a few tets, their vertices have no position that makes every tet of
    their rings positive; the midpoints are new interior vertices there. The map is unchanged (the
    split tets stay inverted until the next untangling). Returns (mesh, init, new vertices).

    **Arguments:**

    - `mesh`: the source mesh.
    - `init`: the map's image points, shape `(n, 3)`, float.
    - `tet_ids`: the tets to refine around, shape `(m,)`, int.

    **Returns:** `(mesh, init, k)`: as :func:`split_edges`, and k, the number of edges split, an int
    (`mesh` and `init` unchanged when `tet_ids` is empty).
    """
    ids = np.asarray(tet_ids, np.int64)
    if ids.size == 0:
        return mesh, init, 0
    surf = _surface_edges(mesh)
    cand = np.unique(np.sort(mesh.tets[ids][:, _PAIRS].reshape(-1, 2), axis=1), axis=0)
    edges = [e for e in cand.tolist() if tuple(e) not in surf]
    out, y = split_edges(mesh, init, edges)
    return out, y, len(edges)


def boundary_chords(mesh: TetMesh) -> np.ndarray:
    """Interior edges whose two endpoints are boundary vertices, shape (k, 2), sorted.

    Such an edge runs through the interior; with the boundary held on a convex surface it is a fixed
    chord, and the tets around it have fewer ways to untangle.

    **Arguments:**

    - `mesh`: the mesh.

    **Returns:** the chords, shape `(k, 2)`, int64, each row sorted, rows in lexicographic order.

    An octahedron cut into four tets around its axis 4–5 (both poles on the surface):

    >>> import numpy as np
    >>> pts = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    >>> octa = TetMesh(pts, np.array([[5, 4, i, (i + 1) % 4] for i in range(4)]))
    >>> boundary_chords(octa)
    array([[4, 5]])
    """
    return _chords(mesh.tets, mesh.is_boundary_vertex, _surface_edges(mesh))


def _chords(tets, is_boundary, surface_edges: set) -> np.ndarray:
    e = np.unique(np.sort(tets[:, _PAIRS].reshape(-1, 2), axis=1), axis=0)
    e = e[is_boundary[e].all(axis=1)]
    keep = np.array([tuple(x) not in surface_edges for x in e.tolist()], dtype=bool)
    return e[keep] if e.size else e.reshape(0, 2).astype(np.int64)


def split_boundary_chords(mesh: TetMesh, init: np.ndarray, max_rounds: int = 20):
    """Split every :func:`boundary_chords` edge at its midpoint, so every interior edge has an interior end.

    Each round splits a set of chords no two of which share a tet (each tet around a chord becomes
    two, orientation kept); the new vertex is interior, so the new edges are not chords. Midpoints sit
    at the edge midpoints in the source and in the map, so the map is unchanged. Tets whose six edges
    are all on the surface are split at their centroids. Returns (mesh, init, number of new vertices).

    **Arguments:**

    - `mesh`: the source mesh.
    - `init`: the map's image points, shape `(n, 3)`, float.
    - `max_rounds`: the most rounds of splitting, an int.

    **Returns:** `(mesh, init, k)`: the refined :class:`TetMesh` (n + k vertices, the first n as before), its
    image points, shape `(n + k, 3)`, float64, and k, an int.

    The octahedron of :func:`boundary_chords`: its axis gets a midpoint, each tet becomes two.

    >>> import numpy as np
    >>> pts = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    >>> octa = TetMesh(pts, np.array([[5, 4, i, (i + 1) % 4] for i in range(4)]))
    >>> m, y, k = split_boundary_chords(octa, pts)
    >>> k, m.n_tets, len(boundary_chords(m)), m.points[6].tolist()
    (1, 8, 0, [0.0, 0.0, 0.0])
    """
    tets = np.asarray(mesh.tets).copy()
    pts = np.asarray(mesh.points, dtype=np.float64)
    y = np.asarray(init, dtype=np.float64)
    added = 0
    surf = _surface_edges(mesh)  # midpoints are interior: the surface and its vertices stay the same
    isb = mesh.is_boundary_vertex
    for _ in range(max_rounds):
        chords = _chords(tets, np.concatenate([isb, np.zeros(pts.shape[0] - isb.size, bool)]), surf)
        if chords.size == 0:
            break
        te = np.sort(tets[:, _PAIRS], axis=2)  # (T, 6, 2)
        key = te[..., 0].astype(np.int64) * (pts.shape[0] + 1) + te[..., 1]
        ckey = chords[:, 0].astype(np.int64) * (pts.shape[0] + 1) + chords[:, 1]
        hit = np.isin(key, ckey)  # (T, 6)
        taken = np.zeros(tets.shape[0], bool)
        chosen = []
        order = np.argsort(key[hit])
        t_idx, e_idx = np.nonzero(hit)
        t_idx, kk = t_idx[order], key[hit][order]
        starts = np.r_[0, np.flatnonzero(np.diff(kk)) + 1, kk.size]
        for s, e in zip(starts[:-1], starts[1:]):
            around = t_idx[s:e]
            if not taken[around].any():
                taken[around] = True
                chosen.append((kk[s], around))
        n0 = pts.shape[0]
        new_pts, new_y, halves, drop = [], [], [], np.zeros(tets.shape[0], bool)
        for i, (k, around) in enumerate(chosen):
            a, b = divmod(int(k), pts.shape[0] + 1)
            m = n0 + i
            t = tets[around]
            t1, t2 = t.copy(), t.copy()
            t1[t1 == a] = m  # the half next to b, and the half next to a: orientation is kept
            t2[t2 == b] = m
            halves += [t1, t2]
            drop[around] = True
            new_pts.append(0.5 * (pts[a] + pts[b]))
            new_y.append(0.5 * (y[a] + y[b]))
        tets = np.concatenate([tets[~drop], *halves])
        pts = np.concatenate([pts, np.array(new_pts)])
        y = np.concatenate([y, np.array(new_y)])
        added += len(chosen)
    out, yy, k = _split_at_centroids(TetMesh(pts, tets, name=mesh.name), y)
    return out, yy, added + k


def pinned_vertices(mesh: TetMesh, movable: np.ndarray) -> np.ndarray:
    """Vertices whose Eq. 15 Jacobian (volume weights) no move of the ``movable`` vertices can change.

    The ring-averaged gradient of a vertex v is ∫_{star v} ∇f / |star v| = ∮_{∂ star v} f ⊗ n / |star v|,
    so it depends only on the vertices of its star other than v itself, and also on v when v is
    on the boundary. With the boundary fixed, a vertex whose ring has only boundary vertices is
    pinned: its K and C are whatever the start map gave it.

    **Arguments:**

    - `mesh`: the mesh.
    - `movable`: which vertices may move, shape `(n,)`, bool.

    **Returns:** the pinned vertices, shape `(n,)`, bool.
    """
    t = mesh.tets
    mv = movable[t]
    others_free = (mv.sum(1, keepdims=True) - mv) > 0  # (tets, 4): some other corner can move
    free_ring = np.zeros(mesh.n_vertices, bool)
    np.logical_or.at(free_ring, t.ravel(), others_free.ravel())
    self_matters = movable & mesh.is_boundary_vertex
    return ~free_ring & ~self_matters
