"""Energies (known values, finite gradients), flip-free steps, and the optimizer's guarantees."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cube6

import voldist_jax as vj
from voldist_jax.optim import max_feasible_step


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
