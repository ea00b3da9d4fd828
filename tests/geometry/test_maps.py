"""Maps (Sections 2.2–2.3): ζ by ray casting, the ball (Eq. 24) and cylinder (Eq. 23) stretchings,
the cube's closed forms (Eq. 22), affine and Möbius checking maps, and qc_tool's bunny→ball."""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from conftest import data_path  # noqa: E402

from voldist_jax._errors import MapError  # noqa: E402
from voldist_jax.core import measure, qc_dilatation, signed_volumes  # noqa: E402
from voldist_jax.geometry import (  # noqa: E402
    DEFAULT_POLE_CAP,
    ExactIntersector,
    affine_map,
    ball_map,
    boundary_radius,
    cube_ball_map,
    cube_cylinder_map,
    cube_mesh,
    cylinder_map,
    mobius_map,
    read_mesh,
    read_raw,
    resolve_center,
    spherical_angles,
    wave_mesh,
    wave_radius,
    wave_surface,
)


def random_directions(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# ============================================================================ ζ (Eq. 24)
@pytest.mark.parametrize("engine", ["auto", "triangle"])
def test_zeta_on_a_sphere(engine):
    s = wave_surface([], resolution=4)  # the unit sphere, 5120 triangles
    z, crossings = boundary_radius(s, s.vertices, engine=engine)  # rays through the vertices
    assert np.allclose(z, 1.0, rtol=0, atol=1e-12) and (crossings == 1).all()
    z, crossings = boundary_radius(s, random_directions(2000), engine=engine)
    h = np.linalg.norm(s.vertices[s.edges[:, 0]] - s.vertices[s.edges[:, 1]], axis=1).max()
    assert (crossings == 1).all() and np.all(z <= 1 + 1e-12) and np.all(z >= 1 - h**2 / 2)


def test_zeta_on_a_wave_domain_away_from_poles():
    waves = [(0.1, 10)]
    s = wave_surface(waves, resolution=6)
    d = random_directions(3000, seed=1)
    phi, theta = spherical_angles(d)
    away = (theta > DEFAULT_POLE_CAP) & (theta < np.pi - DEFAULT_POLE_CAP)
    z, crossings = boundary_radius(s, d[away])
    exact = wave_radius(phi[away], theta[away], waves)
    assert (crossings == 1).all()  # a radial graph is star-shaped about 0
    err = np.abs(z - exact)
    assert err.max() < 5e-3 and np.median(err) < 1e-3  # piecewise-linear surface error
    r = np.linalg.norm(s.vertices, axis=1)  # at the surface's vertices ζ is exact
    z, _ = boundary_radius(s, s.vertices / r[:, None])
    assert np.allclose(z, r, rtol=0, atol=1e-12)


def test_exact_intersector_hits_edges_and_vertices():
    s = cube_mesh(1).surface()
    tri, ray = ExactIntersector(s).intersects_id(np.zeros((3, 3)), np.array([[1.0, 1, 1], [1, 1, 0], [1, 0, 0]]))
    assert set(ray.tolist()) == {0, 1, 2}  # a corner, an edge, a face center


# ============================================================================ ball map (Eq. 24)
@pytest.mark.parametrize("split", [5, 6])
def test_ball_map_of_cube_is_the_closed_form(split):
    m = cube_mesh(4, split=split)
    y, rep = ball_map(m, return_report=True)
    assert np.allclose(y, cube_ball_map(m.points), rtol=0, atol=1e-12)
    assert rep.n_multi_hit == 0 and rep.n_missed == 0 and rep.n_center == 1 and rep.n_inverted == 0


def test_ball_map_boundary_onto_sphere_and_directions_kept():
    m = cube_mesh(4)
    c = np.array([0.1, -0.2, 0.05])
    for a in (0.5, 1.0, 2.0):
        y, rep = ball_map(m, a=a, center=c, radius=0.7, return_report=True)
        b = m.boundary_vertices
        assert np.allclose(np.linalg.norm(y[b], axis=1), 0.7, rtol=0, atol=1e-12)
        x = m.points - c
        cos = np.einsum("ij,ij->i", x, y) / np.linalg.norm(x, axis=1) / np.linalg.norm(y, axis=1)
        assert np.allclose(cos, 1.0, rtol=0, atol=1e-12)
        assert np.all(np.linalg.norm(y, axis=1) <= 0.7 + 1e-12) and rep.n_multi_hit == 0


def test_ball_map_exponent_a_along_a_ray():
    m = cube_mesh(4)
    y1, y2 = ball_map(m, a=1.0), ball_map(m, a=2.0)
    r1, r2 = np.linalg.norm(y1, axis=1), np.linalg.norm(y2, axis=1)
    assert np.allclose(r2, r1**2, rtol=0, atol=1e-12)  # (r/ζ)^a


def test_ball_map_reports_non_star_shaped_rays_and_inversions():
    # an L-shaped block seen from one arm: rays toward the other arm cross the notch (exit, re-enter)
    m = cube_mesh(4)
    keep = ~((m.points[m.tets].mean(axis=1)[:, 0] > 0) & (m.points[m.tets].mean(axis=1)[:, 1] > 0)).reshape(-1)
    from voldist_jax.core import TetMesh

    ell = TetMesh(m.points, m.tets[keep], allow_unreferenced=True).compact()
    y, rep = ball_map(ell, center=(0.5, -0.5, 0.0), return_report=True)
    assert rep.n_multi_hit > 0 and rep.n_missed == 0
    assert rep.n_inverted == int((signed_volumes(y, ell.tets) <= 0).sum())
    assert "multi-hit directions (not star-shaped)" in str(rep)


def test_ball_map_centers_and_errors():
    m = cube_mesh(2)
    assert np.allclose(resolve_center(m, "bbox"), 0) and np.allclose(resolve_center(m, "centroid"), 0, atol=1e-15)
    with pytest.raises(MapError, match="center must be"):
        ball_map(m, center="middle")
    with pytest.raises(MapError, match="a must be > 0"):
        ball_map(m, a=0.0)
    with pytest.raises(MapError, match="radius must be > 0"):
        ball_map(m, radius=-1.0)


# ============================================================================ cylinder map (Eq. 23)
def test_cylinder_map_of_cube_is_the_closed_form():
    m = cube_mesh(4)
    y, rep = cylinder_map(m, return_report=True)
    assert np.allclose(y, cube_cylinder_map(m.points), rtol=0, atol=1e-12)
    assert rep.n_missed == 0 and rep.n_inverted == 0 and rep.n_multi_hit == 0
    # another axis: the same map with coordinates permuted
    yx = cylinder_map(m, axis="x", radius=2.0)
    assert np.allclose(yx[:, 0], m.points[:, 0]) and np.allclose(np.hypot(yx[:, 1], yx[:, 2]).max(), 2.0)
    with pytest.raises(MapError, match="axis"):
        cylinder_map(m, axis="w")


# ============================================================================ cube closed forms (Eq. 22)
def test_cube_maps_match_closed_forms_at_vertices():
    m = cube_mesh(4)
    x = m.points
    yb = cube_ball_map(m)
    assert np.allclose(np.linalg.norm(yb, axis=1), np.abs(x).max(axis=1), rtol=0, atol=1e-15)
    assert np.allclose(np.linalg.norm(yb[m.boundary_vertices], axis=1), 1.0, rtol=0, atol=1e-15)
    yc = cube_cylinder_map(x)
    assert np.array_equal(yc[:, 2], x[:, 2])
    assert np.allclose(np.hypot(yc[:, 0], yc[:, 1]), np.abs(x[:, :2]).max(axis=1), rtol=0, atol=1e-15)
    # directions kept (ball: in 3-D; cylinder: in each z-plane)
    nz = np.linalg.norm(x, axis=1) > 0
    assert np.allclose(np.cross(x[nz], yb[nz]), 0, atol=1e-15)
    assert np.allclose(x[:, 0] * yc[:, 1] - x[:, 1] * yc[:, 0], 0, atol=1e-15)
    assert not np.any(np.isnan(cube_ball_map(np.zeros((1, 3)))))


# ============================================================================ affine, Möbius
def test_affine_map_has_the_matrix_dilatation():
    m = cube_mesh(2)
    mat = np.array([[2.0, 0.3, 0], [0, 1.0, 0.1], [0, 0, 0.5]])
    y = affine_map(m, mat, offset=(1, 2, 3))
    s = measure(m, y).summary
    sig = np.linalg.svd(mat, compute_uv=False)
    k = float(qc_dilatation(jax.numpy.asarray(sig), np.linalg.det(mat)))
    assert np.isclose(s["K_mean"], k, rtol=1e-10) and np.isclose(s["K_max"], k, rtol=1e-10)
    with pytest.raises(MapError, match="det > 0"):
        affine_map(m, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(MapError, match="9 finite"):
        affine_map(m, [1, 2, 3])


def test_mobius_map_is_conformal_in_the_limit():
    ks = []
    for n in (2, 4, 8):
        m = cube_mesh(n)
        y = mobius_map(m)
        assert (signed_volumes(y, m.tets) > 0).all()  # orientation-preserving
        ks.append(measure(m, y).summary["K_mean"])
    assert ks[0] > ks[1] > ks[2] > 1.0 and ks[2] < 1.05
    # the exact map is a similarity pointwise: check its Jacobian's σ by finite differences
    x0, h = np.array([[0.2, -0.3, 0.4]]), 1e-6
    jac = np.stack(
        [
            (
                mobius_map(x0 + h * e, pole=(3.0, 0, 0), radius=2.0)
                - mobius_map(x0 - h * e, pole=(3.0, 0, 0), radius=2.0)
            )[0]
            / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    sig = np.linalg.svd(jac, compute_uv=False)
    assert np.linalg.det(jac) > 0 and np.ptp(sig) / sig.mean() < 1e-8
    with pytest.raises(MapError, match="inside the points' bounding box"):
        mobius_map(m, pole=(0.0, 0.0, 0.0))


# ============================================================================ wave domain, qc_tool bunny
def test_ball_map_of_a_wave_domain(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLDIST_CACHE", str(tmp_path))
    m = wave_mesh([(0.1, 4)], edge_length=0.1, resolution=3)
    y, rep = ball_map(m, return_report=True)
    b = m.boundary_vertices
    assert rep.n_missed == 0 and rep.n_multi_hit == 0  # a radial graph is star-shaped
    assert np.allclose(np.linalg.norm(y[b], axis=1), 1.0, rtol=0, atol=1e-12)


def test_ball_map_agrees_with_qc_tool_bunny(record_property):
    """qc_tool's bunny_to_ball.t: the radial map about the bbox center onto a ball of radius ≈ 0.6903.

    qc_tool writes 6 decimals, so agreement is ~1e-6 where both find the same ζ. A few percent of
    vertices differ more: rays of this non-star-shaped bunny where qc_tool's ζ is not the
    furthest ray/boundary crossing we find (we check ours against the exact float64 intersector).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = read_mesh(data_path("tets/qc_tool/bunny_attributes.t"))
    q = read_raw(data_path("tets/qc_tool/bunny_to_ball.t")).points
    radius = float(np.linalg.norm(q[m.boundary_vertices], axis=1).max())
    assert abs(radius - 0.6903) < 1e-4
    y, rep = ball_map(m, center="bbox", radius=radius, return_report=True)
    d = np.linalg.norm(y - q, axis=1)
    record_property("bunny_max_dist", float(d.max()))
    record_property("bunny_median_dist", float(np.median(d)))
    print(
        f"bunny vs qc_tool: max {d.max():.3g}, median {np.median(d):.3g}, "
        f"> 1e-4 at {(d > 1e-4).sum()} of {len(d)} vertices; {rep.n_multi_hit} multi-hit rays"
    )
    assert np.median(d) < 5e-6
    assert (d < 1e-4).mean() > 0.95
    assert rep.n_multi_hit > 0 and rep.n_missed == 0  # the bunny is not star-shaped about its bbox center
    on_sphere = np.abs(np.linalg.norm(y[m.boundary_vertices], axis=1) - radius) < 1e-12
    on_sphere_qc = np.abs(np.linalg.norm(q[m.boundary_vertices], axis=1) - radius) < 1e-5
    assert abs(int(on_sphere.sum()) - int(on_sphere_qc.sum())) < 0.01 * len(m.boundary_vertices)
