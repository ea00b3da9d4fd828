"""Energies (known values, finite gradients), flip-free steps, and the optimizer's guarantees."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import cube6, perturbed

import voldist_jax as vj
from voldist_jax.optim import optimize_map
from voldist_jax.optim.untangle import untangle_energy


def test_untangles_an_inverted_start_and_keeps_boundary():
    m, y0 = perturbed(n=3, amp=0.0)
    center = np.flatnonzero(~m.is_boundary_vertex)
    y0 = y0.copy()
    y0[center[0]] += [0.9, 0.0, 0.0]  # fold the ring of one interior vertex
    n0 = vj.measure(m, y0).summary["n_inverted"]
    assert n0 > 0
    r = optimize_map(m, y0, max_steps=50)
    assert r.n_inverted_start == n0 and r.untangled and r.n_inverted_after == 0
    assert (vj.signed_volumes(r.points, r.mesh.tets) > 0).all()
    b = m.is_boundary_vertex
    assert np.array_equal(r.points[b], y0[b])


def test_cannot_untangle_is_reported_not_raised():
    m = cube6(1)  # every vertex is on the boundary: nothing can move
    y0 = m.points.copy()
    y0[0] = [2.0, 2.0, 2.0]
    r = optimize_map(m, y0, max_steps=10)
    assert not r.untangled and r.n_inverted_after > 0 and "could not untangle" in r.message
    np.testing.assert_array_equal(r.points, y0)


def test_untangle_energy_finite_on_inverted():
    m, y0 = perturbed(n=2, amp=0.0)
    rest = vj.rest_geometry(m)
    y = jnp.asarray(y0).at[0].set(jnp.array([3.0, 3.0, 3.0]))
    v = untangle_energy(rest, y, 0.1)
    g = jax.grad(lambda y: untangle_energy(rest, y, 0.1))(y)
    assert np.isfinite(float(v)) and np.isfinite(np.asarray(g)).all()


def test_unfixable_inverted_tets_are_left_out_and_the_rest_optimized():
    m, y0 = perturbed(n=3, amp=0.1, seed=3)
    allb = m.all_boundary_tets
    # invert one all-boundary tet by moving one of its corner vertices through the opposite face
    t = m.tets[allb[0]]
    y0 = y0.copy()
    face = y0[t[1:]].mean(0)
    y0[t[0]] = face + 1.5 * (face - y0[t[0]])
    n0 = vj.measure(m, y0).summary["n_inverted"]
    assert n0 > 0
    r = optimize_map(m, y0, max_steps=60, split_boundary_tets=False, untangle_steps=3)
    assert not r.untangled and "could not untangle" in r.message
    assert 0 < r.n_inverted_after <= n0 and r.steps > 0
    hist = [h["energy"] for h in r.history]
    assert hist[-1] < hist[0]  # the part of the map that can move was optimized
    b = m.is_boundary_vertex
    assert np.array_equal(r.points[b], y0[b])


def _folded_ball_map():
    """cube6(3) → ball with one boundary vertex pulled inside the ball and one moved across a neighbour."""
    from voldist_jax.geometry import cube_ball_map

    m = cube6(3)
    y = cube_ball_map(m.points)
    b = m.boundary_vertices
    f = m.boundary_faces
    v = int(f[0, 0])
    w = int(f[0, 1])
    y[v] = 2 * y[w] - y[v]
    y[v] /= np.linalg.norm(y[v])  # still on the sphere, but across its neighbour: folds triangles
    u = int(next(x for x in b if x not in (v, w)))
    y[u] *= 0.8  # off the sphere, inside the ball (as a radial map of a non-star-shaped domain does)
    return m, y, u


def test_sphere_repair_unfolds_the_boundary_image():
    from voldist_jax.optim.untangle import cone_volumes, untangle_boundary_on_sphere

    m, y, u = _folded_ball_map()
    b = m.boundary_vertices
    rep = untangle_boundary_on_sphere(m, y, np.zeros(3), 1.0)
    assert rep.n_off_sphere == 1 and rep.n_folded_before > 0 and rep.ok
    np.testing.assert_allclose(np.linalg.norm(rep.points[b], axis=1), 1.0, atol=1e-12)
    assert (cone_volumes(rep.points, m.boundary_faces) > 0).all()
    interior = ~m.is_boundary_vertex
    assert np.array_equal(rep.points[interior], y[interior])  # only the boundary moved


def test_sphere_mode_optimizes_a_folded_start_to_an_injective_map():
    m, y, u = _folded_ball_map()
    assert vj.measure(m, y).summary["n_inverted"] > 0
    r = optimize_map(m, y, boundary="sphere", max_steps=40)
    assert r.sphere_repair.ok and r.untangled and r.n_inverted_after == 0
    assert (vj.signed_volumes(r.points, r.mesh.tets) > 0).all()
    b = m.is_boundary_vertex
    np.testing.assert_allclose(np.linalg.norm(r.points[b], axis=1), 1.0, atol=1e-9)
