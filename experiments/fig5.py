"""Paper Fig. 5: K̄ and C̄ of the ball map of D_{A,ω} (Eq. 25) against A at fixed ω and against ω
at fixed A, with fitted trends (linear / quadratic, R²) and the inverted counts."""

import dataclasses

import numpy as np

from voldist_jax.app import (
    curves,
    is_int,
    is_number,
    make_domain,
    make_map,
    measure_cfg,
    need,
    render_map,
    robust_stats,
    write_text,
)


@dataclasses.dataclass
class Params:
    amplitudes: list = dataclasses.field(default_factory=lambda: [0.025, 0.05, 0.075, 0.1, 0.15, 0.2])
    fixed_frequency: int = 10
    frequencies: list = dataclasses.field(default_factory=lambda: [2, 4, 6, 8, 10, 12, 14])
    fixed_amplitude: float = 0.1

    def __post_init__(self):
        for key in ("amplitudes", "frequencies"):
            v = getattr(self, key)
            need(isinstance(v, list) and all(is_number(x) and x >= 0 for x in v), key, "a list of numbers >= 0", v)
        need(
            is_int(self.fixed_frequency) and self.fixed_frequency >= 0,
            "fixed_frequency",
            "an integer >= 0",
            self.fixed_frequency,
        )
        need(
            is_number(self.fixed_amplitude) and self.fixed_amplitude >= 0,
            "fixed_amplitude",
            "finite and >= 0",
            self.fixed_amplitude,
        )


def points(cfg):
    p = cfg.params
    pairs = [(float(a), int(p.fixed_frequency)) for a in p.amplitudes]
    pairs += [(float(p.fixed_amplitude), int(w)) for w in p.frequencies]
    return [{"domain.amplitude": [a], "domain.frequency": [w]} for a, w in dict.fromkeys(pairs)]


def run_point(cfg, ctx):
    mesh = make_domain(cfg.domain)
    y, rep = make_map(mesh, cfg.map)
    r = measure_cfg(mesh, y, cfg.measure)
    s = r.summary
    a, w = cfg.domain.amplitude[0], cfg.domain.frequency[0]
    render_map(  # the domain, its ball image and the middle section (Fig. 4a–4h)
        mesh, y, ctx.point_dir, prefix="wave_", measurement=r, axis=2, offset=0.0,
        title=f"Fig. 4: D_(A, ω) (Eq. 25), A = {a:g}, ω = {w:g} → the ball (Eq. 24)", log=ctx.log,
    )  # fmt: skip
    return {
        "A": cfg.domain.amplitude[0],
        "omega": cfg.domain.frequency[0],
        "n_tets": mesh.n_tets,
        "n_vertices": mesh.n_vertices,
        "n_multi_hit": rep.n_multi_hit,
        "n_missed": rep.n_missed,
        **{
            k: s[k]
            for k in (
                "K_mean",
                "C_mean",
                "K_max",
                "K_p50",
                "K_p99",
                "C_p50",
                "n_inverted",
                "n_inverted_vertices",
                "K_tet_mean",
                "C_tet_mean",
            )
        },
        **robust_stats(r),
    }


def fit(x, y, deg):
    x, y = np.asarray(x, float), np.asarray(y, float)
    c = np.polyfit(x, y, deg)
    res = y - np.polyval(c, x)
    r2 = 1.0 - np.sum(res**2) / max(np.sum((y - y.mean()) ** 2), 1e-300)
    return c.tolist(), float(r2)


def finish(cfg, results, ctx):
    p = cfg.params
    ms = [r["metrics"] for r in results]
    byA = sorted((m for m in ms if m["omega"] == p.fixed_frequency), key=lambda m: m["A"])
    byW = sorted((m for m in ms if m["A"] == p.fixed_amplitude), key=lambda m: m["omega"])
    head = {}
    for label, rows, xkey in (("A", byA, "A"), ("omega", byW, "omega")):
        x = [m[xkey] for m in rows]
        if len(x) < 3:
            continue
        fits, plotted = {}, {}
        for q in ("K_mean", "C_mean", "K_median", "C_median"):
            yv = [m[q] for m in rows]
            for deg in (1, 2):
                c, r2 = fit(x, yv, deg)
                head[f"{q}_vs_{label}_deg{deg}"] = {"coef": c, "R2": r2}
                if q in ("K_mean", "C_mean"):
                    xf = np.linspace(min(x), max(x), 50)
                    plotted[f"{q} deg{deg} fit (R²={r2:.3f})"] = (xf, np.polyval(c, xf))
            fits[q] = yv
        curves(
            ctx.run_dir / f"fig5_vs_{label}.png",
            x,
            {"K̄": fits["K_mean"], "C̄": fits["C_mean"], "median K": fits["K_median"], "median C": fits["C_median"]},
            xlabel="amplitude A (Eq. 25)" if label == "A" else "frequency ω (Eq. 25)",
            ylabel="dilatation over vertices",
            title=f"Ball map of the wave domain, ω = {p.fixed_frequency:g}"
            if label == "A"
            else f"Ball map of the wave domain, A = {p.fixed_amplitude:g}",
            fits=plotted,
        )
        curves(
            ctx.run_dir / f"fig5_inverted_vs_{label}.png",
            x,
            {"inverted tets": [m["n_inverted"] for m in rows]},
            xlabel="amplitude A (Eq. 25)" if label == "A" else "frequency ω (Eq. 25)",
            ylabel="number of inverted tets",
            title="Inverted tets of the ball map",
        )
    lines = ["A,omega,n_tets,K_mean,C_mean,K_median,C_median,n_inverted"]
    lines += [
        f"{m['A']},{m['omega']},{m['n_tets']},{m['K_mean']},{m['C_mean']},{m['K_median']},{m['C_median']},"
        f"{m['n_inverted']}"
        for m in ms
    ]
    write_text(ctx.run_dir / "fig5.csv", "\n".join(lines) + "\n")
    return head
