"""Readers/writers on the real qc_tool and ABCD files, and the `voldist measure` contract."""

import json

import numpy as np
import pytest

import voldist_jax as vj
from voldist_jax import SUMMARY_KEYS
from voldist_jax.app.cli import main
from voldist_jax.geometry import read_raw


def test_qc_tool_index_bases(data):
    """bunny_attributes.t numbers vertices from 1, bunny_to_ball.t from 0; both give the same tets."""
    a = read_raw(data("tets/qc_tool/bunny_attributes.t"))
    b = read_raw(data("tets/qc_tool/bunny_to_ball.t"))
    assert a.points.shape == b.points.shape == (2651, 3)
    np.testing.assert_array_equal(a.tets, b.tets)
    assert a.tets.min() == 0 and a.tets.max() == 2650
    assert "attr0" in a.point_data and a.point_data["attr0"].shape == (2651,)
    mesh, y = vj.read_pair(data("tets/qc_tool/bunny_attributes.t"), data("tets/qc_tool/bunny_to_ball.t"))
    r = vj.measure(mesh, y)
    assert r.summary["n_inverted"] == 155  # the radial map of the bunny flips 155 of 11,361 tets
    assert r.summary["r_target"] == pytest.approx(0.6903, abs=1e-3)


def test_qc_tool_one_tet_by_id(data):
    r = read_raw(data("tets/qc_tool/tet_one_attribute.t"))
    np.testing.assert_array_equal(r.tets, [[1, 0, 2, 3]])
    np.testing.assert_allclose(r.point_data["attr0"], [0, 1, 2, -1])


@pytest.mark.parametrize(
    "stem,n_flipped,n_flat",
    [("twisted_3d_bar_12K", 1749, 2977), ("twisted_3d_bar_30K", 104, 0), ("wrench_bended_3d", 322, 0)],
)
def test_abcd_pairs(data, stem, n_flipped, n_flat):
    mesh, y = vj.read_pair(data(f"tets/abcd/{stem}_s.mat"), data(f"tets/abcd/{stem}_t.mat"))
    assert mesh.tets.min() == 0  # 1-based T converted
    vol = vj.signed_volumes(y, mesh.tets)
    assert int((vol < -1e-14).sum()) == n_flipped  # as PROVENANCE.md states
    assert int((np.abs(vol) <= 1e-14).sum()) == n_flat
    r = vj.measure(mesh, y)
    assert r.summary["n_inverted"] == n_flipped + n_flat  # det <= 0 to working precision


def test_negative_mesh_reoriented_source_and_image_alike(tmp_path):
    m = vj.one_tet()
    neg = m.tets[:, [1, 0, 2, 3]]
    y = m.points @ np.diag([2.0, 1.0, 1.0])
    vj.write_mesh(tmp_path / "s.vtu", m.points, neg)
    vj.write_mesh(tmp_path / "t.vtu", y, neg)
    with pytest.warns(vj.OrientationNotice):
        mesh, yy = vj.read_pair(tmp_path / "s.vtu", tmp_path / "t.vtu")
    r = vj.measure(mesh, yy)
    assert r.summary["n_inverted"] == 0 and r.summary["K_max"] == pytest.approx(4.0)


@pytest.mark.parametrize("ext", [".vtu", ".vtk", ".msh", ".mesh", ".t"])
def test_roundtrip_formats(tmp_path, ext):
    rng = np.random.default_rng(0)
    P = rng.normal(size=(8, 3))
    from scipy.spatial import Delaunay

    T = Delaunay(P).simplices
    vj.write_mesh(tmp_path / f"m{ext}", P, T)
    r = read_raw(tmp_path / f"m{ext}")
    np.testing.assert_allclose(r.points, P, rtol=1e-12 if ext != ".mesh" else 1e-6)
    np.testing.assert_array_equal(r.tets, T)


