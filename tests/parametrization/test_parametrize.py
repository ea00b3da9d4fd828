"""``parametrize``: injective ball maps of shapes that are not star-shaped, topology checks, the CLI verb."""

import json

import numpy as np
import pytest
import trimesh
from helpers import bent_tube

import voldist_jax as vj
from voldist_jax.app.cli import main
from voldist_jax.parametrization import PARAMETRIZE_OPTIMIZE, ParametrizeOptions, parametrize

QUICK = vj.OptimizeOptions.from_kwargs(PARAMETRIZE_OPTIMIZE, max_steps=15)


def _radial_folded(mesh) -> int:
    """Boundary triangles that a radial projection from the centroid folds (faces towards the center).

    For these shapes the centroid lies outside the volume, so the radial ball map itself is refused.
    """
    from voldist_jax.geometry import resolve_center
    from voldist_jax.optim.untangle import cone_volumes

    with pytest.raises(vj.MapError, match="outside"):
        vj.ball_map(mesh, center="centroid")
    c = resolve_center(mesh, "centroid")
    return int(np.sum(cone_volumes(mesh.points - c, mesh.boundary_faces) <= 0))


def _check_injective_result(r):
    assert r.injective and r.n_inverted_after == 0 and r.folded_boundary_after == 0
    assert r.genus == 0 and r.sphere_report.n_folded_after == 0
    assert np.all(vj.signed_volumes(r.points, r.mesh.tets) > 0)
    rad = np.linalg.norm(r.points[r.mesh.boundary_vertices] - r.center, axis=1)
    assert np.allclose(rad, r.radius, rtol=1e-9)  # the boundary lies on the sphere
    d = r.as_dict()
    for key in (
        "n_tets",
        "n_inverted_after",
        "K_mean",
        "K_max",
        "C_mean",
        "C_max",
        "K_p50",
        "C_p50",
        "seconds",
        "genus",
        "boundary_method",
        "folded_boundary_before",
        "folded_boundary_after",
        "stages",
    ):
        assert key in d
    assert d["descriptors"]["K_D_B3_upper"] == d["K_max"] >= d["K_mean"] >= 1.0


def test_genus_1_and_non_manifold_volumes_are_refused():
    torus = vj.tetrahedralize(trimesh.creation.torus(1.0, 0.4, major_sections=24, minor_sections=12), edge_length=0.2)
    with pytest.raises(vj.SurfaceError, match="genus 1"):
        parametrize(torus)
    a = vj.cube_mesh(1)
    b = a.points + np.array([2.0, 2.0, 0.0])  # touches a along the edge x = y = 1
    pts, inv = np.unique(np.r_[a.points, b], axis=0, return_inverse=True)
    tets = inv.ravel()[np.r_[a.tets, a.tets + len(a.points)]]
    two = vj.TetMesh(pts, tets, name="two cubes")
    with pytest.raises(vj.SurfaceError, match="non-manifold"):
        parametrize(two)


