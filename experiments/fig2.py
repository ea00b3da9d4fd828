"""Paper Fig. 2: the parameter a of the radial ball map (Eq. 24) on a real model, with yz
cross-sections of source and image coloured by the qc dilatation K."""

import dataclasses

from voldist_jax.app import (
    MapConfig,
    cross_section,
    curves,
    is_number,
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
    a: list = dataclasses.field(default_factory=lambda: [0.5, 1.0, 2.0])
    section_axis: str = "x"  # the plane x = median(x) is the paper's yz section

    def __post_init__(self):
        need(
            isinstance(self.a, list) and self.a and all(is_number(v) and v > 0 for v in self.a),
            "a",
            "a non-empty list of finite numbers > 0",
            self.a,
        )
        one_of(self.section_axis, "section_axis", ("x", "y", "z"))


def run_point(cfg, ctx):
    mesh = make_domain(cfg.domain)
    ax = "xyz".index(cfg.params.section_axis)
    out = {"n_vertices": mesh.n_vertices, "n_tets": mesh.n_tets}
    for a in cfg.params.a:
        y, rep = make_map(mesh, MapConfig(kind="ball", a=a, center=cfg.map.center, radius=cfg.map.radius))
        r = measure_cfg(mesh, y, cfg.measure)
        s = r.summary
        out[f"a={a:g}"] = (
            {
                k: s[k]
                for k in ("K_mean", "C_mean", "K_max", "K_p50", "K_p99", "C_p50", "n_inverted", "n_inverted_vertices")
            }
            | robust_stats(r)
            | {"n_multi_hit": rep.n_multi_hit, "n_missed": rep.n_missed}
        )
        cross_section(
            ctx.point_dir / f"section_a{a:g}.png",
            mesh,
            y,
            r.fields["K_t"],
            axis=ax,
            title=f"ball map a={a:g}: per-tet K on the {'xyz'[ax]}-section",
        )
        write_fields_vtu(ctx.point_dir / f"ball_a{a:g}.vtu", mesh, y, r)
        render_map(  # the model, its ball image and the section through its inverted tets (Fig. 2)
            mesh, y, ctx.point_dir, prefix=f"ball_a{a:g}_", measurement=r, axis=ax,
            title=f"Fig. 2: {mesh.name} → the ball (Eq. 24), a = {a:g}", log=ctx.log,
        )  # fmt: skip
    return out


def finish(cfg, results, ctx):
    m = results[0]["metrics"]
    a = cfg.params.a
    curves(
        ctx.run_dir / "effect_of_a.png",
        a,
        {
            "median K": [m[f"a={v:g}"]["K_median"] for v in a],
            "median C": [m[f"a={v:g}"]["C_median"] for v in a],
            "C̄": [m[f"a={v:g}"]["C_mean"] for v in a],
        },
        xlabel="radial exponent a (Eq. 24)",
        ylabel="dilatation over vertices",
        title="Ball map of the model: distortion against the exponent a",
    )
    return {k: v for k, v in m.items() if k.startswith("a=")}
