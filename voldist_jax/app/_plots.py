"""Pictures: distribution histograms, curves with fits, scatter planes, cross-sections, energy curves.

Every function writes one PNG (atomically) and returns its path. Matplotlib's Agg backend.
"""

from __future__ import annotations

import numpy as np

from ..geometry import atomic_path


def headless_pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    plt = headless_pyplot()
    atomic_path(path, lambda tmp: fig.savefig(tmp, dpi=110, bbox_inches="tight"))
    plt.close(fig)
    return path


ENERGY_TITLES = {
    "K+lambda*C_smooth": "ΣK + λC (Eq. 28, smooth maxima)",
    "K+lambda*C": "ΣK + λC (Eq. 28)",
    "symmetric_dirichlet": "the symmetric Dirichlet energy",
    "exp_symmetric_dirichlet": "the exponential symmetric Dirichlet energy",
    "amips": "the AMIPS energy",
    "conformal_amips": "the conformal AMIPS energy",
    "arap": "the ARAP energy",
}


def energy_title(name: str) -> str:
    """An energy's name in words, for plot titles (``K+lambda*C_smooth`` → ``ΣK + λC (Eq. 28, smooth maxima)``).

    **Arguments:**

    - `name`: an energy's name, as in :class:`~voldist_jax.OptimizeOptions`.

    **Returns:** the words (``the energy NAME`` for a name it does not know).

    >>> energy_title("arap"), energy_title("mine")
    ('the ARAP energy', 'the energy mine')
    """
    return ENERGY_TITLES.get(name, f"the energy {name}")


QUANTITY_LABELS = {
    "K": "K, qc dilatation (Eq. 8)",
    "C": "C, qi dilatation (Eq. 9)",
    "H": "H, condition number (Eq. 7)",
    "σ1": "σ1, largest singular value",
    "σ2": "σ2, middle singular value",
    "σ3": "σ3, smallest singular value",
}


