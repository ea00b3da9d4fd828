"""Random genus-0 shapes that are not star-shaped: trees of limbs, smooth-unioned and marched.

A shape is a random tree: a body sphere at the origin and limbs, each a round cone from a point of the
tree (a node, or the body) in a random direction. Its signed distance is the smooth minimum of the parts'
(Quílez's polynomial smooth minimum), sampled on a grid and marched by scikit-image's marching cubes; the
surface is checked to be one closed, manifold, genus-0, consistently oriented component, else the draw is
repeated (limbs that touch can close a loop). The fraction of rays from the centroid that leave the surface
more than once says how far from star-shaped it is.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._errors import VoldistError

#: The ordinary family (:func:`random_limb_shape`'s default) and a harder one, 10–16 thin limbs: the limb
#: counts, and the ranges of the limb radii and lengths (the body sphere's radius is 0.35).
SHAPE_FAMILIES: dict[str, dict[str, tuple]] = {
    "limbs": {"n_limbs": (4, 8), "radius": (0.10, 0.22), "length": (0.6, 1.2)},
    "thin": {"n_limbs": (10, 16), "radius": (0.06, 0.10), "length": (0.6, 1.2)},
}


@dataclasses.dataclass(frozen=True)
class RandomShape:
    """A generated surface and how it was drawn.

    **Fields:** `vertices` `(n, 3)` float64 and `faces` `(f, 3)` int64 (outward, genus 0); `seed`; `family`;
    `n_limbs`; `tries` (draws until one was genus 0); `multi_exit` (the fraction of 500 rays from the
    centroid that cross the surface more than once: 0 for a star-shaped shape about its centroid).
    """

    vertices: np.ndarray
    faces: np.ndarray
    seed: int
    family: str
    n_limbs: int
    tries: int
    multi_exit: float


def _round_cone_sdf(p, a, b, ra, rb):
    """Approximate signed distance of points ``p`` (m, 3) to a round cone from ``a`` (radius ra) to ``b`` (rb)."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - (ra + t * (rb - ra))


def _smin(d1, d2, k):
    """Quílez's polynomial smooth minimum: min(d1, d2) with a fillet of width ``k``."""
    h = np.clip(0.5 + 0.5 * (d2 - d1) / k, 0.0, 1.0)
    return d2 * (1 - h) + d1 * h - k * h * (1 - h)


def _draw_tree(rng, n_limbs, radius, length):
    """(parts, body, bounds): round cones (a, b, ra, rb) of a random tree, the body's radius, its bounding box.

    A limb grows from the end of the last one (a bending chain) with probability 0.7, else from a random
    earlier node; its direction turns up to about 150° from its parent's, so chains curl back and the
    shape is far from star-shaped."""
    body = 0.35
    nodes = [(np.zeros(3), body, None)]  # (point, radius, direction of the limb that ends there)
    parts = []
    for _ in range(n_limbs):
        k = len(nodes) - 1 if (len(nodes) > 1 and rng.random() < 0.7) else int(rng.integers(len(nodes)))
        a, ra, da = nodes[k]
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if da is not None:  # turn from the parent's direction, up to about 150°
            d = da + rng.uniform(0.5, 3.0) * d
            d /= np.linalg.norm(d)
        r0 = rng.uniform(*radius)
        r1 = r0 * rng.uniform(0.7, 1.0)
        start = a + d * (0.8 * body) if k == 0 else a
        b = start + d * rng.uniform(*length)
        parts.append((start, b, r0, r1))
        nodes.append((b, r1, d))
    pts = np.array([p for c in parts for p in (c[0], c[1])] + [np.zeros(3)])
    lo, hi = pts.min(0) - body - 0.2, pts.max(0) + body + 0.2
    return parts, body, (lo, hi)


