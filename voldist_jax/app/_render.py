"""Paper-style pictures of a map, headless: the boundary coloured by a distortion field, and cross sections.

:func:`render_map` draws, for a source tet mesh and its image points,

- ``boundary``: the boundary surface of the source and of the image side by side, each face coloured by
  the field of its tet (K by default; C, H, σ1, σ3, det), on one log colour scale;
- ``section``: the tets cut by a plane (paper Fig. 4e–4h): the source clipped at the plane, its cut face
  coloured per tet, and beside it the image of the same tets and of the same cut (the piecewise-linear
  map's image of the planar section, a curved surface);
- ``overview``: both rows in one picture.

Every picture has a log colour bar naming the field and the paper's equation, and a caption line (tets,
K̄, max K, C̄, inverted). Inverted tets get a colour of their own (magenta) and a ring around their
projected position, so that a few of them cannot hide. The camera is fixed by the geometry: the same
mesh gives the same picture.

Backends: polyscope through EGL (headless OpenGL, Mesa works), else matplotlib (a planar slice drawn
with ``tripcolor``, and the boundary by depth-sorted triangles). ``backend="auto"`` (or the environment
variable ``VOLDIST_RENDER_BACKEND``: ``auto``, ``egl``, ``matplotlib``) picks; the result says which.
"""

from __future__ import annotations

import dataclasses
import io
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .._errors import VoldistError
from ..core import TET_FACES, TetMesh

# field name → (label, the paper's equation or None, key in distortion_fields, column of sigma_t or None)
FIELDS: dict[str, tuple[str, str | None, str, int | None]] = {
    "K": ("K, qc dilatation", "Eq. 8", "K_t", None),
    "C": ("C, qi dilatation", "Eq. 9", "C_t", None),
    "H": ("H, condition number", "Eq. 7", "H_t", None),
    "sigma1": ("σ1, largest singular value", None, "sigma_t", 0),
    "sigma3": ("σ3, smallest singular value", None, "sigma_t", 2),
    "det": ("det, volume ratio", "Eq. 17", "det_t", None),
}
FIGURES = ("boundary", "section", "overview")
BACKENDS = ("auto", "egl", "matplotlib")
INVERTED_RGB = (1.0, 0.0, 1.0)  # magenta: outside the viridis colour map
CMAP = "viridis"
FOV_DEG = 30.0
BOUNDARY_VIEW = np.array([1.0, -1.7, 0.9])  # from the front right, above (z up)


def field_label(field: str) -> str:
    """``'K'`` → ``'K, qc dilatation (Eq. 8)'``."""
    name, eq, *_ = FIELDS[field]
    return f"{name} ({eq})" if eq else name


def tet_values(fields: dict, field: str) -> np.ndarray:
    """The per-tet values of ``field`` from a :func:`~voldist_jax.core._stats.distortion_fields` result."""
    if field not in FIELDS:
        raise VoldistError(f"unknown field {field!r}; known: {', '.join(FIELDS)}")
    _, _, key, col = FIELDS[field]
    v = np.asarray(fields[key], dtype=float)
    return v[:, col] if col is not None else v


def render_paths(out_dir, prefix: str = "", fields: Sequence[str] = ("K",)) -> dict[str, Path]:
    """The files :func:`render_map` writes: ``{prefix}{figure}_{field}.png`` for each figure and field,
    keyed ``'{figure}_{field}'``."""
    d = Path(out_dir)
    return {f"{fig}_{f}": d / f"{prefix}{fig}_{f}.png" for f in fields for fig in FIGURES}


