"""Exact answers for Eq. 7–9, 14–17, 26–27 and the mesh model."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import cube6
from hypothesis import given, settings
from hypothesis import strategies as st

import voldist_jax as vj
from voldist_jax.core import TET_FACES

# ------------------------------------------------------------------------------ dilatations
LINEAR_CASES = [
    # matrix, K (Eq. 8), C (Eq. 9), H (Eq. 7)
    (np.eye(3), 1.0, 1.0, 1.0),
    (2.0 * np.eye(3), 1.0, 2.0, 1.0),
    (0.5 * np.eye(3), 1.0, 2.0, 1.0),
    (np.diag([2.0, 1.0, 1.0]), 4.0, 2.0, 2.0),  # max(2/1, 8/2)
    (np.diag([4.0, 2.0, 1.0]), 8.0, 4.0, 4.0),  # max(8/1, 64/8)
    (np.diag([1.0, 1.0, 0.25]), 16.0, 4.0, 4.0),  # max(0.25/0.015625, 1/0.25)
    (np.array([[1.0, 1.0, 0], [0, 1, 0], [0, 0, 1]]), None, None, None),  # shear: checked via SVD below
]


@pytest.mark.parametrize("A,K,C,H", LINEAR_CASES)
def test_linear_dilatations(A, K, C, H):
    s = np.linalg.svd(A, compute_uv=False)
    d = np.linalg.det(A)
    if K is None:
        K = max(d / s[2] ** 3, s[0] ** 3 / d)
        C = max(1 / s[2], s[0])
        H = s[0] / s[2]
    sig = vj.singular_values(jnp.asarray(A))
    np.testing.assert_allclose(vj.qc_dilatation(sig, jnp.asarray(d)), K, rtol=1e-12)
    np.testing.assert_allclose(vj.qi_dilatation(sig, jnp.asarray(d)), C, rtol=1e-12)
    np.testing.assert_allclose(vj.condition_number(sig, jnp.asarray(d)), H, rtol=1e-12)


def test_inverted_is_infinite_with_finite_gradient():
    A = jnp.diag(jnp.array([1.0, 1.0, -0.5]))
    s, d = vj.singular_values(A), jnp.linalg.det(A)
    for f in (vj.qc_dilatation, vj.qi_dilatation, vj.condition_number):
        assert jnp.isinf(f(s, d))
        g = jax.grad(lambda a, f=f: f(vj.singular_values(a), jnp.linalg.det(a)))(A)
        assert np.isfinite(np.asarray(g)).all()


def rand_matrix(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    if np.linalg.det(A) < 0:
        A[:, 0] *= -1
    return A


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_inequality_10(seed):
    """Eq. 10 (n = 3): K ≤ H² ≤ C⁴ for random orientation-preserving maps."""
    A = rand_matrix(seed)
    s, d = vj.singular_values(jnp.asarray(A)), jnp.asarray(np.linalg.det(A))
    K, H, C = (float(f(s, d)) for f in (vj.qc_dilatation, vj.condition_number, vj.qi_dilatation))
    assert K <= H**2 * (1 + 1e-10)
    assert H**2 <= C**4 * (1 + 1e-10)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("seed", range(5))
def test_similarity_invariance_of_K_rotation_invariance_of_C(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    A[:, 0] *= np.sign(np.linalg.det(A))
    R1, R2 = random_rotation(rng), random_rotation(rng)
    lam = float(np.exp(rng.normal()))
    f = lambda M, fn: float(fn(vj.singular_values(jnp.asarray(M)), jnp.asarray(np.linalg.det(M))))
    np.testing.assert_allclose(f(lam * R1 @ A @ R2, vj.qc_dilatation), f(A, vj.qc_dilatation), rtol=1e-9)
    np.testing.assert_allclose(f(R1 @ A @ R2, vj.qi_dilatation), f(A, vj.qi_dilatation), rtol=1e-9)


# ------------------------------------------------------------------------------ Jacobians
def test_eq14_face_normals_match_ds_dm_inverse():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(50, 4, 3)))
    y = jnp.asarray(rng.normal(size=(50, 4, 3)))
    np.testing.assert_allclose(vj.tet_jacobians(x, y), vj.tet_jacobians_dsdm(x, y), atol=1e-9)
    # orientation-independent: swapping two rest vertices (and their images) changes nothing
    sw = jnp.array([0, 2, 1, 3])
    np.testing.assert_allclose(vj.tet_jacobians(x[:, sw], y[:, sw]), vj.tet_jacobians(x, y), atol=1e-9)


def test_one_tet_by_hand():
    """Unit corner tet: s_4 (face v1v2v3 in z=0) = (0,0,-1/2); x ↦ (2x, y, z) has J = diag(2,1,1)."""
    m = vj.one_tet()
    xt = jnp.asarray(m.points[m.tets])
    np.testing.assert_allclose(vj.face_area_normals(xt)[0, 3], [0, 0, -0.5])
    np.testing.assert_allclose(vj.face_area_normals(xt)[0, 0], [0.5, 0.5, 0.5])  # slanted face, area √3/2
    y = m.points * np.array([2.0, 1.0, 1.0])
    r = vj.measure(m, y)
    assert r.summary["K_max"] == pytest.approx(4.0) and r.summary["C_max"] == pytest.approx(2.0)
    assert r.summary["H_max"] == pytest.approx(2.0)


@pytest.mark.parametrize("weights", ["volume", "uniform"])
def test_affine_map_every_vertex_jacobian_is_the_matrix(weights):
    m = cube6(2)
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 3))
    A[:, 0] *= np.sign(np.linalg.det(A))
    y = m.points @ A.T + np.array([0.3, -1.0, 2.0])
    rest = vj.rest_geometry(m)
    jt = vj.mapped_jacobians(rest, jnp.asarray(y))
    jv = vj.vertex_jacobians(rest, jt, weights)
    np.testing.assert_allclose(jv, np.broadcast_to(A, jv.shape), atol=1e-10)
    r = vj.measure(m, y, weights=weights)
    s, d = vj.singular_values(jnp.asarray(A)), jnp.asarray(np.linalg.det(A))
    for q, fn in (("K", vj.qc_dilatation), ("C", vj.qi_dilatation), ("H", vj.condition_number)):
        for stat in ("mean", "max", "p50", "p99", "tet_mean", "tet_max"):
            assert r.summary[f"{q}_{stat}"] == pytest.approx(float(fn(s, d)), rel=1e-9), (q, stat)


def test_ring_weights_normalized_and_volume_weighted():
    m = cube6(2)
    rest = vj.rest_geometry(m)
    for w in (rest.w_volume, rest.w_uniform):
        tot = np.bincount(m.tets.ravel(), weights=np.asarray(w).ravel(), minlength=m.n_vertices)
        np.testing.assert_allclose(tot, 1.0, atol=1e-12)
    # a per-tet field equal to the tet volume, volume-averaged: Σ vol² / Σ vol over the ring
    v = jnp.asarray(m.volumes)
    got = vj.vertex_average(rest, v, "volume")
    ring = [np.flatnonzero((m.tets == i).any(1)) for i in range(m.n_vertices)]
    want = [np.sum(m.volumes[r] ** 2) / np.sum(m.volumes[r]) for r in ring]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_volume_ratio_eq17_equals_det():
    m = cube6(2)
    rng = np.random.default_rng(3)
    y = m.points + 0.05 * rng.normal(size=m.points.shape)
    rest = vj.rest_geometry(m)
    det = jnp.linalg.det(vj.mapped_jacobians(rest, jnp.asarray(y)))
    np.testing.assert_allclose(vj.volume_ratios(rest, jnp.asarray(y)), det, rtol=1e-10)


# ------------------------------------------------------------------------------ sigma
def test_sampled_sigma_converges_to_exact():
    rng = np.random.default_rng(4)
    # well-conditioned random maps R1 diag(s) R2, s in [0.5, 2]: the estimator's σ3 error grows
    # like σ1²δ²/σ3 for ill-conditioned J (δ the direction spacing), so convergence is studied here
    J = jnp.asarray(
        np.stack(
            [
                random_rotation(rng) @ np.diag(np.sort(rng.uniform(0.5, 2, 3))[::-1]) @ random_rotation(rng)
                for _ in range(200)
            ]
        )
    )
    exact = vj.singular_values(J)
    errs = []
    for m in (16, 64, 256, 1024, 4096):
        est = vj.sampled_singular_values(J, vj.sphere_directions(m))
        # sampled max/min can only under/over-estimate σ1/σ3
        assert np.all(np.asarray(est[:, 0]) <= np.asarray(exact[:, 0]) * (1 + 1e-12))
        assert np.all(np.asarray(est[:, 2]) >= np.asarray(exact[:, 2]) * (1 - 1e-12))
        errs.append(float(jnp.max(jnp.abs(est - exact) / exact[:, :1])))
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < errs[0] / 50 and errs[-1] < 5e-3, errs


def test_sampled_measure_with_volume_det():
    m = cube6(2)
    A = np.diag([1.5, 1.0, 0.8])
    y = m.points @ A.T
    r_exact = vj.measure(m, y)
    for det_from in ("jacobian", "volume"):
        r = vj.measure(m, y, sigma="sampled", directions=2000, det_from=det_from)
        assert r.summary["K_mean"] == pytest.approx(r_exact.summary["K_mean"], rel=3e-3)
        assert r.summary["C_mean"] == pytest.approx(r_exact.summary["C_mean"], rel=1e-3)


# ------------------------------------------------------------------------------ statistics
def test_cell_average_of_constant_is_constant_and_cells_are_vol_over_8():
    m = cube6(3)
    rest = vj.rest_geometry(m)
    assert float(jnp.sum(rest.cell_volumes)) == pytest.approx(8.0 / 2)  # half of the cube's volume 8
    c = jnp.full(m.n_vertices, 3.7)
    assert float(vj.cell_average(c, rest.cell_volumes)) == pytest.approx(3.7)


def test_cell_average_integrates_linear_field():
    """Σ F(v) vol(Cent(v)) / Σ vol(Cent(v)) is exact for F linear on a symmetric mesh (mean of x+2 over cube = 2)."""
    m = cube6(4)
    rest = vj.rest_geometry(m)
    f = jnp.asarray(m.points[:, 0] + 2.0)
    assert float(vj.cell_average(f, rest.cell_volumes)) == pytest.approx(2.0, abs=1e-12)


def test_inverted_tets_counted_and_left_out():
    m = cube6(2)
    y = m.points.copy()
    center = np.flatnonzero(np.all(m.points == 0, axis=1))[0]
    y[center] = [1.6, 0.1, 0.2]  # push the center vertex out through the boundary: some tets flip
    r = vj.measure(m, y)
    det_t = r.fields["det_t"]
    assert r.summary["n_inverted"] == int((det_t <= 0).sum()) > 0
    assert np.isinf(r.fields["K_t"][det_t <= 0]).all()
    assert np.isfinite(r.summary["K_tet_mean"])
    assert r.summary["n_inverted_vertices"] == int((r.fields["det_v"] <= 0).sum())


def test_bounding_sphere_exact_and_k():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = np.vstack([2.0 * d + [1, 2, 3], 0.5 * rng.normal(size=(100, 3)).clip(-1, 1) + [1, 2, 3]])
    c, r = vj.smallest_enclosing_sphere(pts)
    assert r == pytest.approx(2.0, rel=1e-3) and np.allclose(c, [1, 2, 3], atol=1e-2)
    # two points: radius is half their distance (not a bounding-box radius)
    c2, r2 = vj.smallest_enclosing_sphere(np.array([[0.0, 0, 0], [2, 0, 0], [1, 0.1, 0.1]]))
    assert r2 == pytest.approx(1.0) and np.allclose(c2, [1, 0, 0])
    assert vj.k_factor(2.0, 1.0) == vj.k_factor(1.0, 2.0) == 2.0
    m = cube6(2)
    r = vj.measure(m, 3.0 * m.points)
    assert r.summary["k"] == pytest.approx(3.0) and r.summary["Cb_mean"] == pytest.approx(1.0)


@pytest.mark.parametrize("case", ["sphere_and_inside", "cap", "cap_and_opposite_point", "flat", "cloud"])
def test_bounding_sphere_of_cospherical_points_matches_miniball(case):
    """trimesh's answer against miniball's exact one (Welzl): co-spherical points with the center inside
    their hull (trimesh's least-squares shortcut), a cap (center outside the hull: the furthest-site
    Delaunay), the one point that puts it back, a flat set (trimesh's lower-dimensional branch) and a cloud."""
    import miniball

    rng = np.random.default_rng(7)
    d = rng.normal(size=(800, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c0 = np.array([0.3, -1.0, 2.0])
    pts = {
        "sphere_and_inside": np.vstack([1.5 * d + c0, c0 + 0.5 * d[:200] * rng.uniform(0, 1, (200, 1))]),
        "cap": 1.5 * d[d[:, 2] > 0.5] + c0,
        "cap_and_opposite_point": np.vstack([1.5 * d[d[:, 2] > 0.5] + c0, c0 - [0.0, 0.0, 1.5]]),
        "flat": np.c_[rng.uniform(size=(300, 2)), np.full(300, 0.5)],
        "cloud": rng.uniform(-1, 1, (3000, 3)) * [1.0, 2.0, 0.5],
    }[case]
    c, r = vj.smallest_enclosing_sphere(pts)
    cm, r2 = miniball.get_bounding_ball(pts, rng=np.random.default_rng(0))
    assert r == pytest.approx(float(np.sqrt(r2)), rel=1e-12) and np.allclose(c, cm, atol=1e-12)
    assert np.max(np.linalg.norm(pts - c, axis=1)) <= r * (1 + 1e-15)


def test_least_squares_sphere_exact_on_a_sphere_and_close_near_one():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c, r = vj.core.least_squares_sphere(2.5 * d + [1.0, -2.0, 0.5])
    assert r == pytest.approx(2.5, rel=1e-13) and np.allclose(c, [1.0, -2.0, 0.5], atol=1e-12)
    c, r = vj.core.least_squares_sphere((2.5 + 1e-3 * rng.normal(size=(400, 1))) * d)
    assert abs(r - 2.5) < 1e-3 and np.linalg.norm(c) < 1e-3


def test_measure_under_jit_and_grad():
    m = cube6(2)
    rest = vj.rest_geometry(m)

    @jax.jit
    def kbar(y):
        f = vj.distortion_fields(rest, y)
        return vj.cell_average(f["K_v"], rest.cell_volumes)

    y = jnp.asarray(m.points @ np.diag([1.2, 1.0, 0.9]))
    g = jax.grad(kbar)(y)
    assert np.isfinite(np.asarray(g)).all() and float(jnp.abs(g).max()) > 0
    y0 = jnp.asarray(m.points)
    assert float(kbar(y0)) == pytest.approx(1.0)
    # float32 in, float32 out
    rest32 = vj.rest_geometry(m, dtype=jnp.float32)
    f32 = vj.distortion_fields(rest32, jnp.asarray(m.points, dtype=jnp.float32))
    assert f32["K_v"].dtype == jnp.float32


def test_vmap_over_maps():
    m = cube6(2)
    rest = vj.rest_geometry(m)
    ys = jnp.stack([jnp.asarray(m.points) * s for s in (1.0, 2.0, 3.0)])
    c = jax.vmap(lambda y: vj.cell_average(vj.distortion_fields(rest, y)["C_v"], rest.cell_volumes))(ys)
    np.testing.assert_allclose(c, [1.0, 2.0, 3.0], rtol=1e-12)


# ------------------------------------------------------------------------------ mesh model
BAD_MESHES = [
    ("points shape", np.zeros((4, 2)), [[0, 1, 2, 3]], "shape (n, 3)"),
    ("tets shape", np.eye(4, 3), [[0, 1, 2]], "shape (m, 4)"),
    ("float tets", np.eye(4, 3), [[0, 1.5, 2, 3]], "integer"),
    ("nan", np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0], [0, 0, 1.0]]), [[0, 1, 2, 3]], "NaN/inf"),
    ("index range", np.eye(4, 3), [[0, 1, 2, 7]], "outside [0, 4)"),
    ("repeat", np.eye(4, 3), [[0, 1, 1, 3]], "repeat a vertex"),
    ("unreferenced", np.vstack([np.eye(4, 3)[[3, 0, 1, 2]], [[5, 5, 5]]]), [[0, 1, 2, 3]], "belong to no tet"),
    ("zero volume", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]), [[0, 1, 2, 3]], "zero volume"),
]


