"""Paper Fig. 6 by direct maps (issue 32): the Sumner cat and lion poses, meshed as ``fig6`` meshes them, and
an injective map between every pair (``voldist compare``'s many-shapes mode, :func:`compare_shapes`), whose
max K and C̄ are upper estimates of K(A, B) and C(A, B) (Eq. 18–19). Measures how well these pairwise
distances separate the two animals (inter/intra ratio, leave-one-out 1-NN), beside the via-ball descriptors
of the same ball maps.

The pairs' work folder, ``<out>/<name>/compare/<point key>/``, outlives an interrupted run: a repeated run
resumes where it stopped (meshes, ball maps and pair reports are kept there)."""

import dataclasses
import json
import os
import shutil
from pathlib import Path

import voldist_jax as vj
from voldist_jax.app import (
    MESHERS,
    DomainConfig,
    compare_shapes,
    is_number,
    make_domain,
    need,
    normalize_to_unit_sphere,
    one_of,
)

#: Today's best via-ball descriptor (``fig6``, docs/experiments.md, run of 2026-12-21): max K and max C of
#: the injective ball maps, in log coordinates.
VIA_BALL_FIG6 = {"descriptor": "max K, max C of the ball maps (fig6)", "ratio_inter_intra": 2.33, "nn_accuracy": 1.0}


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
    target_tets: int | None = 8000  # null: keep the first mesh
    mesher: str = "tetgen"  # as fig6: one mesher for every pose
    between: vj.BetweenOptions = dataclasses.field(default_factory=vj.BetweenOptions)

    def __post_init__(self):
        ok = (
            isinstance(self.shapes, dict)
            and len(self.shapes) >= 2
            and all(isinstance(k, str) and isinstance(v, str) for k, v in self.shapes.items())
        )
        need(ok, "shapes", "a mapping name → surface file, at least two", self.shapes)
        need(is_number(self.edge_length) and self.edge_length > 0, "edge_length", "finite and > 0", self.edge_length)
        one_of(self.mesher, "mesher", tuple(MESHERS))
        t = self.target_tets
        need(t is None or (isinstance(t, int) and t >= 1), "target_tets", "an integer >= 1, or null", t)


def _mesh(cfg, name: str, path: str, folder: Path, log) -> Path:
    """The pose meshed as fig6 meshes it (TetGen to target_tets, scaled to its unit bounding sphere), cached."""
    out = folder / f"{name}.vtu"
    if not out.exists():
        domain = DomainConfig(kind="surface", path=path, edge_length=cfg.params.edge_length, mesher=cfg.params.mesher)
        mesh = normalize_to_unit_sphere(make_domain(domain, target_tets=cfg.params.target_tets))
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{name}.tmp.vtu"
        vj.write_mesh(tmp, mesh.points, mesh.tets)
        os.replace(tmp, out)
        log(f"{name}: {mesh.n_vertices} vertices, {mesh.n_tets} tets")
    return out


def run_point(cfg, ctx):
    work = ctx.point_dir.parent.parent / "compare" / ctx.point_dir.name
    names = list(cfg.params.shapes)
    files = [_mesh(cfg, n, p, work / "meshes", ctx.log) for n, p in cfg.params.shapes.items()]
    labels = [n.split("-")[0] for n in names]
    report, failed = compare_shapes(
        files, work / "out", names=names, labels=labels, between=cfg.params.between, optimize=cfg.optimize, bar=False
    )
    assert report is not None  # every pair is computed here (no shard)
    for f in ("matrix.json", "K_max.csv", "C_mean.csv", "distances.png", "distances_C_mean.png"):
        shutil.copy2(work / "out" / f, ctx.point_dir / f)
    pairs = {}
    for f in sorted((work / "out" / "pairs").glob("*.json")):
        rep = json.loads(f.read_text())
        pairs[f.stem] = {
            "injective": rep["injective"],
            "K_max": rep["K_max"],
            "K_mean": rep["K_mean"],
            "C_mean": rep["C_mean"],
            "start_K_max": rep["start"]["K_max"],
            "mean_optimal_K_max": rep["mean_optimal"]["K_max"],
            "via_ball_bound": rep["via_ball"]["bound"],
            "n_tets": rep["n_tets"],
            "seconds": rep["seconds"],
        }
    return {
        "work_dir": str(work),
        "n_pairs": len(pairs),
        "n_injective": sum(p["injective"] for p in pairs.values()),
        "failed_now": failed,
        "seconds_mean": sum(p["seconds"] for p in pairs.values()) / max(len(pairs), 1),
        "seconds_max": max((p["seconds"] for p in pairs.values()), default=0.0),
        "separation": report["separation"],
        "balls": report["balls"],
        "via_ball_fig6": VIA_BALL_FIG6,
        "pairs": pairs,
    }


def finish(cfg, results, ctx):
    (r,) = results
    m = r["metrics"]
    sep = m["separation"]
    head = {
        "n_pairs": m["n_pairs"],
        "n_injective": m["n_injective"],
        "seconds_mean": m["seconds_mean"],
    }
    for key, tag in (
        ("log K_max", "direct_logK"),
        ("log C_mean", "direct_logC"),
        ("log K_max, log C_mean", "direct_logK_logC"),
        ("via-ball: log max K of the ball maps", "viaball_logK"),
        ("via-ball: log max K, log max C of the ball maps", "viaball_logK_logC"),
    ):
        head[f"{tag}_ratio"] = sep[key]["ratio_inter_intra"]
        head[f"{tag}_1nn"] = sep[key]["nn_accuracy"]
    head["viaball_fig6_ratio"] = VIA_BALL_FIG6["ratio_inter_intra"]
    head["viaball_fig6_1nn"] = VIA_BALL_FIG6["nn_accuracy"]
    return head
