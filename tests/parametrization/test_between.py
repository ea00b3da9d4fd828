"""map_between (issue 32): known answers on small meshes, each checked for injectivity independently."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import voldist_jax as vj
from voldist_jax.geometry import cube_mesh, wave_mesh
from voldist_jax.parametrization import BallMap, ball_map_of, candidate_rotations, map_between

QUIET = {"progress": lambda s: None}


def box(n=3, split=6):
    """A box with three distinct axes (the alignment's principal axes are well defined)."""
    m = cube_mesh(n, split=split)
    return vj.TetMesh(m.points @ np.diag([1.0, 0.75, 0.5]), m.tets, name=f"box{n}_{split}")


def check_injective(res, mesh_b: vj.TetMesh) -> None:
    """Independently of map_between's verdict: every tet positive by the relative rule, A's boundary vertices on
    B's boundary surface to 1e-9 of B's diagonal, and the image volume B's within 20% (A covers B once, not
    twice; not exactly, since A's flat boundary triangles cut across B's creases and curvature)."""
    import igl

    m, y = res.mesh, np.asarray(res.points)
    ex = m.points[m.tets][:, 1:] - m.points[m.tets][:, :1]
    ey = y[m.tets][:, 1:] - y[m.tets][:, :1]
    j = np.swapaxes(ey, 1, 2) @ np.linalg.inv(np.swapaxes(ex, 1, 2))
    sigma = np.linalg.svd(j, compute_uv=False)
    assert not np.asarray(vj.is_inverted(sigma, np.linalg.det(j))).any()
    diag = float(np.linalg.norm(np.ptp(mesh_b.points, axis=0)))
    sq = igl.point_mesh_squared_distance(y[m.boundary_vertices], mesh_b.points, mesh_b.boundary_faces)[0]
    assert np.sqrt(sq.max()) <= 1e-9 * diag, np.sqrt(sq.max()) / diag
    vol = float(np.sum(vj.signed_volumes(y, m.tets)))
    assert vol == pytest.approx(float(mesh_b.volumes.sum()), rel=0.2)
    assert res.injective and res.folded_boundary == 0


@pytest.fixture(scope="module")
def box_ball():
    return ball_map_of(box(), **QUIET)


def test_similarity_image(box_ball):
    """B = s·Q·A + t with the same tets, Q not the identity: max K ≤ 1.01 and C·s within 1% of 1."""
    a = box()
    q = Rotation.from_euler("xyz", [30, 50, 70], degrees=True).as_matrix()
    s = 0.5
    b = vj.TetMesh(s * a.points @ q.T + [3.0, -1.0, 2.0], a.tets, name="similar")
    res = map_between(box_ball, b, **QUIET)
    assert res.alignment != "identity" and np.allclose(res.rotation, q, atol=0.05)
    assert res.summary["K_max"] <= 1.01
    assert abs(res.summary["C_max"] * s - 1) <= 0.01 and abs(res.summary["C_mean"] * s - 1) <= 0.01
    assert res.via_ball["bound"] == pytest.approx(res.via_ball["K_A_B3"] * res.via_ball["K_B_B3"])
    check_injective(res, b)
    rep = res.as_dict()
    assert rep["K_AB_upper"] == res.summary["K_max"] and rep["start"]["K_max"] is not None
    assert {"align", "untangle_held", "verdict"} <= set(rep["stages"])


def test_identity_alignment_without_auto(box_ball):
    """align='identity' on a rotated copy keeps R = I (and still gives an injective map)."""
    a = box()
    q = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    b = vj.TetMesh(a.points @ q.T, a.tets, name="turned")
    res = map_between(box_ball, b, vj.BetweenOptions(align="identity", slide_rounds=0), **QUIET)
    assert res.alignment == "identity" and np.allclose(res.rotation, np.eye(3))
    check_injective(res, b)


def test_candidate_rotations_are_rotations():
    rots = candidate_rotations(box(2), box(2))
    assert len(rots) == 25
    for _, r in rots:
        assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)


def test_ball_map_round_trip(box_ball, tmp_path):
    box_ball.save(tmp_path / "b.npz")
    back = BallMap.load(tmp_path / "b.npz")
    assert np.array_equal(back.points, box_ball.points) and np.array_equal(back.mesh.tets, box_ball.mesh.tets)
    assert back.summary["K_max"] == box_ball.summary["K_max"] and back.radius == box_ball.radius


def test_two_meshings_of_one_box():
    """Two different meshings of the same box (Kuhn 6-split at N=3, 5-split at N=4): K̄ ≤ 1.05, max K ≤ 2."""
    a, b = box(3, 6), box(4, 5)
    res = map_between(a, b, **QUIET)
    assert res.summary["K_mean"] <= 1.05, res.summary["K_mean"]
    assert res.summary["K_max"] <= 2.0, res.summary["K_max"]
    check_injective(res, b)


@pytest.fixture(scope="module")
def wave():
    """A non-star wave domain (amplitude 0.4, ω = 3), about 2.4k tets."""
    return wave_mesh([(0.4, 3)], edge_length=0.3, resolution=3)


@pytest.mark.slow
def test_affine_image_of_non_star(wave):
    """B = M·A with K(M) = 3, A not star-shaped: max K ≤ 1.1·3 (M itself is a candidate: the affine ICP start
    finds it, max K 3.11; target max then ends at 2.41, below K(M), measured 2026-12-22)."""
    rx = Rotation.from_euler("x", 0.5).as_matrix()
    m = np.diag([np.sqrt(3.0), 1.0, 1.0]) @ rx  # σ = (√3, 1, 1): K = max(σ1³/det, det/σ3³) = 3
    b = vj.TetMesh(wave.points @ m.T, wave.tets, name="affine")
    res = map_between(wave, b, vj.BetweenOptions(target="max"), **QUIET)
    assert res.summary["K_max"] <= 3.3, res.summary["K_max"]
    check_injective(res, b)


@pytest.mark.slow
def test_swap_symmetry_non_star(wave):
    """K is symmetric: A → B and B → A give estimates within 10% (A a wave, B a wave of other waves)."""
    b = wave_mesh([(0.3, 4)], edge_length=0.3, resolution=3)
    ab, ba = map_between(wave, b, **QUIET), map_between(b, wave, **QUIET)
    for r, target in ((ab, b), (ba, wave)):
        check_injective(r, target)
    for k in ("K_mean", "C_mean"):
        assert ab.summary[k] == pytest.approx(ba.summary[k], rel=0.1), (k, ab.summary[k], ba.summary[k])
