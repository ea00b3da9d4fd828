"""Compile once per size bucket: array sizes padded up a geometric ladder, the padding of zero weight.

Every new mesh has new array sizes, so every jitted program would compile again (and JAX's persistent
compilation cache would never hit across meshes). :func:`bucket_size` rounds a size up to the next rung of
a fixed ladder (ratio ≤ :data:`BUCKET_RATIO`), and :func:`pad_rest_geometry` pads a :class:`RestGeometry` to such
sizes, so that meshes whose sizes fall on the same rungs share every compiled program.

The padded geometry (``n`` real vertices, ``t`` real tets, padded to ``n_pad``, ``t_pad``):

- vertices ``n … n+3`` form a dummy tet (:data:`DUMMY_TET`'s corners, :func:`dummy_points`); the padding
  tets ``t … t_pad-1`` are copies of it, with the rest gradients of the unit corner tet and zero volume and
  ring weights (as :func:`~voldist_jax.core.shard_rest_geometry`'s padding, they change no sum);
- every padding vertex has cell volume 0 and the dummy tet's corners as its Eq. 15 ring (weight 1), so its
  vertex Jacobian is that of the dummy tet's image: finite, never inverted, of zero weight. The vertices
  ``n+4 …`` belong to no tet and to no ring: the energy does not depend on them at all (spare vertices a
  caller may use as padding variables);
- the Eq. 15 rings (:class:`VertexRings`, grouped by ring size) are regrouped into fixed ring-width classes
  (:func:`width_classes`), every class up to the widest present kept (empty ones too), each class's row
  count rounded up the ladder: the pytree's structure and shapes then depend only on the rungs.
"""

from __future__ import annotations

import numpy as np