def distribution_plots(path, series: dict, title: str = "", log_keys=("K", "C", "H"), unit: str = "vertices"):
    """One histogram panel per quantity; ``series`` maps a label to {quantity: values}.

    Non-finite values (inverted elements) are left out; the figure's legend says how many.

    **Arguments:**

    - `path`: the PNG to write.
    - `series`: label → {quantity: values}, each a 1-D float array (one value per vertex or tet); every
      label has the quantities of the first, one panel each.
    - `title`: the figure's title.
    - `log_keys`: the quantities drawn on a log axis when their values span more than a factor 20.
    - `unit`: what a value counts, for the axis label and the legend (``vertices``, ``tets``).

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    qs = list(next(iter(series.values())).keys())
    fig, axes = plt.subplots(1, len(qs), figsize=(3.4 * len(qs), 3.6), layout="constrained")
    axes = np.atleast_1d(axes)
    handles = {}
    for ax, q in zip(axes, qs):
        for i, (label, d) in enumerate(series.items()):
            v = np.asarray(d[q], dtype=float)
            fin = v[np.isfinite(v)]
            if fin.size == 0:
                continue
            logx = q in log_keys and fin.min() > 0 and fin.max() / fin.min() > 20
            lo, hi = fin.min(), fin.max()
            if hi - lo <= 1e-9 * max(abs(hi), 1.0):  # constant data: one bin around the value
                bins = np.array([lo - 0.5e-3 * max(abs(lo), 1.0), hi + 0.5e-3 * max(abs(hi), 1.0)])
                logx = False
            else:
                bins = np.geomspace(lo, hi, 50) if logx else np.linspace(lo, hi, 51)
            *_, patches = ax.hist(fin, bins=bins, histtype="step", color=f"C{i}")
            if label not in handles:
                n_out = int(np.sum(~np.isfinite(np.asarray(d[qs[0]], dtype=float))))
                note = f" ({n_out} inverted {unit} not shown)" if n_out else ""
                handles[label] = (patches[0], label + note)
            if logx:
                ax.set_xscale("log")
        ax.set_xlabel(QUANTITY_LABELS.get(q, q) + (" (log scale)" if ax.get_xscale() == "log" else ""))
        ax.set_ylabel(f"number of {unit} (log scale)")
        ax.set_yscale("log")
    fig.legend(
        [h for h, _ in handles.values()],
        [t for _, t in handles.values()],
        loc="outside lower center",
        ncol=len(handles),
        fontsize=8,
    )
    fig.suptitle(title)
    return _save(fig, path)


def curves(path, x, ys: dict, xlabel: str, ylabel: str, title: str = "", fits: dict | None = None):
    """Lines of ``ys`` (label → values) against ``x``; ``fits`` adds dashed fitted curves (label → (xf, yf)).

    **Arguments:**

    - `path`: the PNG to write.
    - `x`: the abscissae, a 1-D sequence of `k` numbers.
    - `ys`: label → `k` values, one line with markers each.
    - `xlabel`, `ylabel`, `title`: the axis labels and the title.
    - `fits`: label → `(xf, yf)`, two 1-D sequences of equal length, one dashed line each (None: none).

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 3.4))
    for label, y in ys.items():
        ax.plot(x, y, "o-", label=label)
    for label, (xf, yf) in (fits or {}).items():
        ax.plot(xf, yf, "--", lw=1, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _plane(ax, points: dict, xlabel, ylabel, title, groups: dict | None, log: bool = False):
    groups = groups or {k: "" for k in points}
    colours = {g: f"C{i}" for i, g in enumerate(dict.fromkeys(groups.values()))}
    for name, (x, y) in points.items():
        g = groups.get(name, "")
        ax.scatter([x], [y], color=colours[g], label=g if g else None)
        ax.annotate(name, (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    h, lab = ax.get_legend_handles_labels()
    uniq = dict(zip(lab, h))
    if uniq:
        ax.legend(uniq.values(), uniq.keys(), fontsize=7)
    if log:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def scatter_plane(path, points: dict, xlabel="K̄", ylabel="C̄", title="", groups: dict | None = None):
    """Named points in a plane (paper Fig. 6), coloured by group.

    **Arguments:**

    - `path`: the PNG to write.
    - `points`: name → `(x, y)`, each point drawn and labelled with its name.
    - `xlabel`, `ylabel`, `title`: the axis labels (default K̄ and C̄) and the title.
    - `groups`: name → group, one colour and legend entry per group (None: one colour, no legend).

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 4.0))
    _plane(ax, points, xlabel, ylabel, title, groups)
    return _save(fig, path)


def scatter_planes(path, panels: list, groups: dict | None = None, log: bool = True):
    """Planes side by side, one per ``(title, points, xlabel, ylabel)`` in ``panels`` (log axes by default).

    **Arguments:**

    - `path`: the PNG to write.
    - `panels`: a list of `(title, points, xlabel, ylabel)`, with `points` as in :func:`scatter_plane`.
    - `groups`: name → group, as in :func:`scatter_plane`, shared by every panel.
    - `log`: log scales on both axes of every panel.

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    fig, axs = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 4.2), squeeze=False)
    for ax, (title, points, xlabel, ylabel) in zip(axs[0], panels):
        _plane(ax, points, xlabel, ylabel, title, groups, log=log)
    return _save(fig, path)


def matrix_plot(path, names, mat, title="", label="distance"):
    """A square matrix between shapes (a distance matrix) as a colour image, the shapes' names on both axes.

    **Arguments:**

    - `path`: the PNG to write.
    - `names`: the `k` shapes' names, in the matrix's row (and column) order.
    - `mat`: the matrix, shape `(k, k)`, float.
    - `title`: the figure's title.
    - `label`: the colour bar's label.

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    fig, ax = plt.subplots(figsize=(0.5 * len(names) + 2, 0.5 * len(names) + 1.5))
    im = ax.imshow(mat, cmap="viridis")
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    fig.colorbar(im, ax=ax, label=label)
    ax.set_xlabel("shape")
    ax.set_ylabel("shape")
    ax.set_title(title)
    return _save(fig, path)


def cross_section(path, mesh, y, tet_values, axis: int = 0, offset: float | None = None, title="", label="K", log=True):
    """Tets cut by the plane x_axis = offset, drawn in the other two coordinates of the source and the image.

    Each cut tet is drawn at its centroid's projection, coloured by ``tet_values`` (paper Fig. 2 c–f);
    tets with a non-finite value (inverted) are drawn as crosses.

    **Arguments:**

    - `path`: the PNG to write.
    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices, `m` tets).
    - `y`: the image points, shape `(n, 3)`, float.
    - `tet_values`: one value per tet, shape `(m,)`, float (K per tet, say).
    - `axis`: the plane's normal axis, 0, 1 or 2 (x, y, z).
    - `offset`: where the plane cuts that axis (None: the median vertex coordinate).
    - `title`, `label`: the figure's title and the colour bar's label.
    - `log`: a log colour scale (from max(1, min) to the 99th percentile).

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    from matplotlib.colors import LogNorm

    p = mesh.points[mesh.tets]
    c0 = float(np.median(mesh.points[:, axis])) if offset is None else offset
    lo, hi = p[..., axis].min(1), p[..., axis].max(1)
    cut = (lo <= c0) & (hi >= c0)
    other = [i for i in range(3) if i != axis]
    v = np.asarray(tet_values, dtype=float)[cut]
    fin = np.isfinite(v)
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.8))
    norm = (
        LogNorm(vmin=max(1.0, np.nanmin(v[fin])), vmax=max(1.01, np.nanpercentile(v[fin], 99)))
        if log and fin.any()
        else None
    )
    for ax, pts, name in ((axes[0], mesh.points, "source"), (axes[1], np.asarray(y), "image")):
        cen = pts[mesh.tets[cut]].mean(1)
        sc = ax.scatter(cen[fin, other[0]], cen[fin, other[1]], c=v[fin], s=4, cmap="inferno", norm=norm)
        ax.scatter(cen[~fin, other[0]], cen[~fin, other[1]], c="cyan", s=6, marker="x", label="inverted")
        ax.set_aspect("equal")
        ax.set_title(f"{name}: plane {'xyz'[axis]} = {c0:.3g}")
        ax.set_xlabel("xyz"[other[0]])
        ax.set_ylabel("xyz"[other[1]])
    fig.colorbar(sc, ax=axes, label=label)
    if (~fin).any():
        axes[1].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def energy_curve(path, history: list, title=""):
    """The optimizer's history against step: energy, mean K and max K, each on its own labelled axis.

    **Arguments:**

    - `path`: the PNG to write.
    - `history`: :attr:`~voldist_jax.OptimizeResult.history`; the rows with a `step` are drawn (their
      `energy`, `K_mean` and `K_max`).
    - `title`: the figure's title.

    **Returns:** `path`.
    """
    plt = headless_pyplot()
    rows = [h for h in history if "step" in h]
    s = [h["step"] for h in rows]
    panels = (("energy", "objective (energy)"), ("K_mean", "K̄, cell-averaged K (Eq. 26)"), ("K_max", "max K (Eq. 11)"))
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), layout="constrained")
    for ax, (key, label) in zip(axes, panels):
        ax.semilogy(s, [h[key] for h in rows], label=label)
        ax.set_xlabel("optimizer step")
        ax.set_ylabel(label + " (log scale)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)