# ------------------------------------------------------------------------------------------- geometry
def boundary_faces_with_tets(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boundary triangles (outward for positive tets) and the tet each belongs to."""
    faces = tets[:, TET_FACES].reshape(-1, 3)
    _, inv, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    keep = np.flatnonzero(counts[inv.ravel()] == 1)
    return faces[keep], keep // 4


@dataclasses.dataclass
class Cut:
    """Triangles and quads whose corners are points on mesh edges: corner = (1 - t)·x[i] + t·x[j].

    Arrays are ``(k, 4)``; a triangle repeats its third corner. The same corners in the image points give
    the image of the same surface (the map is linear on each tet).
    """

    i: np.ndarray  # (k, 4) vertex ids
    j: np.ndarray
    t: np.ndarray  # (k, 4) weights
    tet: np.ndarray  # (k,) the tet each polygon lies in

    def corners(self, points: np.ndarray) -> np.ndarray:
        """(k, 4, 3) polygon corners in ``points`` (source or image)."""
        p = np.asarray(points, dtype=float)
        return (1.0 - self.t)[..., None] * p[self.i] + self.t[..., None] * p[self.j]

    def centers(self, points: np.ndarray) -> np.ndarray:
        """(k, 3) the mean of each polygon's distinct corners."""
        c = self.corners(points)
        tri = (self.i[:, 3] == self.i[:, 2]) & (self.j[:, 3] == self.j[:, 2])
        return np.where(tri[:, None], c[:, :3].mean(1), c.mean(1))

    @staticmethod
    def join(parts: Sequence[Cut]) -> Cut:
        return Cut(*(np.concatenate([getattr(c, k) for c in parts]) for k in ("i", "j", "t", "tet")))


def _edge_points(d, a, b):
    """Weights t of the points with d = 0 on edges (a, b), a on the negative side (t = 0 where a = b)."""
    da, db = d[a], d[b]
    den = np.where(a == b, 1.0, da - db)
    return np.where(a == b, 0.0, da / den)


def _cut(d, corners, rows) -> Cut:
    a = np.stack([p for p, _ in corners], 1)
    b = np.stack([q for _, q in corners], 1)
    return Cut(a, b, _edge_points(d, a, b), rows)


def plane_section(points, tets, axis: int, offset: float) -> Cut:
    """The planar section {x_axis = offset} of every tet with vertices on both sides (a triangle or a quad);
    vertices on the plane count as the positive side, so a face in the plane is drawn once."""
    d = np.asarray(points, dtype=float)[:, axis] - offset
    neg = d[tets] < 0
    k = neg.sum(1)
    parts = [_cut(d, [(np.zeros(0, np.int64),) * 2] * 4, np.zeros(0, np.int64))]
    for n_neg, pairs in (
        (1, [(0, 1), (0, 2), (0, 3), (0, 3)]),
        (3, [(0, 3), (1, 3), (2, 3), (2, 3)]),
        (2, [(0, 2), (0, 3), (1, 3), (1, 2)]),
    ):
        sel = np.flatnonzero(k == n_neg)
        order = np.argsort(~neg[sel], axis=1, kind="stable")  # negative vertices first
        vs = np.take_along_axis(tets[sel], order, axis=1)
        parts.append(_cut(d, [(vs[:, p], vs[:, q]) for p, q in pairs], sel))
    return Cut.join(parts)


def clip_faces(points, faces, face_tets, axis: int, offset: float) -> Cut:
    """The parts of ``faces`` with x_axis < offset (orientation kept)."""
    d = np.asarray(points, dtype=float)[:, axis] - offset
    inside = d[faces] < 0
    m = inside.sum(1)
    f3 = faces[m == 3]
    parts = [_cut(d, [(f3[:, c], f3[:, c]) for c in (0, 1, 2, 2)], face_tets[m == 3])]
    for n_in, lone in ((1, True), (2, False)):
        sel = np.flatnonzero(m == n_in)
        r = np.argmax(inside[sel] == lone, axis=1)  # the lone inside (m=1) or outside (m=2) corner
        f = np.stack([faces[sel, (r + s) % 3] for s in range(3)], 1)  # rotated: that corner first
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        if n_in == 1:  # a in: a, ab, ac
            parts.append(_cut(d, [(a, a), (a, b), (a, c), (a, c)], face_tets[sel]))
        else:  # a out, b c in: b, c, ca, ab
            parts.append(_cut(d, [(b, b), (c, c), (c, a), (b, a)], face_tets[sel]))
    return Cut.join(parts)


def worst_plane(mesh: TetMesh, values: np.ndarray, inverted: np.ndarray, field: str) -> tuple[int, np.ndarray]:
    """The default section: the center of the worst tets (the inverted ones if any, else the top 0.5% by the
    field, at most 50) and the axis along which they spread least (the plane x_axis = center[axis])."""
    cen = mesh.points[mesh.tets].mean(1)
    if inverted.any():
        worst = np.flatnonzero(inverted)
    else:
        low = field in ("sigma3", "det")  # the worst are the smallest
        v = np.where(np.isfinite(values), values, -np.inf if low else np.inf)
        worst = np.argsort(v if low else -v, kind="stable")[: max(1, min(50, mesh.n_tets // 200))]
    ext = np.ptp(mesh.points, axis=0)
    spread = cen[worst].std(0) / np.where(ext > 0, ext, 1.0)
    return int(np.argmin(np.round(spread, 6))), cen[worst].mean(0)


# --------------------------------------------------------------------------------------------- camera
@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera (vertical field of view ``fov`` degrees) looking from ``eye`` along ``forward``."""

    eye: np.ndarray
    forward: np.ndarray
    up: np.ndarray
    width: int
    height: int
    fov: float = FOV_DEG

    @property
    def right(self) -> np.ndarray:
        r = np.cross(self.forward, self.up)
        return r / np.linalg.norm(r)

    @property
    def true_up(self) -> np.ndarray:
        return np.cross(self.right, self.forward)

    def project(self, points) -> np.ndarray:
        """(n, 2) pixel coordinates (x right, y down; pixel (i, j) covers [i, i+1) × [j, j+1))."""
        d = np.asarray(points, dtype=float).reshape(-1, 3) - self.eye
        z = d @ self.forward
        t = np.tan(np.radians(self.fov) / 2)
        xn = (d @ self.right) / (z * t * self.width / self.height)
        yn = (d @ self.true_up) / (z * t)
        return np.c_[(xn + 1) / 2 * self.width, (1 - yn) / 2 * self.height]

    def depth(self, points) -> np.ndarray:
        return (np.asarray(points, dtype=float).reshape(-1, 3) - self.eye) @ self.forward


def frame(points, direction, up, width: int, height: int, keep_side: tuple[int, float] | None = None) -> Camera:
    """A camera looking at ``points`` from ``direction`` (from the target towards the eye), all of them in view.

    ``keep_side=(axis, offset)`` puts the eye on the side x_axis > offset (to look at a section's cut face).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = p.min(0), p.max(0)
    c = (lo + hi) / 2
    r = max(float(np.linalg.norm(p - c, axis=1).max()), 1e-12)
    half = np.arctan(np.tan(np.radians(FOV_DEG) / 2) * min(1.0, width / height))
    dist = 1.06 * r / np.sin(half)
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    if keep_side is not None:
        ax, off = keep_side
        if u[ax] > 0 and c[ax] + dist * u[ax] <= off + 0.05 * r:
            dist = (off + 0.05 * r - c[ax]) / u[ax]
    return Camera(c + dist * u, -u, np.asarray(up, dtype=float), width, height)


def section_view(axis: int) -> tuple[np.ndarray, np.ndarray]:
    """View direction and up vector of a section along ``axis``: mostly along +axis, a little aside and above."""
    up = np.eye(3)[1] if axis == 2 else np.eye(3)[2]
    n = np.eye(3)[axis]
    side = np.cross(up, n)
    return n + 0.55 * side + 0.45 * up, up


# ------------------------------------------------------------------------------------------ colouring
def colour_norm(values: np.ndarray, ok: np.ndarray) -> tuple[float, float, bool]:
    """The log colour range over the tets that are not inverted (finite, > 0): (min, top, capped).

    The top is the maximum, unless that is more than 10 times the 99th percentile (a long tail of nearly
    flat tets): then the 99th percentile, and the colour bar says the colours are capped there.
    """
    v = values[ok & np.isfinite(values) & (values > 0)]
    if v.size == 0:
        return 1.0, 1.001, False
    lo, hi, p99 = float(v.min()), float(v.max()), float(np.percentile(v, 99))
    capped = hi > 10 * p99 and p99 > lo
    top = p99 if capped else hi
    return lo, (top if top > lo * (1 + 1e-9) else lo * 1.001), capped


def tet_colours(values, inverted, vmin: float, vmax: float) -> np.ndarray:
    """(m, 3) RGB in [0, 1]: viridis on log(value) over [vmin, vmax]; inverted tets magenta."""
    import matplotlib

    cmap = matplotlib.colormaps[CMAP]
    v = np.clip(np.where(np.isfinite(values) & (values > 0), values, vmax), vmin, vmax)
    s = (np.log(v) - np.log(vmin)) / (np.log(vmax) - np.log(vmin))
    rgb = cmap(s)[:, :3]
    rgb[inverted] = INVERTED_RGB
    return rgb


@dataclasses.dataclass
class Panel:
    """One view: its pixels, its title, how world points project into it, and the points to ring."""

    title: str
    rgb: np.ndarray  # (h, w, 3) uint8
    project: Callable[[np.ndarray], np.ndarray]
    marks: np.ndarray  # (k, 3) world positions of the inverted tets shown here


@dataclasses.dataclass
class RenderResult:
    """What :func:`render_map` drew: PNG bytes (and paths, if written), the backend, the plane, the scale.

    ``layout[figure][panel]`` is the panel's top-left pixel in that PNG; :meth:`pixel` projects world
    points of a panel (source points for ``source_*``, image points for ``image_*``) to PNG pixels.

    **Fields:**

    - `backend`: the backend that drew it, ``egl`` (polyscope) or ``matplotlib``.
    - `field`: the field coloured, a key of :data:`FIELDS`.
    - `axis`, `offset`: the section plane x_axis = offset (`axis` 0, 1 or 2).
    - `vmin`, `vmax`: the log colour range of the field (see :func:`colour_norm`).
    - `capped`: `vmax` is the 99th percentile, not the maximum (a long tail).
    - `caption`: the caption under the figures (the measures, the plane, the backend).
    - `png`: figure (``boundary``, ``section``, ``overview``) → its PNG bytes.
    - `size`: figure → `(width, height)` in pixels.
    - `layout`: figure → panel → the panel's top-left pixel `(x, y)` in that figure.
    - `panels`: panel (``source_boundary``, ``image_boundary``, ``source_section``, ``image_section``) → its
      ``Panel`` (pixels `(h, w, 3)` uint8, projection, marked points).
    - `paths`: ``'{figure}_{field}'`` → the file written (empty without `out_dir`).
    """

    backend: str
    field: str
    axis: int
    offset: float
    vmin: float
    vmax: float
    capped: bool  # vmax is the 99th percentile, not the maximum (a long tail)
    caption: str
    png: dict[str, bytes]
    size: dict[str, tuple[int, int]]  # figure → (width, height)
    layout: dict[str, dict[str, tuple[int, int]]]
    panels: dict[str, Panel]
    paths: dict[str, Path] = dataclasses.field(default_factory=dict)

    def pixel(self, figure: str, panel: str, points) -> np.ndarray:
        """Project world ``points``, shape `(k, 3)`, of ``panel`` to pixels `(k, 2)` float of ``figure``'s PNG."""
        x0, y0 = self.layout[figure][panel]
        return self.panels[panel].project(np.asarray(points, dtype=float)) + np.array([x0, y0])


# ------------------------------------------------------------------------------------------- backends
_EGL: list[bool] = []  # the probe's answer, once per process


def egl_available() -> bool:
    """Whether polyscope imports and opens a headless EGL context (probed once, in a child process)."""
    if not _EGL:
        import subprocess
        import sys

        code = (
            "import polyscope as ps; ps.set_use_prefs_file(False); ps.set_verbosity(0); "
            "ps.set_allow_headless_backends(True); "
            "ps.init('openGL3_egl'); print('ok')"
        )
        try:
            r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
            _EGL.append(r.returncode == 0 and r.stdout.strip().endswith("ok"))
        except (OSError, subprocess.TimeoutExpired):
            _EGL.append(False)
    return _EGL[0]


def choose_backend(backend: str | None = None) -> str:
    """``'egl'`` or ``'matplotlib'``: the argument, else ``$VOLDIST_RENDER_BACKEND``, else auto (EGL if it works)."""
    b = backend or os.environ.get("VOLDIST_RENDER_BACKEND") or "auto"
    if b not in BACKENDS:
        raise VoldistError(f"render backend must be one of {', '.join(BACKENDS)}, got {b!r}")
    if b == "egl" and not egl_available():
        raise VoldistError(
            "render backend 'egl' needs polyscope and a headless EGL driver (pip install 'voldist_jax[view]'; "
            "on Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri); backend 'matplotlib' needs neither"
        )
    if b == "auto":
        return "egl" if egl_available() else "matplotlib"
    return b


_PS_READY: list[bool] = []


def _polyscope():
    import polyscope as ps

    if not _PS_READY:
        ps.set_use_prefs_file(False)  # no imgui.ini / .polyscope.ini in the working folder
        ps.set_verbosity(0)
        ps.set_allow_headless_backends(True)
        ps.init("openGL3_egl")
        ps.set_ground_plane_mode("none")
        ps.set_background_color((1.0, 1.0, 1.0))
        ps.set_SSAA_factor(2)
        _PS_READY.append(True)
    return ps


def shade(polys: np.ndarray, cam: Camera, rgb: np.ndarray) -> np.ndarray:
    """Face colours dimmed by how obliquely the camera sees each face (a head light: 50% at grazing)."""
    n = np.cross(polys[:, 1] - polys[:, 0], polys[:, 2] - polys[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return np.clip(rgb * (0.5 + 0.5 * np.abs(n @ cam.forward))[:, None], 0.0, 1.0)


def egl_panel(cam: Camera, polys: np.ndarray, rgb: np.ndarray, edges: bool) -> np.ndarray:
    """Draw polygons ``(k, 4, 3)`` with face colours, unlit (``rgb`` is what shows), through polyscope (EGL);
    returns (h, w, 3) uint8."""
    ps = _polyscope()
    ps.remove_all_structures()
    ps.set_window_size(cam.width, cam.height)
    verts = polys.reshape(-1, 3)
    m = ps.register_surface_mesh("map", verts, np.arange(len(verts)).reshape(-1, 4), smooth_shade=False)
    m.add_color_quantity("field", rgb, defined_on="faces", enabled=True)
    m.set_material("flat")
    m.set_back_face_policy("identical")
    if edges:
        m.set_edge_width(1.0)
        m.set_edge_color((0.12, 0.12, 0.12))
    params = ps.CameraParameters(
        ps.CameraIntrinsics(fov_vertical_deg=cam.fov, aspect=cam.width / cam.height),
        ps.CameraExtrinsics(root=cam.eye, look_dir=cam.forward, up_dir=cam.up),
    )
    ps.set_view_camera_parameters(params)
    buf = ps.screenshot_to_buffer(transparent_bg=False)
    ps.remove_all_structures()
    return np.ascontiguousarray(buf[..., :3])


# ---------------------------------------------------------------------------------------- composition
def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.4g}"


def caption_line(summary: dict) -> str:
    """``'6144 tets · K̄ 1.23 · max K 4.56 · C̄ 1.1 · inverted 0'`` from a measurement summary."""
    return (
        f"{summary['n_tets']} tets · K̄ {_fmt(summary.get('K_mean'))} · max K {_fmt(summary.get('K_max'))} · "
        f"C̄ {_fmt(summary.get('C_mean'))} · inverted {summary['n_inverted']}"
    )


def ring_clusters(xy: np.ndarray, box: tuple[int, int, int, int], near: float = 36.0, gap: float = 9.0):
    """Rings around groups of marked pixels (points within ``near`` px of a group's first point join it):
    (center, radius) pairs, each ring ``gap`` px outside its farthest member, so no ring covers a member."""
    x0, y0, w, h = box
    xy = xy[(xy[:, 0] >= x0) & (xy[:, 0] < x0 + w) & (xy[:, 1] >= y0) & (xy[:, 1] < y0 + h)]
    out: list[tuple[tuple[float, float], float]] = []
    free = np.ones(len(xy), bool)
    while free.any() and len(out) < 100:  # greedy: the first free point and the free points near it
        a = int(np.flatnonzero(free)[0])
        grp = free & (np.linalg.norm(xy - xy[a], axis=1) < near)
        free &= ~grp
        pts = xy[grp]
        c = pts.mean(0)
        out.append(((float(c[0]), float(c[1])), float(np.linalg.norm(pts - c, axis=1).max()) + gap))
    return out


def compose(
    grid: list[list[tuple[str, Panel]]], title: str, caption: str, field: str, vmin, vmax, n_inverted, capped=False
):
    """Panels in rows (exact pixels, no resampling), rings at the inverted tets, a log colour bar, a caption.

    Returns (PNG bytes, (width, height), {panel name: top-left pixel}).
    """
    from ._plots import headless_pyplot

    plt = headless_pyplot()
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Circle, Patch

    h, w = grid[0][0][1].rgb.shape[:2]
    pad, top, head, bottom, bar = 10, 40, 24, 56, 150
    ncol, nrow = max(len(r) for r in grid), len(grid)
    fw, fh = max(pad + ncol * (w + pad) + bar, 660), top + nrow * (head + h + pad) + bottom
    fig = plt.figure(figsize=(fw / 100, fh / 100), dpi=100)
    over = fig.add_axes((0, 0, 1, 1))
    over.set_xlim(0, fw)
    over.set_ylim(fh, 0)
    over.axis("off")
    over.set_zorder(3)
    layout = {}
    for r, row in enumerate(grid):
        for c, (name, p) in enumerate(row):
            x0, y0 = pad + c * (w + pad), top + r * (head + h + pad) + head
            fig.figimage(p.rgb, xo=x0, yo=fh - y0 - h, origin="upper", zorder=1)
            layout[name] = (x0, y0)
            over.text(x0 + w / 2, y0 - 6, p.title, ha="center", va="bottom", fontsize=10)
            if len(p.marks):
                for (cx0, cy0), rad in ring_clusters(p.project(p.marks) + np.array([x0, y0]), (x0, y0, w, h)):
                    for colour, lw in (("black", 2.6), (INVERTED_RGB, 1.3)):
                        over.add_patch(Circle((cx0, cy0), rad, fill=False, edgecolor=colour, linewidth=lw))
    over.text(fw / 2, 8, title, ha="center", va="top", fontsize=12, weight="bold")
    over.text(pad, fh - 10, caption, ha="left", va="bottom", fontsize=10, linespacing=1.5)
    cx = pad + ncol * (w + pad) + 12
    cb_top, cb_h = top + head, nrow * (head + h + pad) - head - pad - 40
    cax = fig.add_axes((cx / fw, 1 - (cb_top + cb_h) / fh, 22 / fw, cb_h / fh))
    sm = ScalarMappable(norm=LogNorm(vmin=vmin, vmax=vmax), cmap=CMAP)
    cb = fig.colorbar(sm, cax=cax, extend="max" if capped else "neither")
    cap = f"; ≥ {vmax:.3g} (p99) in the top colour" if capped else ""
    cb.set_label(field_label(field) + ", log scale" + cap, fontsize=10)
    fig.legend(
        [Patch(facecolor=INVERTED_RGB, edgecolor="black")],
        [f"inverted ({n_inverted})"],
        loc="lower left",
        bbox_to_anchor=((cx - 6) / fw, (bottom + 4) / fh),
        fontsize=9,
        frameon=False,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue(), (fw, fh), layout


# ------------------------------------------------------------------------------------------ the verb
def render_map(
    mesh: TetMesh,
    image,
    out_dir=None,
    prefix: str = "",
    field: str = "K",
    axis: int | None = None,
    offset: float | None = None,
    backend: str | None = None,
    measurement=None,
    title: str | None = None,
    labels: tuple[str, str] = ("source", "image"),
    size: int = 420,
    log: Callable[[str], None] | None = None,
) -> RenderResult:
    """Draw the boundary, section and overview figures of the map ``mesh.points[v] ↦ image[v]``.

    ``axis`` (0, 1, 2) and ``offset`` choose the section plane x_axis = offset; by default it passes through
    the center of the worst tets (:func:`worst_plane`). ``measurement`` (of this map) saves measuring it
    again. With ``out_dir`` the PNGs are written atomically to :func:`render_paths`; either way the bytes
    are in the result. ``log`` receives one line naming the backend used.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices).
    - `image`: the image points, shape `(n, 3)`, float.
    - `out_dir`: the folder to write the PNGs to (None: write nothing).
    - `prefix`: prepended to each file name (see :func:`render_paths`).
    - `field`: the field to colour by, a key of :data:`FIELDS` (default ``K``).
    - `axis`: the section plane's normal axis, 0, 1 or 2 (None: from :func:`worst_plane`).
    - `offset`: where the plane cuts that axis, strictly inside the mesh (None: from :func:`worst_plane`).
    - `backend`: ``egl``, ``matplotlib`` or ``auto`` (None: see :func:`choose_backend`).
    - `measurement`: the :class:`~voldist_jax.core.Measurement` of this map (None: measure it).
    - `title`: the figures' heading (None: the mesh's name and the field).
    - `labels`: the names of the two sides, `(source, image)`.
    - `size`: each panel's width and height in pixels, at least 64.
    - `log`: a line callback (None: silent).

    **Returns:** the :class:`RenderResult`.

    **Raises:** :class:`~voldist_jax.VoldistError` for an unknown field, a bad axis, offset or size, or a
    plane that misses the mesh.
    """
    from ._render_mpl import mpl_boundary_panel, mpl_section_panel

    if field not in FIELDS:
        raise VoldistError(f"unknown field {field!r}; known: {', '.join(FIELDS)}")
    if axis is not None and axis not in (0, 1, 2):
        raise VoldistError(f"section axis must be 0, 1 or 2 (x, y, z), got {axis!r}")
    if offset is not None and not np.isfinite(offset):
        raise VoldistError(f"section offset must be finite, got {offset!r}")
    if int(size) < 64:
        raise VoldistError(f"panel size must be at least 64 pixels, got {size!r}")
    y = mesh.image(image)
    be = choose_backend(backend)
    if measurement is None:
        from ..core import measure

        measurement = measure(mesh, y)
    f = measurement.fields
    values = tet_values(f, field)
    inverted = np.asarray(f["inverted_t"], dtype=bool)
    vmin, vmax, capped = colour_norm(values, ~inverted)
    rgb = tet_colours(values, inverted, vmin, vmax)
    a0, center = worst_plane(mesh, values, inverted, field)
    axis = a0 if axis is None else int(axis)
    offset = float(center[axis]) if offset is None else float(offset)
    if abs(offset) < 1e-9 * float(np.ptp(mesh.points)):
        offset = 0.0  # the center of a symmetric mesh, not round-off
    lo, hi = mesh.points[:, axis].min(), mesh.points[:, axis].max()
    if not lo < offset < hi:
        raise VoldistError(
            f"section plane {'xyz'[axis]} = {offset:g} misses the mesh ({'xyz'[axis]} in [{lo:g}, {hi:g}])"
        )
    faces, ftet = boundary_faces_with_tets(mesh.tets)
    f4 = faces[:, [0, 1, 2, 2]]
    bnd = Cut(f4, f4, np.zeros(f4.shape), ftet)
    sect = plane_section(mesh.points, mesh.tets, axis, offset)
    body = Cut.join([clip_faces(mesh.points, faces, ftet, axis, offset), sect])
    inv_ids = np.flatnonzero(inverted)
    cut_inv = np.isin(sect.tet, inv_ids)
    size = int(size)
    panels: dict[str, Panel] = {}
    plane = f"{'xyz'[axis]} = {offset:.3g}"
    for side, pts in (("source", mesh.points), ("image", y)):
        label = labels[0] if side == "source" else labels[1]
        polys = bnd.corners(pts)
        if inv_ids.size <= 10:  # a few: ring each, hidden inside or not
            marks = pts[mesh.tets[inv_ids]].mean(1)
        else:  # many: ring those on the boundary (the sections show the rest)
            marks = bnd.centers(pts)[np.isin(bnd.tet, inv_ids)]
        cam = frame(polys, BOUNDARY_VIEW, (0, 0, 1), size, size)
        lit = shade(polys, cam, rgb[bnd.tet])
        if be == "egl":
            pix, proj = egl_panel(cam, polys, lit, edges=len(polys) <= size * size / 60), cam.project
        else:
            pix, proj = mpl_boundary_panel(cam, polys, lit)
        panels[f"{side}_boundary"] = Panel(f"{label}: boundary", pix, proj, marks)
        polys = body.corners(pts)
        smarks = sect.centers(pts)[cut_inv]
        if be == "egl":
            d, up = section_view(axis)
            cam = frame(polys, d, up, size, size, keep_side=(axis, offset) if side == "source" else None)
            pix, proj = egl_panel(cam, polys, rgb[body.tet], edges=len(polys) <= size * size / 40), cam.project
        else:
            pix, proj = mpl_section_panel(sect.corners(pts), rgb[sect.tet], axis, size)
        what = f"section {plane}" if side == "source" else "the same tets"
        panels[f"{side}_section"] = Panel(f"{label}: {what}", pix, proj, smarks)
    summ = measurement.summary
    caption = caption_line(summ) + f"\nsection {plane} · drawn by {'polyscope (EGL)' if be == 'egl' else 'matplotlib'}"
    head = title or f"{mesh.name}: {field_label(field)}"
    grids = {
        "boundary": [[("source_boundary", panels["source_boundary"]), ("image_boundary", panels["image_boundary"])]],
        "section": [[("source_section", panels["source_section"]), ("image_section", panels["image_section"])]],
    }
    grids["overview"] = grids["boundary"] + grids["section"]
    res = RenderResult(be, field, axis, offset, vmin, vmax, capped, caption, {}, {}, {}, panels)
    for name, grid in grids.items():
        png, wh, lay = compose(grid, head, caption, field, vmin, vmax, summ["n_inverted"], capped)
        res.png[name], res.size[name], res.layout[name] = png, wh, lay
    if out_dir is not None:
        from ..geometry import atomic_path

        for key, path in render_paths(out_dir, prefix, (field,)).items():
            data = res.png[key.rsplit("_", 1)[0]]
            res.paths[key] = atomic_path(path, lambda tmp, data=data: Path(tmp).write_bytes(data))
    if log is not None:
        log(f"rendered {mesh.name} ({field}) with {'polyscope (EGL)' if be == 'egl' else 'matplotlib'}")
    return res


# ------------------------------------------------------------------------------------ interactive view
def _import_polyscope():
    try:
        import polyscope as ps
    except ImportError as e:
        raise VoldistError(
            f"voldist view needs polyscope, the optional extra [view]: pip install 'voldist_jax[view]' "
            f"(import polyscope failed: {e})"
        ) from None
    return ps


def view_map(mesh: TetMesh, image, measurement=None, field: str = "K", screenshot=None) -> None:
    """Open polyscope on the map: the source and the image (beside it) as volume meshes with every field as
    a scalar quantity per tet (and its log10) and per vertex, a slice plane, and the inverted tets as a
    structure of their own. ``screenshot=PATH`` draws headless (EGL) into a PNG instead of opening a window.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices).
    - `image`: the image points, shape `(n, 3)`, float.
    - `measurement`: the :class:`~voldist_jax.core.Measurement` of this map (None: measure it).
    - `field`: the field shown first, a key of :data:`FIELDS` (default ``K``).
    - `screenshot`: a PNG path to draw into headless (None: open a window and wait until it is closed).

    **Returns:** None.

    **Raises:** :class:`~voldist_jax.VoldistError` without polyscope (the ``[view]`` extra), without a
    window or (for `screenshot`) an EGL driver, or for an unknown field.
    """
    ps = _import_polyscope()
    y = mesh.image(image)
    if field not in FIELDS:
        raise VoldistError(f"unknown field {field!r}; known: {', '.join(FIELDS)}")
    if measurement is None:
        from ..core import measure

        measurement = measure(mesh, y)
    f = measurement.fields
    inverted = np.asarray(f["inverted_t"], dtype=bool)
    try:
        if screenshot is not None:
            if not egl_available():
                raise VoldistError("view --screenshot needs a headless EGL driver (apt-get install libegl-mesa0)")
            _polyscope()
        else:
            ps.set_use_prefs_file(False)
            ps.init()
    except RuntimeError as e:
        raise VoldistError(
            f"polyscope could not open a window ({' '.join(str(e).split())[:200]}); "
            "on a machine without a display use `voldist render`"
        ) from None
    ps.remove_all_structures()
    gap = 0.3 * float(np.ptp(mesh.points[:, 0]))
    shift = np.array([float(mesh.points[:, 0].max() - y[:, 0].min()) + gap, 0.0, 0.0])  # the image to the right
    structures = {"source": ps.register_volume_mesh("source", mesh.points, tets=mesh.tets)}
    structures["image"] = ps.register_volume_mesh("image", y + shift, tets=mesh.tets)
    for s in structures.values():
        for name in FIELDS:
            v = tet_values(f, name)
            v = np.where(np.isfinite(v) & ~inverted, v, np.nan)
            s.add_scalar_quantity(
                name,
                np.nan_to_num(v, nan=np.nanmax(v) if np.isfinite(v).any() else 0.0),
                defined_on="cells",
                enabled=name == field,
            )
            if name in ("K", "C", "H"):
                s.add_scalar_quantity(
                    f"log10 {name}", np.log10(np.clip(np.nan_to_num(v, nan=1.0), 1e-300, None)), defined_on="cells"
                )
                vv = np.asarray(f[f"{name}_v"], dtype=float)
                s.add_scalar_quantity(f"{name} (vertex)", np.where(np.isfinite(vv), vv, 0.0), defined_on="vertices")
        s.add_scalar_quantity("inverted", inverted.astype(float), defined_on="cells")
    if inverted.any():
        bad = ps.register_volume_mesh("inverted tets (image)", y + shift, tets=mesh.tets[inverted])
        bad.set_color(INVERTED_RGB)
    ps.add_scene_slice_plane()
    if screenshot is not None:
        from ..geometry import atomic_path

        atomic_path(screenshot, lambda tmp: ps.screenshot(str(tmp), transparent_bg=False))
        ps.remove_all_structures()
        ps.remove_all_slice_planes()
    else:
        ps.show()
