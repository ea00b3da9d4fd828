"""Paper Fig. 6: Sumner cat and lion poses as volumes (meshed to a common tet count), mapped to the
ball, placed in the (K̄, C̄) plane with distance matrices — for the paper's means of the radial map,
robust statistics, and the injective optimized map of ``parametrize`` (upper estimates of the qc and
qi coefficients K(D, B³), C(D, B³), Eq. 18–19). Measures which descriptor separates
the two animals (intra- vs inter-animal distances, leave-one-out nearest neighbour)."""

import dataclasses

import numpy as np

from voldist_jax.app import (
    MESHERS,
    DomainConfig,
    is_number,
    make_domain,
    make_map,
    matrix_plot,
    measure_cfg,
    need,
    normalize_to_unit_sphere,
    one_of,
    parametrize_cfg,
    render_map,
    robust_stats,
    scatter_plane,
    scatter_planes,
    write_fields_vtu,
    write_text,
)


@dataclasses.dataclass
class Params:
    shapes: dict = dataclasses.field(
        default_factory=lambda: {
            f"{a}-{p}": f"data:surfaces/sumner-{a}/{a}-{p}.obj"
            for a in ("cat", "lion")
            for p in ("reference", "01", "02", "03")
        }
    )
    edge_length: float = 0.04  # first try; the volume is meshed again until it has target_tets (±5%)
    target_tets: int | None = 20000  # null: keep the first mesh
    mesher: str = "tetgen"  # one mesher for every pose (TetGen: deterministic; the surface is simplified to the count)
    optimize: bool = True  # parametrize: injective map onto the ball, then ΣK + λC

    def __post_init__(self):
        ok = (
            isinstance(self.shapes, dict)
            and self.shapes
            and all(isinstance(k, str) and isinstance(v, str) for k, v in self.shapes.items())
        )
        need(ok, "shapes", "a non-empty mapping name → surface file", self.shapes)
        need(is_number(self.edge_length) and self.edge_length > 0, "edge_length", "finite and > 0", self.edge_length)
        one_of(self.mesher, "mesher", tuple(MESHERS))
        t = self.target_tets
        need(t is None or (isinstance(t, int) and t >= 1), "target_tets", "an integer >= 1, or null", t)


def points(cfg):
    return [{"params.shapes": {name: path}} for name, path in cfg.params.shapes.items()]


def run_point(cfg, ctx):
    ((name, path),) = cfg.params.shapes.items()
    domain = DomainConfig(kind="surface", path=path, edge_length=cfg.params.edge_length, mesher=cfg.params.mesher)
    mesh = normalize_to_unit_sphere(make_domain(domain, target_tets=cfg.params.target_tets))
    y, rep = make_map(mesh, cfg.map)
    ctx.log(f"{name}: {mesh.n_vertices} vertices, {mesh.n_tets} tets; " + rep.lines()[-1].strip())
    r = measure_cfg(mesh, y, cfg.measure)
    s = r.summary
    out = {
        "shape": name,
        "animal": name.split("-")[0],
        "n_tets": mesh.n_tets,
        "n_multi_hit": rep.n_multi_hit,
        "ball": {k: s[k] for k in ("K_mean", "C_mean", "K_p50", "C_p50", "n_inverted")} | robust_stats(r),
    }
    write_fields_vtu(ctx.point_dir / f"{name}_ball.vtu", mesh, y, r)
    pic = render_map(mesh, y, ctx.point_dir, prefix=f"{name}_ball_", measurement=r, title=f"{name} → the ball (Eq. 24)")
    if cfg.params.optimize:
        res = parametrize_cfg(mesh, cfg.optimize, progress=ctx.log)
        ro = measure_cfg(res.mesh, res.points, cfg.measure)
        so = ro.summary
        out["optimized"] = (
            {k: so[k] for k in ("K_mean", "C_mean", "K_max", "C_max", "K_p50", "C_p50", "n_inverted")}
            | robust_stats(ro)
            | {
                "injective": res.injective,
                "steps": res.optimize.steps,
                "seconds": res.seconds,
                "folded_boundary_after": res.folded_boundary_after,
                "boundary_method": res.boundary_method,
            }
        )
        write_fields_vtu(ctx.point_dir / f"{name}_optimized.vtu", res.mesh, res.points, ro)
        render_map(  # the same plane as the ball map's figure
            res.mesh, res.points, ctx.point_dir, prefix=f"{name}_optimized_", measurement=ro, axis=pic.axis,
            offset=pic.offset, title=f"{name} → the ball, injective (parametrize)",
        )  # fmt: skip
    return out


