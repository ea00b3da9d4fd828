"""Energies (known values, finite gradients), flip-free steps, and the optimizer's guarantees."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_core import cube6

import voldist_jax as vj
from voldist_jax.internal import energies as E
from voldist_jax.internal import refine as _refine
from voldist_jax.optim import max_feasible_step, optimize_map
from voldist_jax.optim.untangle import untangle_energy

split_all_boundary_tets = _refine._split_at_centroids

# energy, matrix, expected value (by hand)
ENERGY_CASES = [
    ("K", np.eye(3), 1.0),
    ("K", np.diag([2.0, 1, 1]), 4.0),
    ("C", 2 * np.eye(3), 2.0),
    ("H", np.diag([3.0, 2, 1]), 3.0),
    ("K+lambda*C", np.diag([2.0, 1, 1]), 4.0 + 2.0),
    ("symmetric_dirichlet", np.eye(3), 6.0),
    ("symmetric_dirichlet", np.diag([2.0, 1, 1]), 4 + 0.25 + 4),
    ("exp_symmetric_dirichlet", np.eye(3), 1.0),
    ("conformal_amips", 3 * np.eye(3), 1.0),
    ("conformal_amips", np.diag([2.0, 1, 1]), 6 / (3 * 2 ** (2 / 3))),
    ("amips", np.eye(3), 2.0),
    ("arap", np.diag([2.0, 1, 1]), 1.0),
    ("arap", np.eye(3), 0.0),
]


@pytest.mark.parametrize("name,A,want", ENERGY_CASES)
def test_energy_values(name, A, want):
    assert float(E.element_energies(name, jnp.asarray(A)[None])[0]) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("name", sorted(E.ENERGIES))
def test_every_energy_inf_on_inverted_with_finite_gradient(name):
    A = jnp.diag(jnp.array([1.2, 0.9, -0.7]))
    assert jnp.isinf(E.element_energies(name, A[None])[0])
    g = jax.grad(lambda a: E.element_energies(name, a[None])[0])(A)
    assert np.isfinite(np.asarray(g)).all()


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 1e3), st.floats(0.0, 1e3), st.floats(1e-4, 1.0))
def test_smooth_max_bounds(a, b, delta):
    """max(a, b) ≤ smooth_max ≤ max(a, b) + δ/2, symmetric, and equal to max + δ/2 where a = b."""
    s = float(E.smooth_max(jnp.array(a), jnp.array(b), delta))
    assert max(a, b) - 1e-12 <= s <= max(a, b) + delta / 2 + 1e-12
    assert s == pytest.approx(float(E.smooth_max(jnp.array(b), jnp.array(a), delta)), rel=1e-15)
    assert float(E.smooth_max(jnp.array(a), jnp.array(a), delta)) == pytest.approx(a + delta / 2, rel=1e-12)


@pytest.mark.parametrize("name", ["K+lambda*C_smooth", "symmetric_dirichlet", "amips", "C_smooth"])
@pytest.mark.parametrize("level", ["vertex", "tet"])
def test_gradient_matches_finite_differences(name, level):
    m = cube6(2)
    rng = np.random.default_rng(0)
    rest = vj.rest_geometry(m)
    y = jnp.asarray(m.points + 0.05 * rng.normal(size=m.points.shape))
    f = (lambda y: E.vertex_energy(rest, y, name)) if level == "vertex" else (lambda y: E.tet_energy(rest, y, name))
    g = jax.grad(f)(y)
    d = jnp.asarray(rng.normal(size=y.shape))
    h = 1e-6
    fd = (f(y + h * d) - f(y - h * d)) / (2 * h)
    assert float(jnp.sum(g * d)) == pytest.approx(float(fd), rel=1e-5, abs=1e-9)


def test_loss_under_jit_grad_vmap():
    m = cube6(2)
    rest = vj.rest_geometry(m)
    ys = jnp.stack([jnp.asarray(m.points) * s for s in (1.0, 1.5)])
    v = jax.jit(jax.vmap(lambda y: E.vertex_energy(rest, y, "K")))(ys)
    np.testing.assert_allclose(v, [1.0, 1.0])
    assert E.vertex_energy(rest, jnp.asarray(m.points), "K+lambda*C", reduction="sum") == pytest.approx(
        2.0 * m.n_vertices
    )
    with pytest.raises(vj.VoldistError, match="unknown energy 'nope'"):
        E.get_energy("nope")


def test_max_feasible_step_matches_brute_force():
    m = cube6(2)
    rng = np.random.default_rng(1)
    y = jnp.asarray(m.points)
    for _ in range(5):
        dy = jnp.asarray(rng.normal(size=y.shape))
        t = float(max_feasible_step(jnp.asarray(m.tets), y, dy))
        assert (vj.signed_volumes(np.asarray(y + 0.999 * t * dy), m.tets) > 0).all()
        assert (vj.signed_volumes(np.asarray(y + 1.001 * t * dy), m.tets) <= 0).any()


@pytest.mark.parametrize(
    ("roots", "expected"),
    [
        ((1.0, 2.0, 3.0), 1.0),  # three simple positive roots
        ((-1.0, 0.5, 4.0), 0.5),  # one negative root before them
        ((-1.0, -2.0, -3.0), np.inf),  # none positive
        ((0.7, 0.7, 5.0), 0.7),  # a double root (det touches 0 there)
        ((2.0, 2.0, 2.0), 2.0),  # a triple root
        ((0.25, None, None), 0.25),  # linear: a2 = a3 = 0
        ((1e-6, 1.0, 1e6), 1e-6),  # widely spread
    ],
)
def test_smallest_positive_root_of_the_det_cubic(roots, expected):
    """a0 + a1 t + a2 t² + a3 t³ built from known roots (a0 = 1), times a random positive scale."""
    from voldist_jax.optim import smallest_positive_root

    poly = np.array([1.0])
    for r in roots:
        if r is not None:
            poly = np.convolve(poly, [1.0, -1.0 / r])  # (1 − t/r), lowest order first
    coef = np.zeros(4)
    coef[: poly.size] = poly
    for scale in (1e-9, 1.0, 3e7):
        got = float(smallest_positive_root(jnp.asarray(scale * coef)[None])[0])
        if np.isinf(expected):
            assert got == np.inf or got > 1e6
        else:
            assert got == pytest.approx(expected, rel=1e-4 if len(set(roots)) < 3 else 1e-10)


def test_smallest_positive_root_agrees_with_the_companion_eigenvalues():
    from voldist_jax.optim import smallest_positive_root

    rng = np.random.default_rng(3)
    c = rng.normal(size=(2000, 4))
    c[:, 0] = np.abs(c[:, 0]) + 1e-3
    got = np.asarray(smallest_positive_root(jnp.asarray(c)))
    for row, t in zip(c, got):
        r = np.roots(row[::-1])
        pos = r.real[(np.abs(r.imag) <= 1e-6 * np.maximum(1.0, np.abs(r.real))) & (r.real > 0)]
        want = pos.min() if pos.size else np.inf
        assert min(t, 1e6) == pytest.approx(min(want, 1e6), rel=1e-8)


def test_sliding_search_stops_before_a_boundary_triangle_faces_the_center():
    """With the boundary sliding, the cone tets (center, a, b, c) bound the step too: here the tet itself is
    left out of the test, and vertex c crosses the plane through the center at t = 1/2."""
    from voldist_jax.optim import FlipAvoidingBacktracking, MapParam

    y0 = (
        jnp.array([[0.0, 0.0, 0.0], [1.0, 0, 0], [0, 1.0, 0], [-1.0, -1.0, 1.0]])
        / jnp.array([1, 1, 1, 3**0.5])[:, None]
    )
    param = MapParam(y0, jnp.array([0]), jnp.array([1, 2, 3]), jnp.zeros(3), jnp.array(1.0), True)
    x = param.variables()
    dx = {"movable": jnp.zeros((1, 3)), "boundary": jnp.zeros((3, 3)).at[2, 2].set(-2 / 3**0.5)}
    tets, ignore = jnp.array([[0, 1, 2, 3]]), jnp.array([True])
    free = FlipAvoidingBacktracking(param, tets, ignore)
    guarded = FlipAvoidingBacktracking(param, tets, ignore, cones=jnp.array([[1, 2, 3]]))
    assert float(free.max_step(x, dx)) == np.inf
    assert float(guarded.max_step(x, dx)) == pytest.approx(0.5)


def _perturbed(n=3, amp=0.15, seed=0):
    m = cube6(n)
    rng = np.random.default_rng(seed)
    y = m.points.copy()
    inner = ~m.is_boundary_vertex
    y[inner] += amp * rng.normal(size=(inner.sum(), 3))
    return m, y


@pytest.mark.parametrize("solver", ["lbfgs", "nonlinear_cg", "jaxopt_lbfgs"])
def test_perturbed_identity_returns_to_K_1(solver):
    m, y0 = _perturbed(n=3, amp=0.12)
    assert vj.measure(m, y0).summary["K_max"] > 1.5
    r = optimize_map(m, y0, solver=solver, max_steps=200)
    s = vj.measure(r.mesh, r.points).summary
    assert s["K_max"] == pytest.approx(1.0, abs=2e-3) and s["n_inverted"] == 0
    b = m.is_boundary_vertex
    assert np.array_equal(r.points[b], y0[b])  # bitwise
    assert r.energy_after < r.energy_before


def test_untangles_an_inverted_start_and_keeps_boundary():
    m, y0 = _perturbed(n=3, amp=0.0)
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


def test_split_all_boundary_tets_keeps_the_map():
    m = cube6(2)
    assert m.all_boundary_tets.size > 0
    y0 = m.points @ np.diag([1.5, 1.0, 0.8]).T
    m2, y2, n = split_all_boundary_tets(m, y0)
    assert n == m.all_boundary_tets.size and m2.all_boundary_tets.size == 0
    assert m2.n_tets == m.n_tets + 3 * n
    s = vj.measure(m2, y2).summary
    assert s["K_max"] == pytest.approx(vj.measure(m, y0).summary["K_max"])


def test_untangle_energy_finite_on_inverted():
    m, y0 = _perturbed(n=2, amp=0.0)
    rest = vj.rest_geometry(m)
    y = jnp.asarray(y0).at[0].set(jnp.array([3.0, 3.0, 3.0]))
    v = untangle_energy(rest, y, 0.1)
    g = jax.grad(lambda y: untangle_energy(rest, y, 0.1))(y)
    assert np.isfinite(float(v)) and np.isfinite(np.asarray(g)).all()


def test_sphere_boundary_slides_on_the_sphere():
    from voldist_jax.geometry import cube_ball_map

    m = cube6(3)
    y0 = cube_ball_map(m.points)
    r = optimize_map(m, y0, boundary="sphere", max_steps=60)
    b = m.is_boundary_vertex
    np.testing.assert_allclose(np.linalg.norm(r.points[b], axis=1), 1.0, atol=1e-9)
    assert r.n_inverted_after == 0 and r.energy_after <= r.energy_before


def test_unfixable_inverted_tets_are_left_out_and_the_rest_optimized():
    m, y0 = _perturbed(n=3, amp=0.1, seed=3)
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


def test_optimize_map_runs_in_float64_even_without_x64():
    m, y0 = _perturbed(n=3, amp=0.1)
    with jax.enable_x64(False):
        r = optimize_map(m, y0, max_steps=5)
    r64 = optimize_map(m, y0, max_steps=5)
    b = m.is_boundary_vertex
    assert r.points.dtype == np.float64 and np.array_equal(r.points[b], y0[b])
    np.testing.assert_allclose(r.points, r64.points, rtol=0, atol=1e-12)  # float32 would differ by ~1e-7
    assert r.energy_after == pytest.approx(r64.energy_after, rel=1e-12)


def test_refine_all_boundary_tets_keeps_the_map_and_unpins_vertices():
    from voldist_jax.geometry import pinned_vertices, refine_all_boundary_tets

    a = np.diag([1.5, 1.0, 0.8])
    m = cube6(3)
    y0 = m.points @ a.T
    movable = ~m.is_boundary_vertex
    assert pinned_vertices(m, movable).any()  # cube corners: their rings have only boundary vertices
    m2, y2, n = refine_all_boundary_tets(m, y0)
    assert n > 0 and m2.all_boundary_tets.size == 0
    assert not pinned_vertices(m2, ~m2.is_boundary_vertex).any()
    assert (vj.signed_volumes(y2, m2.tets) > 0).all()
    np.testing.assert_allclose(m2.volumes.sum(), m.volumes.sum(), rtol=1e-12)  # same domain, refined
    np.testing.assert_allclose(y2, m2.points @ a.T, atol=1e-14)  # the map is unchanged (still linear)


def test_refine_falls_back_to_centroids_for_tets_without_interior_edges():
    from voldist_jax.geometry import refine_all_boundary_tets

    m = vj.cube_mesh(3, split=5)  # its corner tets have all six edges on the surface
    a = np.array([[1.2, 0.1, 0.0], [0.0, 0.9, 0.2], [0.0, 0.0, 1.1]])
    m2, y2, n = refine_all_boundary_tets(m, m.points @ a.T)
    assert m2.all_boundary_tets.size == 0 and n > 0
    assert m2.n_vertices == m.n_vertices + n
    pairs = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    e = np.unique(np.sort(m.tets[:, pairs].reshape(-1, 2), axis=1), axis=0)
    mid = 0.5 * (m.points[e[:, 0]] + m.points[e[:, 1]])
    new = m2.points[m.n_vertices :]
    d = np.linalg.norm(new[:, None] - mid[None], axis=2).min(1)
    assert (d > 1e-9).any() and (d < 1e-12).any()  # both edge midpoints and centroids were added
    assert (vj.signed_volumes(y2, m2.tets) > 0).all()
    np.testing.assert_allclose(y2, m2.points @ a.T, atol=1e-14)


def test_pinned_vertex_k_cannot_change_and_is_reported():
    m, y0 = _perturbed(n=3, amp=0.1)
    r = optimize_map(m, y0, max_steps=30)
    pinned = vj.pinned_vertices(m, ~m.is_boundary_vertex)
    assert r.n_pinned_vertices == int(pinned.sum()) > 0
    kb, ka = vj.measure(m, y0).fields["K_v"], vj.measure(m, r.points).fields["K_v"]
    np.testing.assert_allclose(ka[pinned], kb[pinned], rtol=1e-12)  # Eq. 15 is a boundary integral
    assert r.K_max_pinned == pytest.approx(kb[pinned].max())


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
