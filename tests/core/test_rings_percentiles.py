"""The gather form of Eq. 15 (core/_rings.py) and the integer-sort percentiles of summarize."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import voldist_jax as vj
from voldist_jax import percentiles

jax.config.update("jax_enable_x64", True)


def _meshes():
    m = vj.wave_mesh([(0.1, 10)], edge_length=0.08, resolution=4)  # the shipped pytetwild mesh: rings of 5-40
    return {"cube_mesh(3)": vj.cube_mesh(3), "cube_mesh(3, split=5)": vj.cube_mesh(3, split=5), "wave (pytetwild)": m}


MESHES = _meshes()


@pytest.mark.parametrize("name", list(MESHES))
def test_ring_gather_equals_the_ring_average_of_tet_jacobians(name):
    mesh = MESHES[name]
    rest = vj.rest_geometry(mesh, dtype=jnp.float64)
    assert rest.rings is not None and len(rest.rings.verts) >= 1
    y = jnp.asarray(mesh.points + 0.1 * np.sin(3 * mesh.points[:, [1, 2, 0]]))
    want = vj.vertex_jacobians(rest, vj.mapped_jacobians(rest, y))
    got = vj.vertex_jacobians_from_points(rest, y)
    np.testing.assert_allclose(got, want, atol=1e-13 * float(jnp.max(jnp.abs(want))))
    # the gradient of a vertex energy, through both forms
    plain = vj.rest_geometry(mesh, dtype=jnp.float64, rings=False)
    assert plain.rings is None
    ga = jax.grad(lambda yy: vj.vertex_energy(rest, yy, "K+lambda*C_smooth"))(y)
    gb = jax.grad(lambda yy: vj.vertex_energy(plain, yy, "K+lambda*C_smooth"))(y)
    np.testing.assert_allclose(ga, gb, atol=1e-10 * float(jnp.max(jnp.abs(gb))))


def test_ring_gather_is_exact_for_linear_maps():
    mesh = MESHES["wave (pytetwild)"]
    rest = vj.rest_geometry(mesh, dtype=jnp.float64)
    a = np.array([[1.5, 0.2, -0.1], [0.0, 0.8, 0.3], [0.1, 0.0, 1.2]])
    j = vj.vertex_jacobians_from_points(rest, jnp.asarray(mesh.points @ a.T + [3.0, -1.0, 2.0]))
    np.testing.assert_allclose(j, np.broadcast_to(a, j.shape), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=40),
    st.lists(st.booleans(), min_size=40, max_size=40),
    st.sampled_from([np.float64, np.float32]),
)
def test_percentiles_equal_numpy_nanpercentile(values, mask, dtype):
    v = np.zeros(40, dtype)  # one shape: one compiled program for all examples
    v[: len(values)] = values
    m = np.asarray(mask) & (np.arange(40) < len(values))
    qs = (0.0, 13.7, 50.0, 99.0, 100.0)
    got = np.asarray(percentiles(jnp.asarray(v), jnp.asarray(m), qs))
    if not m.any():
        assert np.all(np.isnan(got))
        return
    want = np.nanpercentile(np.where(m, v, np.nan), qs)
    scale = max(1.0, float(np.max(np.abs(v[m]))))
    tol = 1e-12 if dtype == np.float64 else 1e-5
    np.testing.assert_allclose(got, want, rtol=tol, atol=tol * scale)


@pytest.mark.parametrize(
    "mask",
    [
        np.zeros(0, bool),
        np.array([True]),
        np.array([False]),
        np.ones(4097, bool),
        np.random.default_rng(3).random(10_001) < 0.3,
    ],
    ids=["empty", "one-true", "one-false", "all-true", "random"],
)
def test_count_true_is_the_exact_integer_count(mask):
    """``count_true`` (a float sum, cheaper to compile than an integer one) gives np.count_nonzero, as an integer."""
    from voldist_jax.core import count_true

    got = jax.jit(count_true)(jnp.asarray(mask))
    assert jnp.issubdtype(got.dtype, jnp.integer)
    assert int(got) == int(np.count_nonzero(mask))
    batched = jax.vmap(count_true)(jnp.asarray(np.stack([mask, ~mask])))
    assert [int(b) for b in batched] == [int(np.count_nonzero(mask)), int(np.count_nonzero(~mask))]
