"""Energies (known values, finite gradients), flip-free steps, and the optimizer's guarantees."""

import jax
import numpy as np
import pytest
from helpers import cube6, perturbed

import voldist_jax as vj
from voldist_jax.optim import optimize_map


@pytest.mark.parametrize("solver", ["lbfgs", "nonlinear_cg", "jaxopt_lbfgs"])
def test_perturbed_identity_returns_to_K_1(solver):
    m, y0 = perturbed(n=3, amp=0.12)
    assert vj.measure(m, y0).summary["K_max"] > 1.5
    r = optimize_map(m, y0, solver=solver, max_steps=200)
    s = vj.measure(r.mesh, r.points).summary
    assert s["K_max"] == pytest.approx(1.0, abs=2e-3) and s["n_inverted"] == 0
    b = m.is_boundary_vertex
    assert np.array_equal(r.points[b], y0[b])  # bitwise
    assert r.energy_after < r.energy_before


def test_sphere_boundary_slides_on_the_sphere():
    from voldist_jax.geometry import cube_ball_map

    m = cube6(3)
    y0 = cube_ball_map(m.points)
    r = optimize_map(m, y0, boundary="sphere", max_steps=60)
    b = m.is_boundary_vertex
    np.testing.assert_allclose(np.linalg.norm(r.points[b], axis=1), 1.0, atol=1e-9)
    assert r.n_inverted_after == 0 and r.energy_after <= r.energy_before


def test_optimize_map_runs_in_float64_even_without_x64():
    m, y0 = perturbed(n=3, amp=0.1)
    with jax.enable_x64(False):
        r = optimize_map(m, y0, max_steps=5)
    r64 = optimize_map(m, y0, max_steps=5)
    b = m.is_boundary_vertex
    assert r.points.dtype == np.float64 and np.array_equal(r.points[b], y0[b])
    np.testing.assert_allclose(r.points, r64.points, rtol=0, atol=1e-12)  # float32 would differ by ~1e-7
    assert r.energy_after == pytest.approx(r64.energy_after, rel=1e-12)


def test_fixed_boundary_with_split_lowers_mean_and_max_K_of_a_ball_map():
    """cube → ball: the corner slivers pin vertices; refined, the optimizer lowers K̄ and max K."""
    from voldist_jax.geometry import cube_ball_map

    m = cube6(4)
    y0 = cube_ball_map(m.points)
    start = vj.measure(m, y0).summary
    r = optimize_map(m, y0, boundary="fixed", split_boundary_tets=True, max_steps=80)
    after = vj.measure(r.mesh, r.points).summary
    assert r.n_split > 0 and r.n_pinned_vertices == 0 and r.n_inverted_after == 0
    assert after["K_mean"] < start["K_mean"] and after["K_max"] < start["K_max"]
    old = np.arange(m.n_vertices)[m.is_boundary_vertex]
    assert np.array_equal(r.points[old], y0[old])  # the original boundary, bitwise


@pytest.mark.slow
def test_bunny_ball_map_optimizes_to_an_injective_map_on_the_sphere(data):
    """The qc_tool bunny (not star-shaped): its ball map folds the boundary; sphere mode unfolds it."""
    from voldist_jax.geometry import ball_map

    m = vj.read_mesh(data("tets/qc_tool/bunny_attributes.t"))
    y0 = ball_map(m)
    start = vj.measure(m, y0).summary
    assert start["n_inverted"] > 100
    r = optimize_map(m, y0, boundary="sphere", max_steps=60)
    after = vj.measure(r.mesh, r.points).summary
    assert r.sphere_repair.n_folded_before > 0 and r.sphere_repair.ok
    assert r.n_inverted_after == 0 and after["n_inverted"] == 0
    assert after["K_mean"] < start["K_mean"] and after["K_max"] < start["K_max"]
    b = m.is_boundary_vertex
    np.testing.assert_allclose(np.linalg.norm(r.points[b], axis=1), 1.0, atol=1e-9)


def test_target_max_lowers_max_K_and_keeps_the_best_stage():
    """cube → ball, boundary fixed: the p-norm stages lower max K below the mean-optimal map's (measured 3.77 →
    2.43), with K̄ about the same; the result is the stage of lowest max K, the boundary bitwise."""
    from voldist_jax.geometry import cube_ball_map

    m = cube6(4)
    y0 = cube_ball_map(m.points)
    kw = dict(split_boundary_tets=True, max_steps=100)
    mean = optimize_map(m, y0, **kw)
    assert mean.target_max is None
    r = optimize_map(m, y0, target="max", max_p=16, max_steps_per_p=20, **kw)
    t = r.target_max
    assert [st["p"] for st in t["stages"]] == [2, 4, 8, 16]
    assert all(1 <= st["steps"] <= 20 for st in t["stages"])
    mo = t["mean_optimal"]
    assert mo["K_max"] == pytest.approx(vj.measure(mean.mesh, mean.points).summary["K_max"], rel=1e-5)
    after = vj.measure(r.mesh, r.points).summary
    kept = next(st for st in t["stages"] if st["p"] == t["kept"])
    assert after["K_max"] == pytest.approx(kept["K_max"], rel=1e-5)
    assert kept["K_max"] == min(st["K_max"] for st in t["stages"])
    assert after["K_max"] <= 0.8 * mo["K_max"] and after["K_mean"] <= 1.1 * mo["K_mean"]
    assert r.n_inverted_after == 0 and r.steps == mean.steps + sum(st["steps"] for st in t["stages"])
    steps = [h["step"] for h in r.history]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    old = np.arange(m.n_vertices)[m.is_boundary_vertex]
    assert np.array_equal(r.points[old], y0[old])
    assert "target max: max K" in r.message
