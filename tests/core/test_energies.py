"""Energies (known values, finite gradients), flip-free steps, and the optimizer's guarantees."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cube6
from hypothesis import given, settings
from hypothesis import strategies as st

import voldist_jax as vj
from voldist_jax.internal import energies as E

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


def test_power_energy_is_the_mean_energy_at_p_1_and_its_power_means_rise_to_the_max():
    """(K_δ + λC_δ)/s)^p: p = 1, s = 1 is Eq. 28's smooth summand; s·(Σw e^p/Σw)^(1/p) is a power mean of
    e = K_δ + λC_δ, nondecreasing in p, at most max e, and at least max e·(w_e*/Σw)^(1/p) (the max's own term)."""
    rng = np.random.default_rng(3)
    jac = jnp.asarray(np.eye(3) + 0.4 * rng.normal(size=(50, 3, 3)))
    jac = jac.at[:, :, 0].multiply(jnp.sign(jnp.linalg.det(jac))[:, None])  # det > 0 for all
    w = jnp.asarray(rng.uniform(0.5, 2.0, 50))
    e = E.element_energies("K+lambda*C_smooth", jac)
    assert bool(jnp.all(jnp.isfinite(e)))
    np.testing.assert_allclose(E.element_energies("(K+lambda*C_smooth)^p", jac), e, rtol=1e-12)
    s = 2.0
    prev = 0.0
    for p in (1.0, 2.0, 4.0, 8.0, 32.0, 128.0):
        ep = E.element_energies("(K+lambda*C_smooth)^p", jac, E.EnergyParams(power=p, power_scale=s))
        np.testing.assert_allclose(ep, (e / s) ** p, rtol=1e-10)
        mp = s * float(E.weighted_mean(ep, w)) ** (1 / p)
        k = int(jnp.argmax(e))
        floor = float(e[k]) * float(w[k] / jnp.sum(w)) ** (1 / p)
        assert prev <= mp <= float(e.max()) + 1e-12 and mp >= floor * (1 - 1e-12), (p, mp)
        prev = mp
    assert prev == pytest.approx(float(e.max()), rel=0.05)  # p = 128: within (1/50·2/0.5)^(1/128) of the max


def test_points_energy_with_a_tet_energy_sums_the_vertex_terms_of_one_and_the_tet_terms_of_the_other():
    """level both with ``tet_energy``: Eq. 15 vertex mean of `energy` + tet mean of `tet_energy` (target max's
    p-norm on the vertices and Eq. 28's barrier on the tets), each the library's own reduction."""
    from voldist_jax.optim import make_args, points_energy

    m = cube6(2)
    rng = np.random.default_rng(1)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    y = jnp.asarray(m.points + 0.05 * rng.normal(size=m.points.shape))
    args = make_args(rest, None, 1.0, 1e-2, 1.0, power=4.0, power_scale=2.0)
    got = points_energy("(K+lambda*C_smooth)^p", "both", y, args, tet_energy="symmetric_dirichlet")
    want = E.vertex_energy(rest, y, "(K+lambda*C_smooth)^p", args.params) + E.tet_energy(rest, y, "symmetric_dirichlet")
    assert float(got) == pytest.approx(float(want), rel=1e-12)
    same = points_energy("arap", "both", y, args, tet_energy=None)
    assert float(same) == pytest.approx(
        float(E.vertex_energy(rest, y, "arap") + E.tet_energy(rest, y, "arap")), rel=1e-12
    )