def test_cli_u_bend_surface_goes_through_pytetwild_and_comes_out_injective(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "ubend.obj"
    bent_tube(np.pi, size=0.15).export(src)
    out, js = tmp_path / "o.vtu", tmp_path / "o.json"
    rc = main(
        [
            "parametrize",
            str(src),
            "--out",
            str(out),
            "--json",
            str(js),
            "--edge-length",
            "0.15",
            "--max-steps",
            "10",
            "--quiet",
        ]
    )
    d = json.loads(js.read_text())
    assert rc == 0 and d["injective"] and d["n_inverted_after"] == 0 and d["folded_boundary_after"] == 0
    assert d["source_mesh"]["tetrahedralization"]["mesher"] == "pytetwild" and d["genus"] == 0
    assert d["descriptors"]["K_D_B3_upper"] == d["K_max"] >= d["K_mean"] >= 1.0
    m, y = vj.read_pair(tmp_path / "o.source.vtu", out)
    assert m.n_tets == d["n_tets"] and np.all(vj.signed_volumes(y, m.tets) > 0)
    c, r = np.asarray(d["center"]), d["radius"]
    assert np.allclose(np.linalg.norm(y[m.boundary_vertices] - c, axis=1), r, rtol=1e-9)
    assert _radial_folded(m) > 0.05 * len(m.boundary_faces)  # the radial map folds much of this boundary


def test_cli_refuses_a_torus_with_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "torus.obj"
    trimesh.creation.torus(1.0, 0.4, major_sections=24, minor_sections=12).export(src)
    assert main(["parametrize", str(src), "--out", str(tmp_path / "o.vtu"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("voldist: error:") and "genus 1" in err


def test_star_shaped_input_ends_no_worse_than_radial_start_and_optimize():
    mesh = vj.cube_mesh(3)
    opt = vj.OptimizeOptions.from_kwargs(PARAMETRIZE_OPTIMIZE, max_steps=30)
    new = parametrize(mesh, ParametrizeOptions(start="harmonic"), opt, progress=lambda s: None)
    old = parametrize(mesh, ParametrizeOptions(start="radial"), opt, progress=lambda s: None)
    assert new.injective and old.injective
    assert new.summary["K_mean"] <= 1.02 * old.summary["K_mean"]


def test_a_sliding_stage_that_is_not_injective_gives_way_to_the_held_map(monkeypatch):
    """If the sliding stage ends with an inverted tet or a folded boundary triangle, the held map is kept."""
    import dataclasses

    from voldist_jax.internal import pipeline as P

    real = P.optimize_map

    def folding(mesh, y, opt, **kw):
        res = real(mesh, y, opt, **kw)
        if opt.boundary != "sphere":
            return res
        pts = np.array(res.points)
        b = mesh.boundary_vertices[0]
        pts[b] = 2 * np.asarray(res.points).mean(0) - pts[b]  # through the center: its tets invert
        return dataclasses.replace(res, points=pts)

    monkeypatch.setattr(P, "optimize_map", folding)
    r = parametrize(vj.cube_mesh(2), optimize=QUICK, progress=lambda s: None)
    assert r.stages["sliding_rejected"] and r.injective
    assert np.all(vj.signed_volumes(r.points, r.mesh.tets) > 0)


def test_cli_parametrize_defaults_to_newton_held_then_sliding(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    src, out, js = tmp_path / "c.vtu", tmp_path / "o.vtu", tmp_path / "o.json"
    m = vj.cube_mesh(3)
    vj.write_mesh(src, m.points, m.tets)
    argv = ["parametrize", str(src), "--out", str(out), "--json", str(js), "--max-steps", "10"]
    assert main([*argv, "--quiet"]) == 0
    d = json.loads(js.read_text())
    assert d["injective"] and d["optimize"]["solver"] == "newton"
    assert d["optimize"]["options"]["boundary"] == "sphere"
    assert d["stages"]["optimize_held"]["steps"] >= 1  # the held stage ran first
    r = np.linalg.norm(vj.read_mesh(out).points[vj.read_mesh(out).boundary_vertices] - d["center"], axis=1)
    assert np.allclose(r, d["radius"], rtol=1e-12)  # the boundary slid on the sphere, and stayed on it

    # --boundary fixed holds the sphere map's boundary throughout: one stage
    assert main([*argv, "--boundary", "fixed", "--quiet"]) == 0
    d = json.loads(js.read_text())
    assert d["injective"] and "optimize_held" not in d["stages"]


@pytest.mark.slow
def test_sumner_cat_reference_comes_out_injective(data, tmp_path, monkeypatch):
    # the conformal sphere map crowds the legs into small caps (once 1e-15 of their area share; with the
    # Möbius normalization now 1.5e-3), the relaxation spreads them (to 0.074), and refined where the
    # untangling stalls, the map is injective (about 3 minutes on 2 cores)
    from voldist_jax.geometry import mesh_surface_keeping_topology

    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    mesh, _, _ = mesh_surface_keeping_topology(data("surfaces/sumner-cat/cat-reference.obj"), 0.04, target_tets=8000)
    res = parametrize(mesh, progress=lambda s: None)
    before, after = res.stages["sphere_relax"]["area_share_min"]
    assert after > max(10.0 * before, 1e-2)
    assert res.injective and res.n_inverted_after == 0 and res.folded_boundary_after == 0


def test_cli_target_max_runs_in_the_sliding_stage_and_lowers_max_K(tmp_path, monkeypatch):
    """``--target max``: the held stage minimizes the mean, the sliding stage then the p-norms of K; the result is
    injective and its max K is the lowest of the mean-optimal map's and the stages', both reported."""
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path / "cache"))
    src, out, js = tmp_path / "c.vtu", tmp_path / "o.vtu", tmp_path / "o.json"
    m = vj.cube_mesh(3)
    vj.write_mesh(src, m.points, m.tets)
    argv = ["parametrize", str(src), "--out", str(out), "--json", str(js), "--max-steps", "10"]
    assert main([*argv, "--target", "max", "--max-p", "4", "--max-steps-per-p", "10", "--quiet"]) == 0
    d = json.loads(js.read_text())
    tm = d["optimize"]["target_max"]
    assert d["injective"] and d["optimize"]["options"]["target"] == "max" and [s["p"] for s in tm["stages"]] == [2, 4]
    assert d["K_max"] == pytest.approx(min([tm["mean_optimal"]["K_max"]] + [s["K_max"] for s in tm["stages"]]),
                                       rel=1e-5)  # fmt: skip
    assert d["K_max"] < tm["mean_optimal"]["K_max"]  # measured: 2.727 → 2.601 (p = 4 kept)
    y = vj.read_mesh(out).points
    assert np.all(vj.signed_volumes(y, vj.read_mesh(tmp_path / "o.source.vtu").tets) > 0)
