"""Topology checks, surface repair, the bijective sphere map and harmonic extension (issue 10).

Fast tests use small generated shapes: a U-bend and a spiral limb (a capped tube bent by 180° and 330°)."""

import numpy as np
import pytest
import trimesh
from helpers import bent_tube

import voldist_jax as vj
from voldist_jax.geometry import (
    repair_surface,
    tetrahedralize_keeping_topology,
)
from voldist_jax.parametrization import (
    area_centroid,
    ball_automorphism,
    cone_dets,
    harmonic_extension,
    mobius_center,
    n_folded,
    project_to_sphere,
    sphere_map,
)


def radial_folded(m) -> int:
    """Folded triangles of the central projection from the area centroid (what the radial ball map does)."""
    u = project_to_sphere(m.vertices - m.center_mass)
    return n_folded(u, m.faces)


@pytest.fixture(scope="module")
def ubend():
    return bent_tube(np.pi, size=0.15)


# ---------------------------------------------------------------------------- sphere map
def test_mobius_centering_puts_centroid_at_origin():
    s = trimesh.creation.icosphere(3)
    w = s.area_faces
    u = project_to_sphere(ball_automorphism(np.asarray(s.vertices), np.array([0.1, -0.3, 0.5])))
    assert np.linalg.norm(area_centroid(u, s.faces, w)) > 0.1
    u2, steps, norm = mobius_center(u, s.faces, w, tol=1e-8)
    assert norm < 1e-8 and np.linalg.norm(area_centroid(u2, s.faces, w)) < 1e-8 and steps > 0
    assert np.allclose(np.linalg.norm(u2, axis=1), 1.0) and n_folded(u2, s.faces) == 0


@pytest.fixture(scope="module")
def spiral():
    return bent_tube(np.radians(330), bend_radius=1.0, tube_radius=0.18, size=0.15)


@pytest.mark.parametrize("shape", ["ubend", "spiral"])
def test_sphere_map_bijective_where_radial_folds(shape, request):
    m = request.getfixturevalue(shape)
    assert radial_folded(m) > 0.1 * len(m.faces)  # the radial map folds a good part of the boundary
    flow = {"flow_steps": 100, "dt": 0.5} if shape == "spiral" else {}  # a long limb needs a longer flow to round
    U, rep = sphere_map(m.vertices, m.faces, repair="local", **flow)
    assert rep.n_folded_after == 0, rep
    assert np.allclose(np.linalg.norm(U, axis=1), 1.0)
    assert cone_dets(U, m.faces).min() > 0


def test_relaxing_the_sphere_map_uncrowds_a_limb_and_keeps_it_unfolded(ubend):
    from voldist_jax.parametrization import area_share, relax_surface_on_sphere

    U, rep = sphere_map(ubend.vertices, ubend.faces, repair="local")
    assert rep.n_folded_after == 0
    before = area_share(ubend.vertices, ubend.faces, U)
    assert before.min() < 1e-4  # the conformal map crowds the U-bend's ends
    U2, steps = relax_surface_on_sphere(ubend.vertices, ubend.faces, U, max_steps=60)
    after = area_share(ubend.vertices, ubend.faces, U2)
    assert 1 <= steps < 60
    assert after.min() > 1000 * before.min() and 0.5 < np.median(after) < 2.0
    assert n_folded(U2, ubend.faces) == 0 and cone_dets(U2, ubend.faces).min() > 0
    np.testing.assert_allclose(np.linalg.norm(U2, axis=1), 1.0, atol=1e-12)


def test_sphere_map_refuses_genus_1():
    t = trimesh.creation.torus(1.0, 0.3)
    with pytest.raises(vj.SurfaceError, match="genus 1"):
        sphere_map(t.vertices, t.faces)


def test_harmonic_extension_fixes_boundary(ubend):
    mesh, _ = tetrahedralize_keeping_topology(ubend.vertices, ubend.faces, 0.1, meshers=("tetgen",))
    U, rep = sphere_map(mesh.points, mesh.boundary_faces, repair="local")
    assert rep.ok
    for lap in ("uniform", "cotan"):
        y = harmonic_extension(mesh, U, lap)
        assert np.array_equal(y[mesh.boundary_vertices], U[mesh.boundary_vertices])
        assert np.all(np.linalg.norm(y, axis=1) < 1 + 1e-9)  # inside the ball
    with pytest.raises(vj.MapError, match="boundary positions have shape"):
        harmonic_extension(mesh, U[:3])


@pytest.mark.slow
def test_sumner_cat_02_sphere_map(data):
    from voldist_jax.geometry import read_surface

    s = read_surface(data("surfaces/sumner-cat/cat-02.obj"))
    v, f, _ = repair_surface(s.vertices, s.faces)
    # the local kernel moves alone left 0 of its 9 folds in the last CI and 2 in a later fresh venv (numpy
    # 2.4.6, scipy 1.17.1); parametrize's path (repair "auto": then the Garanzha cone-tet unfold) leaves none
    _, rep = sphere_map(v, f)
    assert rep.n_folded_mobius > 0 and rep.n_folded_after == 0, rep