AXIS_LABELS = {
    "K_mean": "K̄, cell-averaged qc dilatation (Eq. 26)",
    "C_mean": "C̄, cell-averaged qi dilatation (Eq. 27)",
    "K_median": "median K over vertices",
    "C_median": "median C over vertices",
    "K_log_mean": "geometric mean of K",
    "C_log_mean": "geometric mean of C",
    "K_max": "max K: upper estimate of K(D, B³) (Eq. 18)",
    "C_max": "max C: upper estimate of C(D, B³) (Eq. 19)",
}

DESCRIPTORS = {
    "paper means (ball map)": ("ball", "K_mean", "C_mean"),
    "medians (ball map)": ("ball", "K_median", "C_median"),
    "log-means (ball map)": ("ball", "K_log_mean", "C_log_mean"),
    "means (optimized map)": ("optimized", "K_mean", "C_mean"),
    "medians (optimized map)": ("optimized", "K_median", "C_median"),
    "log-means (optimized map)": ("optimized", "K_log_mean", "C_log_mean"),
    "K(D,B³), C(D,B³) upper (optimized map)": ("optimized", "K_max", "C_max"),
}


def separation(names, animals, X):
    """Distances in the plane (log coordinates: dilatations are ratios); intra/inter means and 1-NN accuracy."""
    L = np.log(np.asarray(X, float))
    D = np.linalg.norm(L[:, None] - L[None], axis=-1)
    same = np.equal.outer(animals, animals)
    off = ~np.eye(len(names), dtype=bool)
    intra = float(D[same & off].mean()) if (same & off).any() else float("nan")
    inter = float(D[~same].mean()) if (~same).any() else float("nan")
    nn = np.where(off, D, np.inf).argmin(1)
    acc = float(np.mean(np.asarray(animals)[nn] == np.asarray(animals)))
    return D, {
        "intra_mean": intra,
        "inter_mean": inter,
        "ratio_inter_intra": inter / intra if intra > 0 else float("nan"),
        "nn_accuracy": acc,
    }


def finish(cfg, results, ctx):
    ms = [r["metrics"] for r in results]
    names = [m["shape"] for m in ms]
    animals = [m["animal"] for m in ms]
    head = {}
    for label, (sect, kx, ky) in DESCRIPTORS.items():
        if not all(sect in m for m in ms):
            continue
        X = [(m[sect][kx], m[sect][ky]) for m in ms]
        D, sep = separation(names, animals, X)
        head[label] = sep | {"points": dict(zip(names, X))}
        tag = label.replace(" ", "_").replace("(", "").replace(")", "")
        scatter_plane(
            ctx.run_dir / f"plane_{tag}.png",
            dict(zip(names, X)),
            xlabel=AXIS_LABELS.get(kx, kx),
            ylabel=AXIS_LABELS.get(ky, ky),
            title=f"{label}: inter/intra = {sep['ratio_inter_intra']:.2f}, 1-NN {sep['nn_accuracy']:.2f}",
            groups=dict(zip(names, animals)),
        )
        matrix_plot(
            ctx.run_dir / f"distances_{tag}.png",
            names,
            D,
            title=f"Distances between poses: {label}",
            label="distance in log coordinates",
        )
        write_text(
            ctx.run_dir / f"distances_{tag}.csv",
            ",".join(["shape"] + names)
            + "\n"
            + "".join(",".join([n] + [f"{v:.6g}" for v in row]) + "\n" for n, row in zip(names, D)),
        )
    pair = [lab for lab in ("paper means (ball map)", "means (optimized map)") if lab in head]
    if pair:  # the paper's Fig. 6 beside the same plane for the injective optimized maps
        scatter_planes(
            ctx.run_dir / "fig6_ball_vs_optimized.png",
            [
                (
                    f"{lab}: inter/intra {head[lab]['ratio_inter_intra']:.2f}, 1-NN {head[lab]['nn_accuracy']:.2f}",
                    head[lab]["points"],
                    AXIS_LABELS["K_mean"],
                    AXIS_LABELS["C_mean"],
                )
                for lab in pair
            ],
            groups=dict(zip(names, animals)),
        )
    if head:
        best = max(head, key=lambda k: (head[k]["nn_accuracy"], np.nan_to_num(head[k]["ratio_inter_intra"], nan=0.0)))
        head["best_descriptor"] = best
    return head
