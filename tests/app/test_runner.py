"""Configs are strict; every shipped config validates; a tiny variant of each experiment runs end to end."""

import json
import re

import numpy as np
import pytest
from conftest import REPO

import voldist_jax as vj
from voldist_jax import ConfigError
from voldist_jax.app.cli import main
from voldist_jax.internal import runner

load_config, run_experiment = runner.load_config, runner.run_experiment

CONFIGS = sorted((REPO / "configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_every_shipped_config_validates(path):
    cfg, mod = load_config(path)
    assert cfg.name and hasattr(mod, "run_point")


@pytest.mark.parametrize(
    "override,msg",
    [
        ("optimize.lamda=2", "unknown key 'optimize.lamda' (did you mean 'lam'?)"),
        ("domain.kind=torus", "domain.kind: must be one of"),
        ("optimize.max_steps=ten", "expected an integer"),
        ("bogus=1", "unknown key 'bogus'"),
        ("params.nn=[1]", "unknown key 'params.nn' (did you mean 'n'?)"),
    ],
)
def test_strict_errors_name_valid_keys(override, msg):
    with pytest.raises(ConfigError, match=re.escape(msg)):
        load_config(REPO / "configs" / "fig1.yaml", [override])


def test_fig6_mesher_is_checked_by_check_config():
    with pytest.raises(ConfigError, match="mesher: must be one of"):
        load_config(REPO / "configs" / "fig6.yaml", ["params.mesher=gmsh"])


def test_unknown_key_in_file(tmp_path):
    (tmp_path / "c.yaml").write_text("name: x\nexperiment: fig1\nmesure: {}\n")
    with pytest.raises(ConfigError, match="did you mean 'measure'"):
        load_config(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text("name: x\nexperiment: nope\n")
    with pytest.raises(ConfigError, match="unknown experiment 'nope'"):
        load_config(tmp_path / "d.yaml")


def _metrics(run_dir):
    return json.loads((run_dir / "metrics.json").read_text())


def test_tiny_optimize_sweep_and_resume(tmp_path):
    sets = [
        "domain.kind=cube",
        "domain.n=3",
        "map.kind=cube-ball",
        "optimize.max_steps=5",
        "optimize.report_every=1",
        "sweep={optimize.lam: [0.5, 2.0]}",
    ]
    run = run_experiment(REPO / "configs" / "optimize.yaml", sets, out=tmp_path, progress=False)
    m = _metrics(run)
    assert len(m["points"]) == 2 and all(p["after"]["n_inverted"] == 0 for p in m["points"])
    for f in ("config.yaml", "points.csv", "sweep.png"):
        assert (run / f).exists(), f
    assert list(run.glob("*-after.vtu")) and list(run.glob("*-energy.png"))
    # a second (or resumed) run reuses finished points: their metrics files are not rewritten
    done = sorted((tmp_path / "optimize" / "points").glob("*/metrics.json"))
    stamps = [p.stat().st_mtime_ns for p in done]
    done[1].unlink()  # as if the run had been interrupted before the second point finished
    run2 = run_experiment(REPO / "configs" / "optimize.yaml", sets, out=tmp_path, progress=False)
    assert done[0].stat().st_mtime_ns == stamps[0] and done[1].exists()
    assert run2 != run and len(_metrics(run2)["points"]) == 2


def test_tiny_default_wave_via_cli(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    rc = main(
        [
            "run",
            str(REPO / "configs" / "default.yaml"),
            "--out",
            str(tmp_path),
            "--quiet",
            "--set",
            "domain.resolution=2",
            "--set",
            "domain.edge_length=0.3",
            "--set",
            "optimize.max_steps=5",
        ]
    )
    assert rc == 0
    (run,) = (tmp_path / "default").glob("2*")
    p = _metrics(run)["points"][0]
    assert p["after"]["n_inverted"] == 0 and p["n_tets"] > 0


def test_tiny_fig1(tmp_path):
    run = run_experiment(REPO / "configs" / "fig1.yaml", ["params.n=[2, 3]"], out=tmp_path, progress=False)
    h = _metrics(run)["headline"]
    assert h["cube-ball_N3"]["n_inverted"] == 0 and h["cube-ball_N3"]["K_mean"] > 1
    assert (run / "refinement.png").exists() and (run / "distributions_N3.png").exists()


def test_tiny_fig2(tmp_path, data):
    data("tets/qc_tool/bunny_attributes.t")
    run = run_experiment(REPO / "configs" / "fig2.yaml", ["params.a=[1.0, 2.0]"], out=tmp_path, progress=False)
    h = _metrics(run)["headline"]
    assert h["a=1"]["n_inverted"] > 0  # the bunny is not star-shaped about its bbox center
    assert (run / "section_a2.png").exists() and (run / "ball_a2_overview_K.png").exists()  # the paper-style render


def test_tiny_fig5(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    run = run_experiment(
        REPO / "configs" / "fig5.yaml",
        [
            "domain.resolution=2",
            "domain.edge_length=0.3",
            "params.amplitudes=[0.05, 0.1, 0.15]",
            "params.frequencies=[2, 3]",
            "params.fixed_frequency=2",
            "params.fixed_amplitude=0.1",
        ],
        out=tmp_path,
        progress=False,
    )
    h = _metrics(run)["headline"]
    assert "C_mean_vs_A_deg1" in h and (run / "fig5_vs_A.png").exists() and (run / "fig5.csv").exists()


@pytest.mark.slow
def test_tiny_fig6(tmp_path, data, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    data("surfaces/sumner-cat/cat-reference.obj")
    shapes = (
        "params.shapes={cat-reference: data:surfaces/sumner-cat/cat-reference.obj, "
        "lion-reference: data:surfaces/sumner-lion/lion-reference.obj}"
    )
    run = run_experiment(
        REPO / "configs" / "fig6.yaml",
        [shapes, "params.edge_length=0.15", "params.target_tets=null", "params.optimize=false"],
        out=tmp_path,
        progress=False,
    )
    h = _metrics(run)["headline"]
    assert "best_descriptor" in h and (run / "plane_paper_means_ball_map.png").exists()


def test_notebook_executes_and_its_outputs_hold():
    """The notebook runs, and what it prints is what it claims: the loss falls, no tet flips, K̄ is scale-free."""
    import nbclient
    import nbformat

    nb = nbformat.read(REPO / "experiments" / "differentiable_loss.ipynb", as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3").execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    k_start = float(re.search(r"K̄ of the start map: ([0-9.]+)", text).group(1))
    cube = vj.cube_mesh(3)
    assert k_start == pytest.approx(vj.measure(cube, vj.cube_ball_map(cube.points)).summary["K_mean"], rel=1e-5)
    assert re.search(r"loss (\S+) grad finite: True", text)
    before, after = map(float, re.search(r"loss: ([0-9.]+) -> ([0-9.]+)", text).groups())
    assert after < before
    k_after, inverted = re.search(r"after: K̄ = ([0-9.]+), inverted tets = (\d+)", text).groups()
    assert int(inverted) == 0 and float(k_after) < k_start
    kbar = [float(v) for v in re.search(r"\[([^\]]+)\]", text.split("after:")[1]).group(1).split()]
    assert len(kbar) == 3 and max(kbar) - min(kbar) < 1e-9 * max(kbar)


def test_two_shards_and_a_merge_equal_one_run(tmp_path):
    sets = [
        "domain.kind=cube",
        "domain.n=2",
        "map.kind=cube-ball",
        "optimize.max_steps=3",
        "sweep={optimize.lam: [0.5, 1.0, 2.0]}",
    ]
    cfg = REPO / "configs" / "optimize.yaml"
    one = _metrics(run_experiment(cfg, sets, out=tmp_path / "one", progress=False))
    shared = tmp_path / "shared"
    s1 = _metrics(run_experiment(cfg, sets, out=shared, progress=False, shard=(1, 2)))
    s2 = _metrics(run_experiment(cfg, sets, out=shared, progress=False, shard=(2, 2)))
    assert [p["point"]["optimize.lam"] for p in s1["points"]] == [0.5, 2.0]
    assert [p["point"]["optimize.lam"] for p in s2["points"]] == [1.0]
    merged = _metrics(run_experiment(cfg, sets, out=shared, progress=False))  # every point cached

    def strip(m):  # timings differ between runs; everything else must match
        drop = {"seconds"}
        return json.loads(
            json.dumps(m["headline"]["table"], default=str),
            object_hook=lambda d: {k: v for k, v in d.items() if k not in drop},
        )

    assert strip(merged) == strip(one)
    assert [p["after"] for p in merged["points"]] == [p["after"] for p in one["points"]]


def test_fig6_finish_separates_and_draws_both_planes(tmp_path):
    """fig6's analysis on made-up descriptors: cats and lions apart in the optimized plane only."""
    import types

    from voldist_jax.experiments import fig6

    keys = ("K_mean", "C_mean", "K_median", "C_median", "K_log_mean", "C_log_mean", "K_max", "C_max")

    def point(name, ball, opt):
        return {
            "metrics": {
                "shape": name,
                "animal": name.split("-")[0],
                "ball": dict.fromkeys(keys, 1.0) | {"K_mean": ball[0], "C_mean": ball[1]},
                "optimized": dict.fromkeys(keys, 1.0) | {"K_mean": opt[0], "C_mean": opt[1]},
            }
        }

    results = [
        point("cat-a", (2.0, 2.0), (2.0, 2.0)),
        point("cat-b", (8.0, 8.0), (2.2, 2.0)),
        point("lion-a", (2.1, 2.0), (8.0, 8.0)),
        point("lion-b", (8.2, 8.0), (8.4, 8.0)),
    ]
    head = fig6.finish(None, results, types.SimpleNamespace(run_dir=tmp_path))
    assert head["means (optimized map)"]["nn_accuracy"] == 1.0
    assert head["paper means (ball map)"]["nn_accuracy"] == 0.0
    # intra: log distances within the animals; inter: across (hand-computed in log coordinates)
    d_cat, d_lion = np.log(2.2 / 2.0), np.log(8.4 / 8.0)
    assert head["means (optimized map)"]["intra_mean"] == pytest.approx((d_cat + d_lion) / 2)
    assert head["best_descriptor"] == "means (optimized map)"
    assert (tmp_path / "fig6_ball_vs_optimized.png").stat().st_size > 0


def test_release_compiled_programs_frees_jax_caches_past_the_limit():
    import jax
    import jax.numpy as jnp

    from voldist_jax.internal import jaxsetup

    memory_mappings, release_compiled_programs = jaxsetup.memory_mappings, jaxsetup.release_compiled_programs

    if memory_mappings() == 0:
        pytest.skip("no /proc/self/maps on this platform")
    from conftest import lowered_programs

    f = jax.jit(lambda x: x + 1)
    f(jnp.ones(3))
    with lowered_programs() as traced:
        assert not release_compiled_programs(10**9)  # under the limit: kept
        f(jnp.ones(3))
    assert traced == []
    assert release_compiled_programs(0)  # over it: freed, so the next call traces and compiles again
    with lowered_programs() as traced:
        f(jnp.ones(3))
    assert traced != []
