"""Paper Fig. 1: radial stretching of the cube [-1,1]³ onto the ball and the cylinder (Eq. 22),
distributions of K, C and σ1..σ3, and how K̄ and the inverted count behave as N grows."""

import dataclasses

from voldist_jax.app import (
    MAP_KINDS,
    DomainConfig,
    MapConfig,
    curves,
    distribution_plots,
    is_int,
    make_domain,
    make_map,
    measure_cfg,
    need,
    one_of,
    render_map,
    robust_stats,
    write_fields_vtu,
)


@dataclasses.dataclass
class Params:
    n: list = dataclasses.field(default_factory=lambda: [4, 8, 16])
    maps: list = dataclasses.field(default_factory=lambda: ["cube-ball", "cube-cylinder"])
    split: int = 6

    def __post_init__(self):
        need(
            isinstance(self.n, list) and self.n and all(is_int(v) and v >= 1 for v in self.n),
            "n",
            "a non-empty list of integers >= 1",
            self.n,
        )
        need(isinstance(self.maps, list) and bool(self.maps), "maps", "a non-empty list", self.maps)
        for m in self.maps:
            one_of(m, "maps", MAP_KINDS)
        one_of(self.split, "split", (5, 6))


def run_point(cfg, ctx):
    out = {}
    for n in cfg.params.n:
        mesh = make_domain(DomainConfig(kind="cube", n=n, split=cfg.params.split))
        series = {}
        for kind in cfg.params.maps:
            y, _ = make_map(mesh, MapConfig(kind=kind))
            r = measure_cfg(mesh, y, cfg.measure)
            s = r.summary
            out[f"{kind}_N{n}"] = (
                {
                    k: s[k]
                    for k in ("K_mean", "C_mean", "H_mean", "K_max", "C_max", "K_p50", "K_p99", "n_inverted", "n_tets")
                }
                | robust_stats(r)
                | {"all_boundary_tets": int(mesh.all_boundary_tets.size), "K_tet_mean": s["K_tet_mean"]}
            )
            f = r.fields
            series[kind] = {
                "K": f["K_v"],
                "C": f["C_v"],
                "σ1": f["sigma_v"][:, 0],
                "σ2": f["sigma_v"][:, 1],
                "σ3": f["sigma_v"][:, 2],
            }
            if n == max(cfg.params.n):
                write_fields_vtu(ctx.point_dir / f"{kind}_N{n}.vtu", mesh, y, r)
                target = "ball" if kind == "cube-ball" else "cylinder"
                render_map(  # the cube and its image, and the middle section z = 0 (Fig. 1)
                    mesh, y, ctx.point_dir, prefix=f"{kind}_N{n}_", measurement=r, axis=2, offset=0.0,
                    title=f"Fig. 1: the cube [-1, 1]³ → the {target} (Eq. 22), N = {n}", log=ctx.log,
                )  # fmt: skip
        distribution_plots(
            ctx.point_dir / f"distributions_N{n}.png", series, title=f"cube N={n}: per-vertex distributions"
        )
    return out


def finish(cfg, results, ctx):
    m = results[0]["metrics"]
    ns = cfg.params.n
    ys = {}
    for kind in cfg.params.maps:
        ys[f"K̄ {kind}"] = [m[f"{kind}_N{n}"]["K_mean"] for n in ns]
        ys[f"C̄ {kind}"] = [m[f"{kind}_N{n}"]["C_mean"] for n in ns]
        ys[f"median K {kind}"] = [m[f"{kind}_N{n}"]["K_median"] for n in ns]
    curves(
        ctx.run_dir / "refinement.png",
        ns,
        ys,
        xlabel="N (hexes per side)",
        ylabel="dilatation (mean or median over vertices)",
        title="Cube maps under refinement: K̄, C̄ and median K",
    )
    return {
        k: {q: v[q] for q in ("K_mean", "C_mean", "K_median", "K_max", "n_inverted")}
        for k, v in m.items()
        if k.endswith(tuple(f"_N{n}" for n in ns))
    }
