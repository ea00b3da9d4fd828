"""Domain → radial ball map (Eq. 24) → minimize ΣK + λC (Eq. 28): before/after tables, plots, VTU.

Sweep any key (e.g. ``optimize.lam``) with the config's ``sweep`` section.
"""

import numpy as np

from voldist_jax._cli_optimize import history_csv
from voldist_jax._io import write_text
from voldist_jax._pipeline import make_domain, make_map, measure_cfg, optimize_cfg, robust_stats, write_fields_vtu
from voldist_jax._plots import curves, distribution_plots, energy_curve
from voldist_jax._report import summary_lines

KEYS = ("K_mean", "K_max", "K_p50", "K_p99", "C_mean", "C_max", "H_mean", "n_inverted", "n_inverted_vertices")


def run_point(cfg, ctx):
    mesh = make_domain(cfg.domain)
    y0, rep = make_map(mesh, cfg.map)
    if rep is not None:
        ctx.log(str(rep))
    res = optimize_cfg(mesh, y0, cfg.optimize, progress=ctx.log)
    ball = measure_cfg(mesh, y0, cfg.measure)  # the start map on the source mesh (before any split)
    before = measure_cfg(res.mesh, res.init, cfg.measure)
    after = measure_cfg(res.mesh, res.points, cfg.measure)
    for line in summary_lines(after.summary):
        ctx.log("after: " + line)
    d = ctx.point_dir
    write_fields_vtu(d / "before.vtu", res.mesh, res.init, before)
    write_fields_vtu(d / "after.vtu", res.mesh, res.points, after)
    write_text(d / "history.csv", history_csv(res.history))
    energy_curve(d / "energy.png", res.history, title=f"{cfg.optimize.energy}, λ={cfg.optimize.lam}")
    distribution_plots(d / "distributions.png", {
        "ball map": {"K": before.fields["K_v"], "C": before.fields["C_v"], "σ1": before.fields["sigma_v"][:, 0],
                     "σ3": before.fields["sigma_v"][:, 2]},
        "optimized": {"K": after.fields["K_v"], "C": after.fields["C_v"], "σ1": after.fields["sigma_v"][:, 0],
                      "σ3": after.fields["sigma_v"][:, 2]},
    }, title="per-vertex distributions before/after")  # fmt: skip
    bnd = res.mesh.is_boundary_vertex
    return {
        "n_vertices": res.mesh.n_vertices,
        "n_tets": res.mesh.n_tets,
        "map_report": rep.as_dict() if rep is not None else None,
        "start_map_on_source": {k: ball.summary[k] for k in KEYS} | robust_stats(ball),
        "before": {k: before.summary[k] for k in KEYS} | robust_stats(before),
        "after": {k: after.summary[k] for k in KEYS} | robust_stats(after),
        "energy_before": res.energy_before,
        "energy_after": res.energy_after,
        "steps": res.steps,
        "seconds": res.seconds,
        "converged": res.converged,
        "untangled": res.untangled,
        "n_inverted_start": res.n_inverted_start,
        "n_inverted_after": res.n_inverted_after,
        "n_split": res.n_split,
        "n_pinned_vertices": res.n_pinned_vertices,
        "K_max_pinned": res.K_max_pinned,
        "sphere_repair": None if res.sphere_repair is None else str(res.sphere_repair),
        "boundary_max_move": float(np.abs(res.points[bnd] - res.init[bnd]).max()),
        "message": res.message,
    }


def finish(cfg, results, ctx):
    rows = []
    for r in results:
        m = r["metrics"]
        rows.append({**r["point"], **{f"before_{k}": m["before"][k] for k in ("K_mean", "K_max", "C_mean", "n_inverted")},
                     **{f"after_{k}": m["after"][k] for k in ("K_mean", "K_max", "C_mean", "n_inverted")},
                     "steps": m["steps"], "seconds": m["seconds"]})  # fmt: skip
    if cfg.sweep and len(cfg.sweep) == 1:
        (key,) = cfg.sweep
        x = [r["point"][key] for r in results]
        curves(ctx.run_dir / "sweep.png", x, {
            "K̄ after": [r["metrics"]["after"]["K_mean"] for r in results],
            "C̄ after": [r["metrics"]["after"]["C_mean"] for r in results],
        }, xlabel=key, title="optimized map vs " + key)  # fmt: skip
    first = results[0]["metrics"]
    return {
        "K_mean_before": first["before"]["K_mean"], "K_mean_after": first["after"]["K_mean"],
        "K_max_before": first["before"]["K_max"], "K_max_after": first["after"]["K_max"],
        "n_inverted_start": first["n_inverted_start"], "n_inverted_after": first["n_inverted_after"],
        "table": rows,
    }  # fmt: skip
