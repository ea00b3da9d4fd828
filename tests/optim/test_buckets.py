"""Compile once per size bucket (issue 33 item 1): the ladder, the padded geometry, and optimize_map padded
against unpadded (the same results to round-off) and across two meshes of one bucket (no new program)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import lowered_programs
from helpers import split_face

import voldist_jax as vj
from voldist_jax.core import (
    BUCKET_RATIO,
    bucket_size,
    compiled_fields,
    dummy_points,
    ladder,
    pad_rest_geometry,
    width_class,
)


def split_tet(mesh: vj.TetMesh, k: int) -> vj.TetMesh:
    """``mesh`` with tet ``k`` split into 4 at its centroid (one more vertex, three more tets)."""
    t = mesh.tets[k]
    c = mesh.n_vertices
    pts = np.vstack([mesh.points, mesh.points[t].mean(axis=0)])
    new = [[c, t[1], t[2], t[3]], [t[0], c, t[2], t[3]], [t[0], t[1], c, t[3]], [t[0], t[1], t[2], c]]
    return vj.TetMesh(pts, np.vstack([np.delete(mesh.tets, k, axis=0), new]), name="split")


def test_the_ladder_is_monotone_and_its_ratio_bounded():
    rungs = ladder(10**6)
    assert rungs[0] == bucket_size(0) and all(b > a for a, b in zip(rungs, rungs[1:]))
    assert all(b / a <= BUCKET_RATIO for a, b in zip(rungs, rungs[1:]))
    for n in [0, 1, 63, 64, 65, 99, 100, 101, 5000, 123457]:
        b = bucket_size(n)
        assert b >= n and b in rungs and (b == rungs[0] or b / BUCKET_RATIO < n + 1)
    assert all(bucket_size(r) == r for r in rungs)
    assert [width_class(s) for s in (4, 8, 12, 20, 32, 40, 60)] == [8, 8, 16, 24, 32, 48, 64]


def test_padded_rest_geometry_gives_the_same_fields():
    m = vj.cube_mesh(3)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    y = vj.cube_ball_map(m.points)
    n_pad, t_pad = bucket_size(m.n_vertices + 4), bucket_size(m.n_tets)
    rp = pad_rest_geometry(rest, n_pad, t_pad)
    assert rp.n_vertices == n_pad and rp.n_tets == t_pad
    yp = np.concatenate([y, dummy_points(1.0), np.zeros((n_pad - m.n_vertices - 4, 3))])
    f, fp = compiled_fields(rest, jnp.asarray(y)), compiled_fields(rp, jnp.asarray(yp))
    n, t = m.n_vertices, m.n_tets
    for k in ("K_v", "C_v"):
        np.testing.assert_allclose(np.asarray(fp[k])[:n], np.asarray(f[k]), rtol=1e-13)
    np.testing.assert_array_equal(np.asarray(fp["inverted_t"])[:t], np.asarray(f["inverted_t"]))
    assert not np.asarray(fp["inverted_t"])[t:].any() and not np.asarray(fp["inverted_v"])[n:].any()
    assert np.isfinite(np.asarray(fp["K_v"])).all()


def _start(mesh):
    return vj.cube_ball_map(mesh.points)


@pytest.mark.parametrize("solver", ["lbfgs", "newton"])
@pytest.mark.parametrize("which", ["cube", "split"])
def test_padded_results_equal_unpadded(solver, which):
    m = vj.cube_mesh(3) if which == "cube" else split_tet(vj.cube_mesh(3), 80)
    kw = dict(solver=solver, max_steps=6, progress=lambda s: None)
    a = vj.optimize_map(m, _start(m), pad_buckets=False, **kw)
    b = vj.optimize_map(m, _start(m), pad_buckets=True, **kw)
    assert a.steps == b.steps and b.points.shape == a.points.shape
    assert b.energy_after == pytest.approx(a.energy_after, rel=1e-12)
    assert b.energy_before == pytest.approx(a.energy_before, rel=1e-12)
    np.testing.assert_allclose(b.points, a.points, rtol=0, atol=1e-12)
    for k in ("K_mean", "K_max", "C_mean"):
        assert b.history[-1][k] == pytest.approx(a.history[-1][k], rel=1e-12)
    assert b.n_inverted_after == a.n_inverted_after == 0


@pytest.mark.parametrize("solver", ["lbfgs", "newton"])
def test_a_second_mesh_of_the_bucket_compiles_nothing(solver):
    jax.clear_caches()  # the first mesh's programs compile here, none are left from an earlier test
    a, b = vj.cube_mesh(3), split_tet(vj.cube_mesh(3), 80)
    assert (a.n_vertices, a.n_tets) != (b.n_vertices, b.n_tets)
    kw = dict(solver=solver, max_steps=3, progress=lambda s: None)
    vj.optimize_map(a, _start(a), **kw)
    with lowered_programs() as traced:
        r = vj.optimize_map(b, _start(b), **kw)
    assert r.steps >= 1 and r.points.shape == (b.n_vertices, 3)
    assert traced == [], f"compiled again for a mesh of the same bucket: {traced}"


@pytest.mark.parametrize("solver", ["lbfgs", "newton"])
@pytest.mark.parametrize("which", ["cube", "split_face"])
def test_sliding_padded_results_equal_unpadded(solver, which):
    m = vj.cube_mesh(3) if which == "cube" else split_face(vj.cube_mesh(3))
    kw = dict(solver=solver, boundary="sphere", linear_solver="scipy", max_steps=6, progress=lambda s: None)
    a = vj.optimize_map(m, _start(m), pad_buckets=False, **kw)
    b = vj.optimize_map(m, _start(m), pad_buckets=True, **kw)
    assert a.steps == b.steps >= 1 and b.points.shape == a.points.shape
    assert b.energy_after == pytest.approx(a.energy_after, rel=1e-11)
    assert b.energy_before == pytest.approx(a.energy_before, rel=1e-12)
    np.testing.assert_allclose(b.points, a.points, rtol=0, atol=1e-10)
    assert b.n_inverted_after == a.n_inverted_after == 0


@pytest.mark.parametrize("solver", ["lbfgs", "newton"])
def test_a_second_mesh_of_the_bucket_compiles_nothing_sliding(solver):
    jax.clear_caches()  # the first mesh's programs compile here, none are left from an earlier test
    a, b = vj.cube_mesh(3), split_face(vj.cube_mesh(3))  # one more boundary vertex: other boundary variables
    assert b.boundary_vertices.size == a.boundary_vertices.size + 1
    kw = dict(solver=solver, boundary="sphere", max_steps=3, progress=lambda s: None)
    vj.optimize_map(a, _start(a), **kw)
    with lowered_programs() as traced:
        r = vj.optimize_map(b, _start(b), **kw)
    assert r.steps >= 1 and r.points.shape == (b.n_vertices, 3)
    assert traced == [], f"compiled again for a mesh of the same bucket: {traced}"


def _tangled(mesh):
    """The cube's ball map, its interior vertices moved at random (13 tets of cube_mesh(3) inverted)."""
    y = _start(mesh)
    inner = np.flatnonzero(~mesh.is_boundary_vertex)
    y[inner] += np.random.default_rng(0).normal(0, 0.35, (inner.size, 3))
    return y