def _march(parts, body, bounds, resolution, smooth):
    from skimage.measure import marching_cubes

    lo, hi = bounds
    side = float((hi - lo).max())
    if resolution is None:  # at least 5 cells across the thinnest limb, at most 192 along the longest side
        thinnest = min(min(ra, rb) for _, _, ra, rb in parts)
        h = max(min(side / 72, thinnest / 2.5), side / 192)
    else:
        h = side / resolution
    axes = [np.arange(lo[i], hi[i] + h, h) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)
    d = np.linalg.norm(grid, axis=1) - body
    for a, b, ra, rb in parts:
        d = _smin(d, _round_cone_sdf(grid, a, b, ra, rb), smooth)
    vol = d.reshape(*(len(x) for x in axes))
    v, f, _, _ = marching_cubes(vol, level=0.0, spacing=(h, h, h))
    return v + lo, f.astype(np.int64)


def _multi_exit(vertices, faces, n_rays: int = 500, seed: int = 0) -> float:
    import trimesh

    tm = trimesh.Trimesh(vertices, faces, process=False)
    c = tm.center_mass if tm.is_volume else vertices.mean(0)
    dirs = np.random.default_rng(seed).normal(size=(n_rays, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    _, ray_idx, _ = tm.ray.intersects_location(np.repeat(c[None], n_rays, 0), dirs, multiple_hits=True)
    hits = np.bincount(ray_idx, minlength=n_rays)
    return float(np.mean(hits > 1))


def random_limb_shape(
    seed: int,
    family: str = "limbs",
    resolution: int | None = None,
    smooth: float = 0.06,
    max_faces: int = 8000,
    max_tries: int = 20,
) -> RandomShape:
    """A random genus-0 tree of limbs (module docstring), reproducible from ``seed``.

    **Arguments:**

    - `seed`: the random seed (an int).
    - `family`: a key of :data:`SHAPE_FAMILIES` (``limbs``: 4–8 limbs; ``thin``: 10–16 thin ones).
    - `resolution`: grid cells along the longest side of the bounding box; None: 72, or more (up to 192) to
      put 5 cells across the thinnest limb (too few and a thin limb breaks apart).
    - `smooth`: the fillet width of the smooth union.
    - `max_faces`: the marched surface is simplified (quadric decimation, ``fast_simplification``) to at
      most this many triangles.
    - `max_tries`: draws at most until one is genus 0.

    **Returns:** a :class:`RandomShape`. **Raises:** :class:`~voldist_jax.VoldistError` for an unknown family,
    without scikit-image, or when no draw was genus 0.
    """
    from ._topology import surface_topology

    if family not in SHAPE_FAMILIES:
        raise VoldistError(f"random_limb_shape: family must be one of {list(SHAPE_FAMILIES)}, got {family!r}")
    try:
        import skimage  # noqa: F401
    except ImportError:
        raise VoldistError("random_limb_shape needs scikit-image: pip install 'voldist_jax[shapes]'") from None
    fam = SHAPE_FAMILIES[family]
    rng = np.random.default_rng(seed)
    for tries in range(1, max_tries + 1):
        lo, hi = fam["n_limbs"]
        n_limbs = int(rng.integers(int(lo), int(hi) + 1))
        parts, body, bounds = _draw_tree(rng, n_limbs, fam["radius"], fam["length"])
        v, f = _march(parts, body, bounds, resolution, smooth)
        if len(f) > max_faces:
            import fast_simplification

            v, f = fast_simplification.simplify(v, f, target_reduction=1.0 - max_faces / len(f))
            f = np.asarray(f, np.int64)
        top = surface_topology(f, len(v))
        if top.is_sphere and top.n_nonmanifold_vertices == 0:
            # marching cubes orients faces towards the descent of the field: inward for a signed distance
            vol = np.sum(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))) / 6.0
            if vol < 0:
                f = f[:, ::-1].copy()
            return RandomShape(v, f, seed, family, n_limbs, tries, _multi_exit(v, f))
    raise VoldistError(f"random_limb_shape(seed={seed}, family={family!r}): no genus-0 draw in {max_tries} tries")
