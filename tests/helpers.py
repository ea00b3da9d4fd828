"""Small generated meshes and surfaces that several test modules use."""

import numpy as np
import trimesh

import voldist_jax as vj


def cube6(n=2):
    """A small conforming cube mesh ([-1,1]^3, each hex split into 6 tets around the main diagonal)."""
    g = np.linspace(-1, 1, n + 1)
    P = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    idx = lambda i, j, k: (i * (n + 1) + j) * (n + 1) + k
    T = []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                c = [idx(i + a, j + b, k + d) for a in (0, 1) for b in (0, 1) for d in (0, 1)]
                # corners c[abd] with bits (x y z); 6 tets sharing the diagonal c0-c7
                for p in ([1, 3], [3, 2], [2, 6], [6, 4], [4, 5], [5, 1]):
                    T.append([c[0], c[p[0]], c[p[1]], c[7]])
    T = np.array(T)
    v = vj.signed_volumes(P, T)
    T[v < 0] = T[v < 0][:, [0, 1, 3, 2]]
    return vj.TetMesh(P, T, name="cube")


def bent_tube(angle: float, bend_radius: float = 1.0, tube_radius: float = 0.25, size: float = 0.08):
    """A capsule bent along an arc of ``angle`` radians: a smooth genus-0 surface, not star-shaped."""
    length = angle * bend_radius
    c = trimesh.creation.capsule(height=length, radius=tube_radius, count=[12, 12])
    v, f = trimesh.remesh.subdivide_to_size(c.vertices, c.faces, max_edge=size)
    c = trimesh.Trimesh(v, f, process=True)
    x, y, z = c.vertices.T
    phi = angle * (z / length + 0.5) - angle / 2  # the axis z ∈ [-L/2, L/2] → arc angle
    r = bend_radius + x
    out = np.c_[r * np.cos(phi), y, r * np.sin(phi)]
    m = trimesh.Trimesh(out, c.faces, process=False)
    if m.volume < 0:
        m.invert()
    return m


def perturbed(n=3, amp=0.15, seed=0):
    """``cube6(n)`` and its identity map with the interior vertices moved by Gaussian noise of size ``amp``."""
    m = cube6(n)
    rng = np.random.default_rng(seed)
    y = m.points.copy()
    inner = ~m.is_boundary_vertex
    y[inner] += amp * rng.normal(size=(inner.sum(), 3))
    return m, y


def split_face(mesh: vj.TetMesh, k: int = 0) -> vj.TetMesh:
    """``mesh`` with boundary triangle ``k`` split at its centroid, and its tet into 3 (one more boundary vertex)."""
    f = mesh.boundary_faces[k]
    ti = int(np.flatnonzero(np.isin(mesh.tets, f).sum(axis=1) == 3)[0])
    t, c = mesh.tets[ti], mesh.n_vertices
    pts = np.vstack([mesh.points, mesh.points[f].mean(axis=0)])
    new = [np.where(t == v, c, t) for v in f]  # the face's corners replaced by its centroid in turn: same orientation
    return vj.TetMesh(pts, np.vstack([np.delete(mesh.tets, ti, axis=0), new]), name="split_face")