@pytest.fixture
def global_rounds_only(monkeypatch):
    """untangle_start without its local LP moves and patches: the start is left to the global rounds."""
    from voldist_jax.core import signed_volumes
    from voldist_jax.internal import untangling as _untangle

    def unchanged(mesh, y, *args, **kw):
        return y, int(np.sum(signed_volumes(y, mesh.tets) <= 0))

    monkeypatch.setattr(_untangle, "local_untangle", unchanged)
    monkeypatch.setattr(_untangle, "patch_untangle", unchanged)


@pytest.mark.parametrize("which", ["cube", "split_face"])
def test_global_untangling_padded_equals_unpadded(global_rounds_only, which):
    m = vj.cube_mesh(3) if which == "cube" else split_face(vj.cube_mesh(3))
    y = _tangled(m)
    assert np.sum(vj.signed_volumes(y, m.tets) <= 0) > 0
    a, b = (vj.untangle_map(m, y, pad_buckets=p, progress=lambda s: None) for p in (False, True))
    assert a.untangled and b.untangled and a.untangle_iterations == b.untangle_iterations >= 1
    # the same ε rounds; each L-BFGS solve stops at its rtol 1e-8 (round-off can end it some steps apart)
    np.testing.assert_allclose(b.points, a.points, rtol=0, atol=1e-7)


def test_global_untangling_of_a_second_mesh_of_the_bucket_compiles_nothing(global_rounds_only):
    jax.clear_caches()  # the first mesh's programs compile here, none are left from an earlier test
    a, b = vj.cube_mesh(3), split_tet(vj.cube_mesh(3), 80)
    vj.untangle_map(a, _tangled(a), progress=lambda s: None)
    with lowered_programs() as traced:
        r = vj.untangle_map(b, _tangled(b), progress=lambda s: None)
    assert r.untangled and r.untangle_iterations >= 1
    # the global rounds compile nothing; the LP moves (unpadded, on the mesh itself) still run the real-size
    # MapParam and one host-to-device transfer: jit(__call__) and jit(stage)
    assert set(traced) <= {"jit(__call__)", "jit(stage)"}, f"compiled again for a mesh of the same bucket: {traced}"