#: The ladder's ratio: consecutive rungs differ by at most this factor (so padding adds at most 25%).
BUCKET_RATIO = 1.25
#: The smallest rung of vertex, tet and variable counts.
BUCKET_FLOOR = 64
#: The smallest rung of the rows of one ring-width class.
BUCKET_ROWS_FLOOR = 64
#: The rest positions of the dummy tet's corners (the unit corner tet, positively oriented).
DUMMY_TET = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
#: Its barycentric gradients ∇λ_j (Eq. 14): Σ_j DUMMY_TET[j] ⊗ DUMMY_GRADS[j] = I.
DUMMY_GRADS = np.array([[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def bucket_size(n: int, ratio: float = BUCKET_RATIO, floor: int = BUCKET_FLOOR) -> int:
    """The smallest rung ≥ ``n`` of the ladder ``floor, r1, r2, …`` with ``r_{k+1} = max(r_k + 1, ⌊ratio·r_k⌋)``.

    The rungs do not depend on ``n``, so sizes between two rungs share one padded size.

    **Arguments:**

    - `n`: a size, an int ≥ 0.
    - `ratio`: the ladder's ratio, > 1; rungs from `1/(ratio − 1)` up grow by at most this factor.
    - `floor`: the first rung, an int ≥ 1.

    **Returns:** the padded size, an int ≥ max(n, floor).

    >>> [bucket_size(n) for n in (0, 64, 65, 80, 81, 1000)]
    [64, 64, 80, 80, 100, 1151]
    """
    if ratio <= 1.0 or floor < 1:
        raise ValueError(f"bucket_size needs ratio > 1 and floor >= 1, got ratio={ratio}, floor={floor}")
    r = int(floor)
    while r < n:
        r = max(r + 1, int(r * ratio))
    return r


def ladder(limit: int, ratio: float = BUCKET_RATIO, floor: int = BUCKET_FLOOR) -> list[int]:
    """The rungs of :func:`bucket_size`'s ladder up to the first one ≥ ``limit``.

    **Arguments:** `limit`, an int; `ratio`, `floor`: as :func:`bucket_size`.

    **Returns:** the rungs, increasing, a list of ints.

    >>> ladder(200)
    [64, 80, 100, 125, 156, 195, 243]
    """
    out = [bucket_size(0, ratio, floor)]
    while out[-1] < limit:
        out.append(bucket_size(out[-1] + 1, ratio, floor))
    return out


def width_class(size: int) -> int:
    """The ring-width class of a ring of ``size`` entries: 8, 16, 24, 32, then 48, 64, 96, 128, … (×1.5, ×4/3).

    **Arguments:** `size`, an int ≥ 0.

    **Returns:** the smallest class ≥ `size` (a multiple of 8).

    >>> [width_class(s) for s in (1, 8, 9, 33, 50, 65)]
    [8, 8, 16, 48, 64, 96]
    """
    for c in width_classes(size):
        if c >= size:
            return c
    raise AssertionError("unreachable")


def width_classes(size: int) -> tuple[int, ...]:
    """Every ring-width class up to the one of ``size`` (:func:`width_class`), increasing."""
    out = [8]
    while out[-1] < size:
        c = out[-1]
        out.append(c + 8 if c < 32 else (c * 3 // 2 if (c & (c - 1)) == 0 else c * 4 // 3))
    return tuple(out)


def dummy_points(scale: float = 1.0) -> np.ndarray:
    """The image of the dummy tet's corners that makes its Jacobian ``scale · I``: shape `(4, 3)`, float64."""
    return float(scale) * DUMMY_TET


def pad_rings(verts, coef, order, n: int, n_pad: int, ratio: float = BUCKET_RATIO, rows_floor: int = BUCKET_ROWS_FLOOR):
    """The Eq. 15 ring groups of ``n`` vertices (:func:`~voldist_jax.core.build_rings`' arrays, NumPy),
    regrouped into the ring-width classes and padded to ``n_pad`` vertices.

    A padding vertex's ring is the dummy tet ``n … n+3`` (its gradients :data:`DUMMY_GRADS`); padding
    entries and padding rows point at ``n_pad`` (the zero row :func:`~voldist_jax.core.ring_jacobians`
    appends) with coefficients 0.

    **Arguments:**

    - `verts`, `coef`, `order`: per group `(n_b, m_b)` int, `(n_b, m_b, 3)` float and `(n,)` int.
    - `n`, `n_pad`: the real and the padded vertex counts (`n_pad ≥ n + 4`).
    - `ratio`, `rows_floor`: the ladder of each class's row count (:func:`bucket_size`).

    **Returns:** `(verts, coef, order)` in the same form, one group per class, `order` of shape `(n_pad,)`.
    """
    if n_pad < n + 4:
        raise ValueError(f"pad_rings needs n_pad >= n + 4 (the dummy tet), got n={n}, n_pad={n_pad}")
    verts = [np.asarray(v) for v in verts]
    coef = [np.asarray(c, np.float64) for c in coef]
    rows_of = np.argsort(np.asarray(order))  # the vertex of each row of the groups concatenated
    widest = max([v.shape[1] for v in verts] + [4])
    classes = width_classes(widest)
    # each real vertex's row, by group; then the padding vertices, all with the dummy tet's ring
    d_verts = np.full((n_pad - n, 4), n, np.int64) + np.arange(4)
    d_coef = np.broadcast_to(DUMMY_GRADS, (n_pad - n, 4, 3))
    groups = [*zip(verts, coef), (d_verts, d_coef)]
    ids = []
    start = 0
    for v, _ in groups[:-1]:
        ids.append(rows_of[start : start + v.shape[0]])
        start += v.shape[0]
    ids.append(np.arange(n, n_pad))
    out_v, out_c = [], []
    order_pad = np.empty(n_pad, np.int64)
    row0 = 0
    for c in classes:
        parts_v, parts_c, parts_id = [], [], []
        for (v, cf), vid in zip(groups, ids):
            if v.shape[0] and width_class(v.shape[1]) == c:
                vv = np.where(v >= n, n_pad, v) if v is not d_verts else v  # real padding (n) → the zero row
                parts_v.append(np.pad(vv, ((0, 0), (0, c - v.shape[1])), constant_values=n_pad))
                parts_c.append(np.pad(cf, ((0, 0), (0, c - v.shape[1]), (0, 0))))
                parts_id.append(vid)
        vb = np.concatenate(parts_v) if parts_v else np.zeros((0, c), np.int64)
        cb = np.concatenate(parts_c) if parts_c else np.zeros((0, c, 3))
        vid = np.concatenate(parts_id) if parts_id else np.zeros(0, np.int64)
        rows = bucket_size(vb.shape[0], ratio, rows_floor)
        order_pad[vid] = row0 + np.arange(vid.size)
        out_v.append(np.pad(vb, ((0, rows - vb.shape[0]), (0, 0)), constant_values=n_pad))
        out_c.append(np.pad(cb, ((0, rows - vb.shape[0]), (0, 0), (0, 0))))
        row0 += rows
    return out_v, out_c, order_pad


def pad_rest_geometry(rest, n_pad: int, t_pad: int, ratio: float = BUCKET_RATIO, rows_floor: int = BUCKET_ROWS_FLOOR):
    """``rest`` padded to ``n_pad`` vertices and ``t_pad`` tets of zero weight (the module docstring).

    Functions of (rest, y) give the same sums as on ``rest`` to round-off when the first ``n`` rows of the
    padded ``y`` are the real points and rows ``n … n+3`` a positive tet (e.g. :func:`dummy_points`).

    **Arguments:**

    - `rest`: a :class:`~voldist_jax.core.RestGeometry` of `n` vertices and `t` tets (with or without rings).
    - `n_pad`, `t_pad`: the padded counts, `n_pad ≥ n + 4`, `t_pad ≥ t`.
    - `ratio`, `rows_floor`: the ladder of the ring classes' row counts (:func:`pad_rings`).

    **Returns:** a :class:`~voldist_jax.core.RestGeometry` of the same dtypes, `n_vertices = n_pad`, its
    arrays placed on the default device from NumPy (no program compiled).
    """
    import jax

    from ._rings import VertexRings

    n, t = rest.n_vertices, rest.n_tets
    if n_pad < n + 4 or t_pad < t:
        raise ValueError(f"pad_rest_geometry needs n_pad >= n + 4 and t_pad >= t, got {n}→{n_pad}, {t}→{t_pad}")
    k = t_pad - t
    fdt, idt = np.dtype(rest.grads.dtype), np.dtype(rest.tets.dtype)

    def cat(a, extra, dtype):
        return jax.device_put(np.concatenate([np.asarray(a), np.asarray(extra, dtype)]).astype(dtype))

    zeros_t = np.zeros(k, fdt)
    rings = None
    if rest.rings is not None:
        v, c, o = pad_rings(rest.rings.verts, rest.rings.coef, rest.rings.order, n, n_pad, ratio, rows_floor)
        rdt, ridt = np.dtype(rest.rings.coef[0].dtype), np.dtype(rest.rings.order.dtype)
        rings = VertexRings(
            tuple(jax.device_put(x.astype(ridt)) for x in v),
            tuple(jax.device_put(x.astype(rdt)) for x in c),
            jax.device_put(o.astype(ridt)),
        )
    return type(rest)(  # a RestGeometry (its class from the argument: _jacobian imports this module)
        tets=cat(rest.tets, np.broadcast_to(np.arange(n, n + 4), (k, 4)), idt),
        grads=cat(rest.grads, np.broadcast_to(DUMMY_GRADS, (k, 4, 3)), fdt),
        volumes=cat(rest.volumes, zeros_t, fdt),
        w_volume=cat(rest.w_volume, np.zeros((k, 4)), fdt),
        w_uniform=cat(rest.w_uniform, np.zeros((k, 4)), fdt),
        cell_volumes=cat(rest.cell_volumes, np.zeros(n_pad - n), fdt),
        is_boundary=cat(rest.is_boundary, np.zeros(n_pad - n, bool), np.dtype(bool)),
        n_vertices=n_pad,
        rings=rings,
    )
