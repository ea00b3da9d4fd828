"""Domain → radial ball map (Eq. 24) → minimize ΣK + λC (Eq. 28): before/after tables, plots, VTU.

Sweep any key (e.g. ``optimize.lam``) with the config's ``sweep`` section.
"""

import numpy as np

from voldist_jax.app import (
    curves,
    distribution_plots,
    energy_curve,
    energy_title,
    history_csv,
    make_domain,
    make_map,
    measure_cfg,
    optimize_cfg,
    render_map,
    robust_stats,
    summary_lines,
    write_fields_vtu,
    write_text,
)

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
    pic = render_map(res.mesh, res.init, d, prefix="before_", measurement=before, title="start map", log=ctx.log)
    render_map(res.mesh, res.points, d, prefix="after_", measurement=after, axis=pic.axis, offset=pic.offset,
               title="optimized map")  # fmt: skip
    energy_curve(
        d / "energy.png",
        res.history,
        title=f"Minimizing {energy_title(cfg.optimize.energy)}, "
        f"λ = {cfg.optimize.lam:g}, {cfg.optimize.level} level, {cfg.optimize.boundary} boundary",
    )
    distribution_plots(
        d / "distributions.png",
        {
            f"start ({cfg.map.kind} map)": {
                "K": before.fields["K_v"],
                "C": before.fields["C_v"],
                "σ1": before.fields["sigma_v"][:, 0],
                "σ3": before.fields["sigma_v"][:, 2],
            },
            "optimized map": {
                "K": after.fields["K_v"],
                "C": after.fields["C_v"],
                "σ1": after.fields["sigma_v"][:, 0],
                "σ3": after.fields["sigma_v"][:, 2],
            },
        },
        title="Per-vertex distortion of the start map and of the optimized map",
    )
    bnd = res.mesh.is_boundary_vertex
    return {
        "n_vertices": res.mesh.n_vertices,
        "n_tets": res.mesh.n_tets,
        "map_report": rep.as_dict() if rep is not None else None,
        "start_map_on_source": {k: ball.summary[k] for k in KEYS} | robust_stats(ball),
        "before": {k: before.summary[k] for k in KEYS} | robust_stats(before),
        "after": {k: after.summary[k] for k in KEYS} | robust_stats(after),
        **res.as_dict(),
        "boundary_max_move": float(np.abs(res.points[bnd] - res.init[bnd]).max()),
    }


def finish(cfg, results, ctx):
    rows = []
    for r in results:
        m = r["metrics"]
        rows.append(
            {
                **r["point"],
                **{f"before_{k}": m["before"][k] for k in ("K_mean", "K_max", "C_mean", "n_inverted")},
                **{f"after_{k}": m["after"][k] for k in ("K_mean", "K_max", "C_mean", "n_inverted")},
                "steps": m["steps"],
                "seconds": m["seconds"],
            }
        )
    if cfg.sweep and len(cfg.sweep) == 1:
        (key,) = cfg.sweep
        x = [r["point"][key] for r in results]
        curves(
            ctx.run_dir / "sweep.png",
            x,
            {
                "K̄ after": [r["metrics"]["after"]["K_mean"] for r in results],
                "C̄ after": [r["metrics"]["after"]["C_mean"] for r in results],
            },
            xlabel=key,
            ylabel="cell-averaged dilatation after optimizing",
            title="Optimized map against " + key,
        )
    first = results[0]["metrics"]
    return {
        "K_mean_before": first["before"]["K_mean"],
        "K_mean_after": first["after"]["K_mean"],
        "K_max_before": first["before"]["K_max"],
        "K_max_after": first["after"]["K_max"],
        "K_median_before": first["before"]["K_median"],
        "K_median_after": first["after"]["K_median"],
        "C_mean_before": first["before"]["C_mean"],
        "C_mean_after": first["after"]["C_mean"],
        "n_inverted_before": first["n_inverted_start"],
        "n_inverted_after": first["n_inverted_after"],
        "n_inverted_start": first["n_inverted_start"],
        "steps": first["steps"],
        "seconds": first["seconds"],
        "table": rows,
    }
