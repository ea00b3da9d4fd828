"""Energies (known values, finite gradients), flip-free steps, and the optimizer's guarantees."""

import numpy as np
import pytest
from helpers import cube6, perturbed

import voldist_jax as vj
from voldist_jax.internal import refine as _refine
from voldist_jax.optim import optimize_map

split_all_boundary_tets = _refine._split_at_centroids


def test_split_all_boundary_tets_keeps_the_map():
    m = cube6(2)
    assert m.all_boundary_tets.size > 0
    y0 = m.points @ np.diag([1.5, 1.0, 0.8]).T
    m2, y2, n = split_all_boundary_tets(m, y0)
    assert n == m.all_boundary_tets.size and m2.all_boundary_tets.size == 0
    assert m2.n_tets == m.n_tets + 3 * n
    s = vj.measure(m2, y2).summary
    assert s["K_max"] == pytest.approx(vj.measure(m, y0).summary["K_max"])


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
    m, y0 = perturbed(n=3, amp=0.1)
    r = optimize_map(m, y0, max_steps=30)
    pinned = vj.pinned_vertices(m, ~m.is_boundary_vertex)
    assert r.n_pinned_vertices == int(pinned.sum()) > 0
    kb, ka = vj.measure(m, y0).fields["K_v"], vj.measure(m, r.points).fields["K_v"]
    np.testing.assert_allclose(ka[pinned], kb[pinned], rtol=1e-12)  # Eq. 15 is a boundary integral
    assert r.K_max_pinned == pytest.approx(kb[pinned].max())
