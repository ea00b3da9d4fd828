"""Chord splitting, the stable χ of the Garanzha barrier, and patch untangling (projected Newton)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cube6

import voldist_jax as vj
from voldist_jax.geometry import boundary_chords, split_boundary_chords
from voldist_jax.internal import patch as _patch
from voldist_jax.optim.untangle import chi, untangle_energy


def _edges(m):
    pairs = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    return np.unique(np.sort(m.tets[:, pairs].reshape(-1, 2), axis=1), axis=0)


@pytest.mark.parametrize("split", [5, 6])
def test_split_boundary_chords_removes_every_chord_and_keeps_the_map(split):
    m = vj.cube_mesh(3, split=split)
    a = np.array([[1.2, 0.1, 0.0], [0.0, 0.9, 0.2], [0.0, 0.0, 1.1]])
    assert len(boundary_chords(m)) > 0
    m2, y2, n = split_boundary_chords(m, m.points @ a.T)
    assert n > 0 and m2.n_vertices == m.n_vertices + n
    assert len(boundary_chords(m2)) == 0 and m2.all_boundary_tets.size == 0
    e = _edges(m2)
    isb = m2.is_boundary_vertex
    assert isb[e].all(axis=1).sum() == _n_surface_edges(m2)  # the only boundary-boundary edges: the surface's
    assert not isb[m2.n_vertices - n :].any()  # every new vertex is interior
    np.testing.assert_allclose(m2.volumes.sum(), m.volumes.sum(), rtol=1e-12)
    assert (vj.signed_volumes(m2.points, m2.tets) > 0).all()
    np.testing.assert_allclose(y2, m2.points @ a.T, atol=1e-14)  # the (linear) map is unchanged
    # the boundary surface is the same set of triangles
    f1 = {tuple(sorted(map(tuple, m.points[f].round(12)))) for f in m.boundary_faces}
    f2 = {tuple(sorted(map(tuple, m2.points[f].round(12)))) for f in m2.boundary_faces}
    assert f1 == f2


def _n_surface_edges(m):
    f = m.boundary_faces
    return len(np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [0, 2]]]), axis=1), axis=0))


@pytest.mark.parametrize("d,eps", [(-100.0, 1e-6), (-1.0, 1e-9), (-1e-3, 1e-2), (0.0, 1e-3), (2.0, 1e-6)])
def test_chi_is_stable_and_matches_its_closed_form(d, eps):
    """χ = (D + √(ε² + D²))/2 = ε²/(2(√(ε² + D²) − D)): positive and accurate also for D ≪ −ε."""
    with jax.enable_x64(True):
        c = float(chi(jnp.float64(d), eps))
    cn = float(chi(np.float64(d), eps, np))  # the NumPy pass of the patch untangling
    r = np.sqrt(eps**2 + d**2)
    want = eps**2 / (2 * (r - d)) if d < 0 else (d + r) / 2
    assert c > 0 and cn > 0
    assert c == pytest.approx(want, rel=1e-14) and cn == pytest.approx(want, rel=1e-14)


@pytest.mark.parametrize("eps", [1.0, 1e-2, 1e-5])
def test_numpy_garanzha_energy_and_gradient_match_jax(eps):
    m = cube6(2)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    rng = np.random.default_rng(1)
    y = m.points + 0.8 * rng.normal(size=m.points.shape)  # some tets inverted
    assert (vj.signed_volumes(y, m.tets) <= 0).any()
    t, g, w = np.asarray(rest.tets), np.asarray(rest.grads), np.asarray(rest.volumes)
    e, gq = _patch.garanzha_energy_grad(y[t], g, w, eps)
    gy = np.zeros_like(y)
    np.add.at(gy, t.reshape(-1), gq.reshape(-1, 3))
    with jax.enable_x64(True):
        ej = float(untangle_energy(rest, jnp.asarray(y), eps))
        gj = np.asarray(jax.grad(lambda yy: untangle_energy(rest, yy, eps))(jnp.asarray(y)))
    assert e == pytest.approx(ej, rel=1e-10)
    np.testing.assert_allclose(gy, gj, rtol=1e-8, atol=1e-10 * np.abs(gj).max())


def test_psd_hessians_are_psd_and_match_the_gradient():
    m = cube6(2)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    rng = np.random.default_rng(2)
    y = m.points + 0.05 * rng.normal(size=m.points.shape)  # near the identity: Hessians already PSD
    t, g = np.asarray(rest.tets), np.asarray(rest.grads)
    h = _patch._psd_hessians(y[t], g, 1e-3)
    assert h.shape == (m.n_tets, 12, 12)
    assert (np.linalg.eigvalsh(h).min(axis=1) >= -1e-9 * np.abs(h).max()).all()
    # at the identity (a minimum: PSD already, so the projection changes nothing) the Hessian is the
    # derivative of the (unweighted) gradient, by central differences
    q = m.points[t[:1]]
    h = _patch._psd_hessians(q, g[:1], 1e-3)
    w1 = np.ones(1)
    k = 5
    step = np.zeros((1, 4, 3))
    step.flat[k] = 1e-6
    gp = _patch.garanzha_energy_grad(q + step, g[:1], w1, 1e-3)[1].ravel()
    gm = _patch.garanzha_energy_grad(q - step, g[:1], w1, 1e-3)[1].ravel()
    np.testing.assert_allclose(h[0][:, k], (gp - gm) / 2e-6, rtol=1e-5, atol=1e-6)


def test_tet_blocks_assemble_the_12x12_hessians_into_the_newton_system():
    """The patch's per-tet 12×12 blocks, summed into a :class:`NewtonSystem`'s 3×3 blocks, give the matrix of
    the dense assembly over the patch's vertices (the held corners' rows and columns dropped)."""
    from voldist_jax.optim.newton import Elements, NewtonSystem

    m = cube6(3)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    t, g = np.asarray(rest.tets), np.asarray(rest.grads)
    patch = np.flatnonzero(~m.is_boundary_vertex)
    touch = np.flatnonzero(np.isin(t, patch).any(axis=1))
    h = np.random.default_rng(3).normal(size=(touch.size, 12, 12))
    h = h @ np.swapaxes(h, 1, 2)
    system = NewtonSystem(m.n_vertices, patch, [Elements(t[touch], g[touch], np.ones(touch.size), touch)])
    got = system.matrix(_patch._tet_blocks(h, system.block_ids(t[touch]), system.n_blocks)).toarray()
    want = np.zeros((3 * m.n_vertices,) * 2)
    idx = (3 * t[touch][:, :, None] + np.arange(3)).reshape(-1, 12)
    for e in range(touch.size):
        want[np.ix_(idx[e], idx[e])] += h[e]
    keep = (3 * patch[:, None] + np.arange(3)).reshape(-1)
    np.testing.assert_allclose(got, want[np.ix_(keep, keep)], rtol=1e-13, atol=1e-12)


def test_patch_untangle_fixes_a_fold_with_the_rest_held():
    m = cube6(4)
    y = m.points.copy()
    inner = np.flatnonzero(~m.is_boundary_vertex)
    v = inner[len(inner) // 2]
    nb = np.unique(m.tets[(m.tets == v).any(axis=1)])
    y[v] += 1.6 * (y[nb].mean(axis=0) - y[v]) + np.array([0.45, 0.3, -0.2])  # pushed through its ring
    n0 = int((vj.signed_volumes(y, m.tets) <= 0).sum())
    assert n0 > 0
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    movable = ~m.is_boundary_vertex
    y2, n = _patch.patch_untangle(m, y, movable, np.asarray(rest.grads), np.asarray(rest.volumes), 1.0)
    assert n == 0 and (vj.signed_volumes(y2, m.tets) > 0).all()
    np.testing.assert_array_equal(y2[~movable], y[~movable])  # held vertices untouched, bitwise


def test_patch_untangle_does_not_repeat_the_small_restarts_on_an_unchanged_map(monkeypatch):
    """Where a ring size changes nothing, the small restarts (deterministic) would give what they gave
    before: they run once per map, not after every ring size."""
    m = cube6(4)
    y = m.points.copy()
    inner = np.flatnonzero(~m.is_boundary_vertex)
    v = inner[len(inner) // 2]
    nb = np.unique(m.tets[(m.tets == v).any(axis=1)])
    y[v] += 1.6 * (y[nb].mean(axis=0) - y[v]) + np.array([0.45, 0.3, -0.2])
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    calls = []

    def stuck(tets, yy, *a, restart=False, **k):  # a patch solve that never helps
        calls.append(restart)
        return np.array(yy), 0

    monkeypatch.setattr(_patch, "untangle_patch", stuck)
    movable = ~m.is_boundary_vertex
    _, n = _patch.patch_untangle(m, y, movable, np.asarray(rest.grads), np.asarray(rest.volumes), 1.0, rings=(2, 6, 12))
    assert n > 0
    assert calls == [False, True, True, True, False, False]  # ring 2, restarts 1-3, rings 6 and 12


def test_refine_around_splits_the_given_tets_interior_edges_and_keeps_the_map():
    from voldist_jax.geometry import refine_around

    m = vj.cube_mesh(3)
    a = np.array([[1.2, 0.1, 0.0], [0.0, 0.9, 0.2], [0.0, 0.0, 1.1]])
    y = m.points @ a.T
    inner = np.flatnonzero(~m.is_boundary_vertex)
    ids = np.flatnonzero((m.tets == inner[0]).any(axis=1))[:3]  # three tets around an interior vertex
    m2, y2, n = refine_around(m, y, ids)
    surface = {tuple(sorted(e)) for f in m.boundary_faces for e in ((f[0], f[1]), (f[1], f[2]), (f[0], f[2]))}
    want = {tuple(e) for e in np.sort(m.tets[ids][:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2))}
    assert n == len(want - surface) > 0 and m2.n_vertices == m.n_vertices + n
    assert not m2.is_boundary_vertex[m.n_vertices :].any()  # interior edges: every midpoint is interior
    np.testing.assert_allclose(m2.volumes.sum(), m.volumes.sum(), rtol=1e-12)
    assert (vj.signed_volumes(m2.points, m2.tets) > 0).all()
    np.testing.assert_allclose(y2, m2.points @ a.T, atol=1e-14)  # the (linear) map is unchanged
    assert not {tuple(sorted(t)) for t in m.tets[ids]} & {tuple(sorted(t)) for t in m2.tets}  # those tets split


def test_local_untangle_with_grads_lifts_a_tet_flat_to_round_off():
    """A det of 10⁻¹⁵ is positive, but the measure counts the tet inverted: so must the untangling.

    Counting by sign let the single-vertex moves leave ABCD's 30K bar with 18 such tets, where the
    optimizer could not take a step (its energy was +inf).
    """
    from voldist_jax.optim.untangle import local_untangle

    m = cube6(4)
    y = m.points.copy()
    inner = np.flatnonzero(~m.is_boundary_vertex)
    v = inner[len(inner) // 2]
    t = m.tets[np.flatnonzero((m.tets == v).any(axis=1))[0]]
    a, b, c = (p for p in t if p != v)
    n = np.cross(y[b] - y[a], y[c] - y[a])
    n *= np.sign(n @ (y[v] - y[a])) / np.linalg.norm(n)  # the face's normal towards v
    y[v] = (y[a] + y[b] + y[c]) / 3 + 1e-15 * n  # v just inside the face abc of its (convex) star
    assert (vj.signed_volumes(y, m.tets) > 0).all()  # no tet inverted by sign ...
    k = vj.measure(m, y).summary["n_inverted"]
    assert k >= 1  # ... but abc's tet (and any tet coplanar with it) is flat by the measure's rule
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    g = np.asarray(rest.grads)
    assert _patch.bad_tets(y, m.tets, g).sum() == k
    movable = ~m.is_boundary_vertex
    y_sign, n_sign = local_untangle(m, y, movable)
    assert n_sign == 0 and np.array_equal(y_sign, y)  # by sign there was nothing to do
    y2, n2 = local_untangle(m, y, movable, grads=g)
    assert n2 == 0 and not _patch.bad_tets(y2, m.tets, g).any()
    assert vj.measure(m, y2).summary["n_inverted"] == 0
    np.testing.assert_array_equal(y2[~movable], y[~movable])


@pytest.mark.parametrize("seed", [9, 19, 36])  # cases where the plain round stalls far from 0 (9-12 tets left)
def test_patch_untangle_restarts_small_patches_at_a_large_eps_where_the_rule_stalls(seed):
    """Garanzha's rule starts at a tiny ε when the start is nearly untangled; its steep barrier can
    stall (ABCD's wrench kept one tet so). The small rings restarted at ε = 1 then untangle it."""
    m = cube6(3)
    movable = ~m.is_boundary_vertex
    y = m.points + 0.3 * np.random.default_rng(seed).normal(size=m.points.shape) * movable[:, None]
    with jax.enable_x64(True):  # the driver's rest geometry is float64
        rest = vj.rest_geometry(m, dtype=jnp.float64)
    g, w = np.asarray(rest.grads), np.asarray(rest.volumes)
    assert g.dtype == np.float64
    n0 = int(_patch.bad_tets(y, m.tets, g).sum())
    kw = dict(rings=(2,), eps0=1e-9, max_outer=1)  # one round at the rule's ε, at most 1e-9: a steep barrier
    _, n_plain = _patch.patch_untangle(m, y, movable, g, w, 1.0, small_rings=(), **kw)
    assert n_plain >= n0 // 2 > 0
    lines: list = []
    y2, n = _patch.patch_untangle(m, y, movable, g, w, 1.0, log=lines.append, **kw)
    assert n == 0 and not _patch.bad_tets(y2, m.tets, g).any()
    assert any("ε restarted at 1" in s for s in lines)
    np.testing.assert_array_equal(y2[~movable], y[~movable])


#: cube_mesh(1) (6 tets, all around vertex 0) under a map found by a search (SLSQP, minimizing vertex 0's
#: det(J_v)/σ1³ with every tet kept positive): each tet is positive (det 0.03 to 1.15), but vertex 0's
#: Eq. 15 ring average has det −0.38 (a second vertex's is inverted too). The average of positive Jacobians
#: need not be positive.
TWISTED_CORNER = np.array(
    [
        [-1.8704, -0.8874, 0.8529],
        [-0.6363, -0.3834, 0.1778],
        [-0.8314, -0.0532, 0.1829],
        [0.2149, 0.3232, 0.8657],
        [-0.9739, -0.3827, 1.9757],
        [2.0569, -1.7111, -2.6941],
        [-0.6761, 3.0, -2.6251],
        [1.1805, 0.8762, 1.4267],
    ]
)


def test_an_inverted_ring_average_is_untangled_not_left_out():
    m = vj.cube_mesh(1, split=6)
    y = TWISTED_CORNER
    start = vj.measure(m, y).summary
    n0 = start["n_inverted_vertices"]
    assert start["n_inverted"] == 0 and n0 >= 1  # the fixture is what it says
    lines: list[str] = []
    res = vj.optimize_map(m, y, boundary="free", max_steps=30, progress=lines.append)
    after = vj.measure(res.mesh, res.points).summary
    assert any(f"ring untangling: inverted ring averages {n0} → 0" in s for s in lines), lines
    assert not any("left out of the vertex energy" in s for s in lines)
    assert after["n_inverted"] == 0 and after["n_inverted_vertices"] == 0
    assert np.isfinite(after["K_max"]) and after["K_max"] < 100  # every vertex is in the energy: K bounded


def test_untangle_rings_keeps_the_map_when_it_cannot_help():
    """A vertex whose ring average no movable vertex can change is not counted; nothing to do, nothing moves."""
    from voldist_jax.optim import MapParam
    from voldist_jax.optim.untangle import untangle_rings

    m = vj.cube_mesh(1, split=6)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    free = np.arange(1, 8)  # vertex 0 held; the others move but vertex 0 is not counted
    none = jnp.asarray(np.zeros(0, int))
    param = MapParam(jnp.asarray(TWISTED_CORNER), jnp.asarray(free), none, jnp.zeros(3), jnp.asarray(1.0), False)
    x = param.variables()
    lines: list[str] = []
    counted = np.zeros(8, bool)
    x2 = untangle_rings(rest, param, x, 1.0, counted, lines.append)
    np.testing.assert_array_equal(np.asarray(x2["movable"]), np.asarray(x["movable"]))
    assert any("no movable vertex changes" in s for s in lines), lines


def test_untangle_rings_keeps_the_map_if_a_tet_would_invert(monkeypatch):
    from voldist_jax.internal import ring_untangle as _ring_untangle
    from voldist_jax.optim import MapParam

    m = vj.cube_mesh(1, split=6)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    none = jnp.asarray(np.zeros(0, int))
    param = MapParam(jnp.asarray(TWISTED_CORNER), jnp.arange(8), none, jnp.zeros(3), jnp.asarray(1.0), False)
    x = param.variables()

    def folding(rest, param, x, scale, *a, **k):  # "untangles" the rings by mirroring the map: every tet inverts
        return {"movable": -x["movable"]}, 0, 1

    monkeypatch.setattr(_ring_untangle, "untangle", folding)
    lines: list[str] = []
    x2 = _ring_untangle.untangle_rings(rest, param, x, 1.0, np.ones(8, bool), lines.append)
    np.testing.assert_array_equal(np.asarray(x2["movable"]), np.asarray(x["movable"]))
    assert any("kept the map as it was (6 tets would invert" in s for s in lines), lines