@pytest.mark.parametrize("what,P,T,msg", BAD_MESHES, ids=[c[0] for c in BAD_MESHES])
def test_bad_meshes_raise_specific_errors(what, P, T, msg):
    with pytest.raises(vj.MeshError, match=re.escape(msg)):
        vj.TetMesh(np.asarray(P, dtype=float), np.asarray(T))


def test_mixed_orientation_is_an_error_naming_counts():
    m = cube6(2)
    T = m.tets.copy()
    T[[3, 10]] = T[[3, 10]][:, [1, 0, 2, 3]]
    with pytest.raises(vj.MeshError, match=r"2 tets negative and 46 positive, first negative \[3, 10\]"):
        vj.TetMesh(m.points, T)


def test_all_negative_is_reoriented_and_jacobians_unchanged():
    m = cube6(2)
    neg = m.tets[:, [1, 0, 2, 3]]
    with pytest.warns(vj.OrientationNotice, match="re-oriented"):
        m2 = vj.TetMesh(m.points, neg)
    assert m2.reoriented and (vj.signed_volumes(m2.points, m2.tets) > 0).all()
    y = m.points @ np.diag([1.3, 1.0, 0.7]).T
    a = vj.measure(m, y).summary
    b = vj.measure(m2, y).summary
    assert a["K_mean"] == pytest.approx(b["K_mean"], rel=1e-12)


