"""The matplotlib backend of :mod:`._render` (where EGL is missing): panels as pixel arrays.

The boundary is drawn as triangles sorted by depth (farthest first) with the same camera as the EGL
backend; the section is the planar slice itself, drawn with ``tripcolor`` in the plane's coordinates
(the image of the slice in the same two coordinates), as in :func:`._plots.cross_section`.
"""

from __future__ import annotations

import numpy as np


def _canvas(width: int, height: int):
    from ._plots import headless_pyplot

    plt = headless_pyplot()
    return plt, plt.figure(figsize=(width / 100, height / 100), dpi=100)


def _pixels(plt, fig) -> np.ndarray:
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb


def triangles(polys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Polygons ``(k, 4, 3)`` as triangles (0 1 2) and (0 2 3): ``(2k, 3, 3)`` and the polygon of each."""
    tris = np.concatenate([polys[:, [0, 1, 2]], polys[:, [0, 2, 3]]])
    return tris, np.concatenate([np.arange(len(polys))] * 2)


def mpl_boundary_panel(cam, polys: np.ndarray, rgb: np.ndarray):
    """Polygons ``(k, 4, 3)`` with face colours (already shaded) seen by ``cam``; returns (pixels, projection)."""
    from matplotlib.collections import PolyCollection

    plt, fig = _canvas(cam.width, cam.height)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, cam.width)
    ax.set_ylim(cam.height, 0)
    ax.axis("off")
    xy = cam.project(polys.reshape(-1, 3)).reshape(-1, 4, 2)
    depth = cam.depth(polys.reshape(-1, 3)).reshape(-1, 4).mean(1)
    colours = np.asarray(rgb, dtype=float)
    order = np.argsort(-depth, kind="stable")
    edges = [(0.12, 0.12, 0.12)] if len(polys) <= cam.width * cam.height / 60 else colours[order]
    ax.add_collection(
        PolyCollection(xy[order], facecolors=colours[order], edgecolors=edges, linewidths=0.4, antialiased=True)
    )
    return _pixels(plt, fig), cam.project


def mpl_section_panel(polys: np.ndarray, rgb: np.ndarray, axis: int, size: int):
    """The section polygons ``(k, 4, 3)`` drawn flat in the two coordinates other than ``axis`` (``tripcolor``,
    one colour per polygon, outlined); returns (pixels, projection of 3-D points to pixels)."""
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import ListedColormap, Normalize

    a, b = (i for i in range(3) if i != axis)
    plt, fig = _canvas(size, size)
    left, low = 48 / size, 38 / size
    ax = fig.add_axes((left, low, 1 - left - 8 / size, 1 - low - 8 / size))
    k = len(polys)
    if k:
        tris, owner = triangles(polys[..., [a, b, a]])  # (x, y, unused) corners
        pts = tris[..., :2].reshape(-1, 2)
        ax.tripcolor(
            pts[:, 0],
            pts[:, 1],
            np.arange(len(pts)).reshape(-1, 3),
            facecolors=owner.astype(float),
            cmap=ListedColormap(rgb),
            norm=Normalize(-0.5, k - 0.5),
            edgecolors="none",
            antialiased=False,  # no seams along the quads' diagonals
        )
        if k <= size * size / 40:  # the outlines of the cut tets (not the diagonals of the quads)
            ax.add_collection(
                PolyCollection(list(polys[..., [a, b]]), facecolors="none", edgecolors="#1f1f1f", linewidths=0.3)
            )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("xyz"[a])
    ax.set_ylabel("xyz"[b])
    ax.tick_params(labelsize=8)
    ax.autoscale_view()
    fig.canvas.draw()
    tr = ax.transData.frozen()

    def project(points):
        d = tr.transform(np.asarray(points, dtype=float).reshape(-1, 3)[:, [a, b]])
        return np.c_[d[:, 0], size - d[:, 1]]

    return _pixels(plt, fig), project
