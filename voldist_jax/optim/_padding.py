"""The optimizer's problem padded to size buckets (:mod:`voldist_jax.core._buckets`): one compiled program per
bucket, not per mesh.

:func:`optimize_map <voldist_jax.optim.optimize_map>` (``pad_buckets``, with a held, free or sliding boundary) pads
the rest geometry (:func:`~voldist_jax.core.pad_rest_geometry`), the image points and the variables: the
``m`` movable vertices become ``m_pad`` variables, the extra ones spare padding vertices that belong to no
tet and no ring, so their gradient is exactly 0 and no step moves them (L-BFGS's directions are 0 there;
in the Newton system they are unknowns with an identity block and a zero right-hand side). With a sliding
boundary (``boundary='sphere'``) the ``b`` boundary variables become ``b_pad`` the same way (spare vertices
of their own, on the sphere at ``center + r e₁``), and the cone test's boundary triangles are padded with
degenerate ones (:func:`pad_faces`), which the test leaves out as folded. The Newton
system's element groups are padded the same way (:func:`newton_parts_padded`): only the traced shapes
matter, the sparse solve runs on the host.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from ..core import BUCKET_ROWS_FLOOR, RestGeometry, bucket_size, dummy_points, width_class, width_classes
from .newton import ElementGroup, Elements, NewtonSystem, tet_group, vertex_groups


@dataclasses.dataclass(frozen=True)
class Layout:
    """The real and the padded sizes of one run: `n` vertices, `t` tets, `m` movable vertices and `b`
    sliding boundary vertices (0 without a sliding boundary).

    Vertices `n … n+3` are the dummy tet; `spare` (`m_pad − m` vertices from `n + 4`) are the padding
    movable variables' vertices, `spare_b` (`b_pad − b` vertices after them) the padding boundary variables'.
    """

    n: int
    t: int
    m: int
    n_pad: int
    t_pad: int
    m_pad: int
    b: int = 0
    b_pad: int = 0

    @property
    def spare(self) -> np.ndarray:
        return np.arange(self.n + 4, self.n + 4 + self.m_pad - self.m)

    @property
    def spare_b(self) -> np.ndarray:
        s = self.n + 4 + self.m_pad - self.m
        return np.arange(s, s + self.b_pad - self.b)

    @property
    def shapes(self) -> tuple[int, int, int, int]:
        """(n_pad, t_pad, m_pad, b_pad): what the compiled programs see (with the rings' classes)."""
        return self.n_pad, self.t_pad, self.m_pad, self.b_pad


def layout(n: int, t: int, m: int, b: int = 0) -> Layout:
    """The bucket of a mesh of `n` vertices and `t` tets with `m` movable vertices and `b` sliding boundary
    vertices (:func:`bucket_size`; no boundary variables where `b` is 0)."""
    m_pad, b_pad = bucket_size(m), (bucket_size(b) if b else 0)
    return Layout(n, t, m, bucket_size(n + 4 + m_pad - m + b_pad - b), bucket_size(t), m_pad, b, b_pad)


def pad_points(y, lay: Layout | None, scale: float = 1.0) -> np.ndarray:
    """Image points `(n, 3)` padded to `(n_pad, 3)` (NumPy): the dummy tet's image with Jacobian `scale · I`,
    zeros for the rest; `y` itself without a layout."""
    y = np.asarray(y, np.float64)
    if lay is None:
        return y
    return np.concatenate([y, dummy_points(scale), np.zeros((lay.n_pad - lay.n - 4, 3))])


def pad_free(free: np.ndarray, lay: Layout | None) -> np.ndarray:
    """The movable vertex ids, then the spare ones."""
    return free if lay is None else np.concatenate([free, lay.spare])


def pad_bnd(bnd: np.ndarray, lay: Layout | None) -> np.ndarray:
    """The sliding boundary vertex ids, then the spare ones."""
    return bnd if lay is None else np.concatenate([bnd, lay.spare_b])


def pad_faces(faces: np.ndarray, lay: Layout | None) -> np.ndarray:
    """Boundary triangles `(f, 3)` padded up the ladder with degenerate ones `(n, n, n)` (the dummy tet's first
    corner): their cone tets are flat, which the cone test leaves out as folded."""
    if lay is None:
        return faces
    f = bucket_size(faces.shape[0])
    return np.concatenate([faces, np.full((f - faces.shape[0], 3), lay.n, faces.dtype)])


def pad_mask(mask: np.ndarray, lay: Layout | None, n: int | None = None) -> np.ndarray:
    """A per-vertex bool mask `(n,)` padded with False to `(n_pad,)`."""
    if lay is None:
        return mask
    return np.concatenate([mask, np.zeros(lay.n_pad - (lay.n if n is None else n), bool)])


def pad_variables(x: dict, lay: Layout, padded: dict) -> dict:
    """Real variables `{"movable": (m, 3)[, "boundary": (b, 3)]}` back to padded ones, the spare rows as in
    the padded variables ``padded``."""
    out = {}
    for k, real in (("movable", lay.m), ("boundary", lay.b)):
        if k in x:
            rows = np.asarray(padded[k])[real:]
            out[k] = jax.device_put(np.concatenate([np.asarray(x[k], np.float64), rows]))
    return out


def _pad_group(g: ElementGroup, rows: int, n_pad: int, n_blocks: int, width: int | None = None) -> ElementGroup:
    """``g`` with `rows` elements (the extra ones: the zero row `n_pad`, coefficient 0, the dump block) and,
    if given, `width` vertices each."""
    verts, grads, coef, block = (np.asarray(a) for a in (g.verts, g.grads, g.coef, g.block))
    e, m = verts.shape
    w = m if width is None else width
    pe, pw = rows - e, w - m
    block = np.pad(block, ((0, 0), (0, pw), (0, pw)), constant_values=n_blocks)
    return ElementGroup(
        jax.device_put(np.pad(verts, ((0, pe), (0, pw)), constant_values=n_pad)),
        jax.device_put(np.pad(grads, ((0, pe), (0, pw), (0, 0)))),
        jax.device_put(np.pad(coef, (0, pe))),
        jax.device_put(np.pad(block, ((0, pe), (0, 0), (0, 0)), constant_values=n_blocks)),
    )


def _widen(verts: np.ndarray, extra: int, fill: int) -> np.ndarray:
    return np.pad(verts, ((0, 0), (0, extra)), constant_values=fill)


def _classes(groups: list[Elements], n: int, n_pad: int) -> list[Elements]:
    """Vertex element groups merged into the ring-width classes (every class up to the widest present),
    the padding entries (vertex `n`) moved to the zero row `n_pad`."""
    widest = max([g.verts.shape[1] for g in groups] + [8])
    out = []
    for c in width_classes(widest):
        mine = [g for g in groups if width_class(g.verts.shape[1]) == c and g.verts.shape[0]]
        if not mine:
            out.append(Elements(np.zeros((0, c), np.int64), np.zeros((0, c, 3)), np.zeros(0), np.zeros(0, np.int64)))
            continue
        pw = [c - g.verts.shape[1] for g in mine]
        out.append(
            Elements(
                np.concatenate([_widen(np.where(g.verts >= n, n_pad, g.verts), p, n_pad) for g, p in zip(mine, pw)]),
                np.concatenate([np.pad(g.grads, ((0, 0), (0, p), (0, 0))) for g, p in zip(mine, pw)]),
                np.concatenate([g.coef for g in mine]),
                np.concatenate([g.ids for g in mine]),
            )
        )
    return out


def newton_parts_padded(rest: RestGeometry, lay: Layout, level: str, args, free: np.ndarray, hessian: str = "full"):
    """:func:`~voldist_jax.optim.newton.newton_parts` of the real mesh ``rest``, its element groups padded to
    the bucket of ``lay`` (the tets to `t_pad`, the vertex rings in width classes, each class's rows up the
    ladder), the spare variables unknowns of their own.

    **Arguments:** `rest`, the real mesh's :class:`~voldist_jax.core.RestGeometry`; `lay`, the run's
    :class:`Layout`; `level`, `args` (padded masks) and `hessian` as
    :func:`~voldist_jax.optim.newton.newton_parts`; `free`, the padded unknowns in order: the movable
    vertices and their spare ones (`m_pad`), then with a sliding boundary the boundary vertices and theirs
    (`b_pad`).

    **Returns:** `(system, seconds, spare_diag)`: the :class:`~voldist_jax.optim.newton.NewtonSystem`
    (`n_free = m_pad + b_pad`), the seconds its pattern took, and the ids of the spare unknowns' diagonal
    blocks (the Hessian has none there: set them to the identity).
    """
    n, t = lay.n, lay.t
    keep_t = None if args.keep_t is None else np.asarray(args.keep_t)[:t]
    keep_v = None if args.keep_v is None else np.asarray(args.keep_v)[:n]
    groups: list[Elements] = []
    proxy = hessian == "tet"
    tets = level in ("tet", "both") or proxy
    if tets:
        w = np.asarray(rest.volumes, np.float64) * (1.0 if keep_t is None else keep_t)
        terms = 2.0 if (proxy and level == "both") else 1.0
        groups.append(tet_group(rest, terms * w / w.sum()))
    if level in ("vertex", "both") and not proxy:
        w = np.asarray(rest.cell_volumes, np.float64) * (1.0 if keep_v is None else keep_v)
        groups += _classes(vertex_groups(rest, w / w.sum()), n, lay.n_pad)
    spare = np.concatenate([lay.spare, lay.spare_b])
    # the spare unknowns: one-vertex elements of weight 0, for their diagonal blocks in the pattern only
    groups.append(Elements(spare[:, None], np.zeros((spare.size, 1, 3)), np.zeros(spare.size), spare))
    t0 = time.perf_counter()
    system = NewtonSystem(lay.n_pad, free, groups)
    seconds = time.perf_counter() - t0
    padded = []
    for i, g in enumerate(system.groups[:-1]):
        rows = lay.t_pad if (tets and i == 0) else bucket_size(g.verts.shape[0], floor=BUCKET_ROWS_FLOOR)
        padded.append(_pad_group(g, rows, lay.n_pad, system.n_blocks))
    system.groups = padded
    is_spare = np.isin(free, spare)
    spare_diag = np.flatnonzero((system.block_rows == system.block_cols) & is_spare[system.block_rows])
    return system, seconds, spare_diag
