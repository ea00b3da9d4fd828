"""Library parts against hand-written ones, side by side (issue 29, item 6).

1. ``smallest_enclosing_sphere`` (trimesh's ``minimum_nsphere``) against miniball (Welzl, exact) on the hull vertices
   (the previous implementation, less its co-spherical shortcut) on clouds,
   co-spherical sets, a cap and a flat set: relative radius and center differences, and times.
2. ``surface_topology`` (one NumPy edge table, with the orientation check) against libigl's
   ``is_edge_manifold`` + ``is_vertex_manifold`` + ``euler_characteristic`` + ``facet_components`` +
   ``bfs_orient`` on the Sumner lion subdivided once (39,984 faces), one face reversed.

Each case runs ``--repeats`` times, the contenders interleaved; every time is printed.

    .venv/bin/python benchmarks/bench_library_parts.py [--repeats 5] [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import trimesh


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def _miniball(p):
    """The previous implementation: miniball (exact) on the convex hull's vertices."""
    import miniball
    from scipy.spatial import ConvexHull, QhullError

    try:
        p = p[ConvexHull(p).vertices]
    except (QhullError, ValueError):
        pass  # flat sets: all points
    for seed in range(8):  # its recursion is singular for some orders of co-spherical points: reorder
        try:
            c, r2 = miniball.get_bounding_ball(p, rng=np.random.default_rng(seed))
            return np.asarray(c), float(np.sqrt(r2))
        except np.linalg.LinAlgError:
            continue
    raise RuntimeError("miniball failed")


def bench_sphere(repeats: int) -> None:
    from voldist_jax.core import smallest_enclosing_sphere

    rng = np.random.default_rng(0)
    d = rng.normal(size=(30000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c0 = np.array([0.3, -1.0, 2.0])
    cases = {
        "uniform cube 30k": rng.uniform(-1, 1, (30000, 3)),
        "gaussian 30k": rng.normal(size=(30000, 3)),
        "sphere 3k": 1.5 * d[:3000] + c0,
        "sphere 30k + 2k inside": np.vstack([1.5 * d + c0, c0 + 0.5 * d[:2000] * rng.uniform(0, 1, (2000, 1))]),
        "cap 3k": 1.5 * d[d[:, 2] > 0.5][:3000] + c0,
        "flat 1k": np.c_[rng.uniform(size=(1000, 2)), np.zeros(1000)],
    }
    print("smallest enclosing sphere: trimesh (ours) vs miniball; times in ms")
    for name, p in cases.items():
        t_ours, t_mb = [], []
        for _ in range(repeats):
            (c, r), t = _timed(smallest_enclosing_sphere, p)
            t_ours.append(t)
            (cm, rm), t = _timed(_miniball, p)
            t_mb.append(t)
        print(
            f"  {name:24s} n={len(p):6d}  |dr|/r={abs(r - rm) / rm:.1e}  |dc|/r={np.linalg.norm(c - cm) / rm:.1e}"
            f"  trimesh {' '.join(f'{1e3 * t:.1f}' for t in t_ours)}  miniball {' '.join(f'{1e3 * t:.1f}' for t in t_mb)}"
        )


def bench_topology(repeats: int, data: Path) -> None:
    import igl

    from voldist_jax.geometry import surface_topology

    m = trimesh.load(data / "surfaces/sumner-lion/lion-reference.obj", process=False, force="mesh")
    _, f = trimesh.remesh.subdivide(m.vertices, m.faces)
    f = np.ascontiguousarray(f, dtype=np.int64)
    f[123] = f[123, ::-1]

    def libigl(f):
        ff, _ = igl.bfs_orient(f)
        return (
            igl.is_edge_manifold(f)[0],
            bool(igl.is_vertex_manifold(f).all()),
            igl.euler_characteristic(f),
            igl.facet_components(f)[0],
            int((ff != f).any(axis=1).sum()),
        )

    def ours(f):
        t = surface_topology(f)
        return t.is_closed_manifold, t.n_nonmanifold_vertices == 0, t.euler, t.n_components, t.n_flipped_faces

    print(f"surface topology on {len(f)} faces, face 123 reversed; times in ms")
    print(f"  ours    (closed manifold, vertex manifold, χ, components, flipped) = {ours(f)}")
    print(f"  libigl  (edge manifold, vertex manifold, χ, components, bfs_orient changed) = {libigl(f)}")
    t_ours, t_igl = [], []
    for _ in range(repeats):
        t_ours.append(_timed(ours, f)[1])
        t_igl.append(_timed(libigl, f)[1])
    print(f"  ours    {' '.join(f'{1e3 * t:.1f}' for t in t_ours)}  median {1e3 * np.median(t_ours):.1f}")
    print(f"  libigl  {' '.join(f'{1e3 * t:.1f}' for t in t_igl)}  median {1e3 * np.median(t_igl):.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("VOLDIST_DATA", "../shared/data")))
    a = ap.parse_args()
    bench_sphere(a.repeats)
    bench_topology(a.repeats, a.data)


if __name__ == "__main__":
    main()
