"""voldist compare: one pair (files, JSON, exit codes), refusals (one line, exit 2), many shapes (matrices,
resume, shards)."""

import json

import numpy as np
import pytest

import voldist_jax as vj
from voldist_jax.app import label_separation, pair_list
from voldist_jax.app.cli import main
from voldist_jax.geometry import cube_mesh


def write_box(path, scale=(1.0, 0.75, 0.5)):
    m = cube_mesh(2)
    vj.write_mesh(path, m.points @ np.diag(scale), m.tets)
    return path


@pytest.fixture(scope="module")
def boxes(tmp_path_factory):
    d = tmp_path_factory.mktemp("shapes")
    return [
        write_box(d / "box-a.vtu"),
        write_box(d / "box-b.vtu", (2.0, 1.5, 1.0)),
        write_box(d / "slab-c.vtu", (1.0, 0.6, 0.3)),
    ]


def test_pair(boxes, tmp_path, capsys):
    out, js = tmp_path / "map.vtu", tmp_path / "map.json"
    rc = main(["compare", str(boxes[0]), str(boxes[1]), "--out", str(out), "--json", str(js), "--quiet"])
    assert rc == 0
    rep = json.loads(js.read_text())
    assert rep["injective"] and rep["K_AB_upper"] <= 1.01  # B is A scaled by 2
    assert {"start", "held", "via_ball", "stages", "alignment", "C_AB_upper", "K_mean", "C_mean"} <= set(rep)
    src = vj.read_mesh(tmp_path / "map.source.vtu")
    img = vj.read_mesh(out)
    assert src.n_vertices == img.n_vertices == len(vj.measure(src, img.points).fields["K_v"])
    assert vj.measure(src, img.points).summary["n_inverted"] == 0


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--out", "{0}"], "refusing to overwrite an input"),
        ([], "give --out MAP.vtu"),
        (["--out", "{t}/m.vtu", "--out-dir", "{t}/d"], "give --out MAP.vtu"),
        (["--out", "{t}/m.xyz"], "no writer"),
        (["--out-dir", "{t}/d", "--shard", "3/2"], "--shard"),
    ],
)
def test_refusals(boxes, tmp_path, capsys, extra, match):
    args = [a.format(str(boxes[0]), t=tmp_path) for a in extra]
    rc = main(["compare", str(boxes[0]), str(boxes[1]), *args, "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("voldist: error:") and match in err[0], err


def test_one_shape_refused(boxes, capsys):
    assert main(["compare", str(boxes[0]), "--out-dir", "x", "--quiet"]) == 2
    assert "at least two shapes" in capsys.readouterr().err


def test_many_resume_and_shards(boxes, tmp_path, capsys):
    d = tmp_path / "cmp"
    shapes = [str(p) for p in boxes]
    assert main(["compare", *shapes, "--out-dir", str(d), "--shard", "1/2", "--quiet"]) == 0
    assert len(list((d / "pairs").glob("*.json"))) == 2 and not (d / "matrix.json").exists()
    assert main(["compare", *shapes, "--out-dir", str(d), "--shard", "2/2", "--quiet"]) == 0
    mat = json.loads((d / "matrix.json").read_text())
    assert mat["names"] == ["box-a", "box-b", "slab-c"] and mat["labels"] == ["box", "box", "slab"]
    k = np.asarray(mat["K_max"])
    assert np.allclose(k, k.T) and np.all(np.diag(k) == 1) and k[0, 1] <= 1.01 and k[0, 2] > 1.01
    assert (d / "distances.png").stat().st_size > 0 and (d / "K_max.csv").exists()
    assert (d / "distances_C_mean.png").stat().st_size > 0
    assert set(mat["balls"]) == set(mat["names"]) and all(b["K_max"] >= 1 for b in mat["balls"].values())
    sep = mat["separation"]
    assert {"log K_max", "log C_mean", "via-ball: log max K, log max C of the ball maps"} <= set(sep)
    assert sep["log K_max"]["nn_accuracy"] == pytest.approx(2 / 3)  # box-a, box-b nearest each other; slab-c not
    assert len(list((d / "balls").glob("*.npz"))) == 3
    before = (d / "pairs" / "box-a__box-b.json").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["compare", *shapes, "--out-dir", str(d)]) == 0  # resumed: nothing left to do
    assert "3 done" in capsys.readouterr().err
    assert (d / "pairs" / "box-a__box-b.json").stat().st_mtime_ns == before


def test_pair_list_and_separation():
    assert pair_list(3) == [(0, 1), (0, 2), (1, 2)] and pair_list(3, (1, 2)) == [(0, 1), (1, 2)]
    d = np.array([[0, 1, 3], [1, 0, 3], [3, 3, 0.0]])
    s = label_separation(["a", "a", "b"], d)
    assert s["ratio_inter_intra"] == 3.0 and s["nn_accuracy"] == pytest.approx(2 / 3)


def test_fig6_pairs_finish_reports_direct_and_via_ball():
    """fig6_pairs' headline: the separation of each distance of matrix.json, beside fig6's via-ball figures."""
    from voldist_jax.experiments import fig6_pairs

    seps = {
        k: {"ratio_inter_intra": 2.0, "nn_accuracy": 0.5}
        for k in (
            "log K_max",
            "log C_mean",
            "log K_max, log C_mean",
            "via-ball: log max K of the ball maps",
            "via-ball: log max K, log max C of the ball maps",
        )
    }
    metrics = {"n_pairs": 28, "n_injective": 27, "seconds_mean": 50.0, "separation": seps}
    head = fig6_pairs.finish(None, [{"metrics": metrics}], None)
    assert head["direct_logK_ratio"] == 2.0 and head["viaball_logK_logC_1nn"] == 0.5
    assert head["viaball_fig6_ratio"] == 2.33 and head["n_injective"] == 27