def test_vtu_fields(tmp_path):
    import meshio

    m = vj.one_tet()
    r = vj.measure(m, m.points * 2)
    from voldist_jax.geometry import fields_for_vtu

    pd, cd = fields_for_vtu(r.fields)
    vj.write_mesh(tmp_path / "f.vtu", m.points, m.tets, pd, cd)
    back = meshio.read(tmp_path / "f.vtu")
    assert {"K", "C", "H", "sigma1", "det"} <= set(back.point_data) and "K" in back.cell_data


BAD_FILES = [
    (
        "bad.t",
        "Vertex 0 0 0 0\nVertex 1 1 0 0\nVertex 2 0 1 0\nVertex 3 0 0 x\nTet 0 0 1 2 3\n",
        "bad.t:4: cannot parse",
    ),
    (
        "ids.t",
        "Vertex 0 0 0 0\nVertex 1 1 0 0\nVertex 2 0 1 0\nVertex 3 0 0 1\nTet 0 0 1 2 9\n",
        "Vertex IDs that do not exist",
    ),
    ("kw.t", "Vertex 0 0 0 0\nEdge 0 1\n", "unknown keyword 'Edge'"),
    ("empty.t", "# nothing\n", "need both"),
]


@pytest.mark.parametrize("name,text,msg", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_files_raise_format_errors(tmp_path, name, text, msg):
    (tmp_path / name).write_text(text)
    with pytest.raises(vj.MeshFormatError, match=msg):
        read_raw(tmp_path / name)


def test_pair_with_different_tets_is_rejected(tmp_path):
    m = vj.one_tet()
    vj.write_mesh(tmp_path / "s.t", m.points, m.tets)
    vj.write_mesh(tmp_path / "t.t", m.points, m.tets[:, [0, 2, 1, 3]])
    with pytest.raises(vj.MapError, match="1 tets differ"):
        vj.read_pair(tmp_path / "s.t", tmp_path / "t.t")


def test_cli_measure_json_keys_and_vtu(data, tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(
        [
            "measure",
            str(data("tets/qc_tool/bunny_attributes.t")),
            str(data("tets/qc_tool/bunny_to_ball.t")),
            "--json",
            str(out),
            "--vtu",
            str(tmp_path / "r.vtu"),
        ]
    )
    assert rc == 0
    d = json.loads(out.read_text())
    assert set(SUMMARY_KEYS) <= set(d)
    assert d["n_tets"] == 11361 and d["n_inverted"] == 155 and d["n_vertices"] == 2651
    assert d["K_max"] >= d["K_p99"] >= d["K_p50"] >= 1.0
    assert d["Cb_mean"] == pytest.approx(d["C_mean"] / d["k"])
    txt = capsys.readouterr().out
    assert "inverted tets" in txt and "left out of the vertex statistics" in txt


def test_cli_measure_sampled_and_errors(tmp_path, capsys):
    m = vj.one_tet()
    vj.write_mesh(tmp_path / "s.vtu", m.points, m.tets)
    vj.write_mesh(tmp_path / "t.vtu", m.points * [2.0, 1, 1], m.tets)
    assert (
        main(
            [
                "measure",
                str(tmp_path / "s.vtu"),
                str(tmp_path / "t.vtu"),
                "--sigma",
                "sampled",
                "--directions",
                "500",
                "--weights",
                "uniform",
                "--json",
                str(tmp_path / "j.json"),
            ]
        )
        == 0
    )
    d = json.loads((tmp_path / "j.json").read_text())
    assert d["K_mean"] == pytest.approx(4.0, rel=1e-2) and d["options"]["sigma"] == "sampled"
    assert main(["measure", str(tmp_path / "s.vtu"), str(tmp_path / "nope.vtu")]) == 2
    assert "not found" in capsys.readouterr().err
    # refuses to overwrite an input
    assert main(["measure", str(tmp_path / "s.vtu"), str(tmp_path / "t.vtu"), "--json", str(tmp_path / "s.vtu")]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err
