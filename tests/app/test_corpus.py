"""``voldist parametrize A B ... --out-dir DIR``: one process, a report per shape, a results table, resume, shards."""

import csv
import json

import numpy as np
import pytest
import trimesh

import voldist_jax as vj
from voldist_jax.app.cli import main


@pytest.fixture
def shapes(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "in"
    src.mkdir()
    paths = []
    for name, n in (("cube2", 2), ("cube3", 3)):
        m = vj.cube_mesh(n)
        vj.write_mesh(src / f"{name}.vtu", m.points, m.tets)
        paths.append(str(src / f"{name}.vtu"))
    torus = src / "torus.obj"  # genus 1: parametrize refuses it, and the corpus goes on
    trimesh.creation.torus(1.0, 0.4, major_sections=16, minor_sections=8).export(torus)
    paths.insert(1, str(torus))
    return paths


def _run(paths, out, *extra, quiet=True):
    return main(["parametrize", *paths, "--out-dir", str(out), "--max-steps", "5", *(["--quiet"] * quiet), *extra])


def _rows(out):
    with open(out / "results.csv") as f:
        return {r["shape"]: r for r in csv.DictReader(f)}


def test_corpus_reports_every_shape_and_goes_on_past_a_failure(shapes, tmp_path):
    out = tmp_path / "out"
    assert _run(shapes, out) == 1  # the torus failed
    rows = _rows(out)
    assert sorted(rows) == ["cube2", "cube3", "torus"]
    assert "genus 1" in rows["torus"]["error"] and rows["torus"]["injective"] == "False"
    table = json.loads((out / "results.json").read_text())
    assert [r["shape"] for r in table["rows"]] == ["cube2", "torus", "cube3"]
    for name, n in (("cube2", 2), ("cube3", 3)):
        r, rep = rows[name], json.loads((out / f"{name}.json").read_text())
        assert r["injective"] == "True" and r["error"] == "" and int(r["n_tets"]) == rep["n_tets"]
        assert float(r["K_max"]) >= float(r["K_mean"]) >= 1.0 and float(r["seconds"]) > 0
        assert float(r["seconds_optimize"]) > 0  # a column per stage
        src = out / f"{name}.source.vtu"
        mesh = vj.read_mesh(src) if src.exists() else vj.cube_mesh(n)
        y = vj.read_mesh(out / f"{name}.vtu").points
        assert mesh.n_tets == rep["n_tets"] and np.all(vj.signed_volumes(y, mesh.tets) > 0)


def test_corpus_resumes_and_shards_merge_by_a_plain_rerun(shapes, tmp_path, capsys):
    out = tmp_path / "out"
    good = [shapes[0], shapes[2]]
    assert _run(good, out, "--shard", "2/2") == 0
    assert sorted(_rows(out)) == ["cube3"]  # only the second shape
    stamp = (out / "cube3.json").stat().st_mtime_ns
    capsys.readouterr()
    assert _run(good, out, quiet=False) == 0  # the merge: runs the first shape only
    assert "1 done, 1 to run" in capsys.readouterr().err
    assert sorted(_rows(out)) == ["cube2", "cube3"]
    assert (out / "cube3.json").stat().st_mtime_ns == stamp  # not run again
    capsys.readouterr()
    assert _run(good, out, quiet=False) == 0
    assert "2 done, 0 to run" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra,msg",
    [
        (["--out", "x.vtu"], "drop --out"),
        (["--shard", "3/2"], "1 <= I <= N"),
    ],
)
def test_corpus_refusals(shapes, tmp_path, capsys, extra, msg):
    assert _run(shapes[:1], tmp_path / "out", *extra) == 2
    assert msg in capsys.readouterr().err


def test_one_shape_mode_refuses_several_sources_and_corpus_flags(shapes, tmp_path, capsys):
    assert main(["parametrize", *shapes[:2], "--out", str(tmp_path / "o.vtu"), "--quiet"]) == 2
    assert "use --out-dir" in capsys.readouterr().err
    assert main(["parametrize", shapes[0], "--out", str(tmp_path / "o.vtu"), "--shard", "1/2"]) == 2
    assert "go with --out-dir" in capsys.readouterr().err
    assert main(["parametrize", shapes[0], "--quiet"]) == 2
    assert "--out-dir DIR" in capsys.readouterr().err


def test_duplicate_names_are_refused(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    m = vj.cube_mesh(2)
    for d in ("a", "b"):
        vj.write_mesh(tmp_path / d / "s.vtu", m.points, m.tets)
    argv = ["parametrize", str(tmp_path / "a/s.vtu"), str(tmp_path / "b/s.vtu"), "--out-dir", str(tmp_path / "o")]
    assert main(argv) == 2
    assert "distinct file names" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="issue 33: thin_000 (10 thin limbs, 13k tets) is not injective: the untangling stalls (1,007 s in "
    "benchmarks/bench_corpus.py); remove this mark when the harder family untangles",
)
def test_a_random_corpus_comes_out_injective(tmp_path, monkeypatch):
    """Issue 33's robustness corpus in small: 7 ordinary random shapes and 3 of the harder family (10–16 thin
    limbs), one process; every map injective (benchmarks/bench_corpus.py runs the larger corpus)."""
    pytest.importorskip("skimage", reason="random_limb_shape needs scikit-image (the test extra installs it)")
    from voldist_jax.geometry import random_limb_shape

    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    paths = []
    for family, seeds in (("limbs", range(7)), ("thin", range(3))):
        for seed in seeds:
            s = random_limb_shape(seed, family)
            paths.append(tmp_path / f"{family}_{seed:03d}.obj")
            trimesh.Trimesh(s.vertices, s.faces, process=False).export(paths[-1])
    rc = main(["parametrize", *map(str, paths), "--out-dir", str(tmp_path / "maps"), "--quiet"])
    rows = _rows(tmp_path / "maps")
    bad = {k: r["error"] or f"K_max {r['K_max']}" for k, r in rows.items() if r["injective"] != "True"}
    assert rc == 0 and len(rows) == 10 and not bad, bad