def test_boundary_faces_and_all_boundary_tets():
    m = cube6(2)
    assert len(m.boundary_faces) == 6 * 4 * 2  # 6 sides × 4 squares × 2 triangles
    assert m.n_vertices - len(m.boundary_vertices) == 1  # only the center is interior
    # outward: Σ area-normal · centroid > 0 (divergence theorem gives 3·volume)
    p = m.points[m.boundary_faces]
    n = 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.sum(n * p.mean(1)) == pytest.approx(3 * 8.0)
    assert set(TET_FACES.ravel()) == {0, 1, 2, 3}


@pytest.mark.parametrize("dtype,rtol", [(jnp.float32, 2e-4), (jnp.float64, 1e-12)])
@pytest.mark.parametrize("sigma_method", ["jacobi", "lapack"])
def test_functions_follow_the_input_dtype(dtype, rtol, sigma_method):
    m = vj.cube_mesh(2)
    y64 = vj.cube_ball_map(m.points)
    ref = vj.distortion_fields(vj.rest_geometry(m, dtype=jnp.float64), jnp.asarray(y64), sigma_method="lapack")
    rest = vj.rest_geometry(m, dtype=dtype)
    y = jnp.asarray(y64, dtype=dtype)
    f = vj.distortion_fields(rest, y, sigma_method=sigma_method)
    for key in ("K_v", "C_v", "H_v", "sigma_t", "det_t"):
        assert f[key].dtype == dtype, key
        np.testing.assert_allclose(np.asarray(f[key], np.float64), np.asarray(ref[key]), rtol=rtol, err_msg=key)
    e = vj.vertex_energy(rest, y, "K+lambda*C_smooth", sigma_method=sigma_method)
    g = jax.grad(vj.tet_energy, argnums=1)(rest, y, "symmetric_dirichlet", sigma_method=sigma_method)
    assert e.dtype == dtype and g.dtype == dtype and np.isfinite(np.asarray(g)).all()
