"""Topology checks, surface repair, the bijective sphere map and harmonic extension (issue 10).

Fast tests use small generated shapes: a U-bend and a spiral limb (a capped tube bent by 180° and 330°)."""

import numpy as np
import pytest
import trimesh
from helpers import bent_tube

import voldist_jax as vj
from voldist_jax.geometry import (
    check_ball_topology,
    merge_by_position,
    mesh_surface_keeping_topology,
    repair_surface,
    simplify_surface,
    surface_topology,
    tetrahedralize_keeping_topology,
)


@pytest.fixture(scope="module")
def ubend():
    return bent_tube(np.pi, size=0.15)


# ---------------------------------------------------------------------------- topology
def test_topology_of_sphere_and_torus():
    s = surface_topology(trimesh.creation.icosphere(2).faces)
    assert s.is_sphere and s.genus == 0 and s.euler == 2 and s.n_components == 1
    t = surface_topology(trimesh.creation.torus(1.0, 0.3).faces)
    assert t.genus == 1 and not t.is_sphere
    with pytest.raises(vj.SurfaceError, match="genus 1.*one closed, manifold, genus-0"):
        check_ball_topology(trimesh.creation.torus(1.0, 0.3).faces, "torus")


def test_torus_t_refused(data):
    m = vj.read_mesh(data("tets/qc_tool/torus.t"))
    with pytest.raises(vj.SurfaceError, match=r"torus.t: .*genus 1"):
        check_ball_topology(m, "torus.t")


def test_nonmanifold_edge_named():
    b1, b2 = trimesh.creation.box(), trimesh.creation.box()
    b2.apply_translation([1.0, 1.0, 0.0])  # shares one vertical edge with b1
    v, f, _, _ = merge_by_position(np.r_[b1.vertices, b2.vertices], np.r_[b1.faces, b2.faces + 8])
    topo = surface_topology(f)
    assert topo.n_nonmanifold_edges == 1
    a, b = topo.nonmanifold_edges[0]
    assert np.allclose(v[[a, b], :2], 0.5)  # the shared edge x = y = 0.5
    with pytest.raises(vj.SurfaceError, match=rf"1 non-manifold edges .*\[\[{a}, {b}\]\]"):
        check_ball_topology(f, "two boxes")


def test_components_and_open_edges():
    b1, b2 = trimesh.creation.box(), trimesh.creation.box()
    b2.apply_translation([3.0, 0, 0])
    with pytest.raises(vj.SurfaceError, match="2 components"):
        check_ball_topology(np.r_[b1.faces, b2.faces + 8], "apart")
    with pytest.raises(vj.SurfaceError, match="open .boundary. edges"):
        check_ball_topology(b1.faces[1:], "open box")


def _flip(faces, *ids):
    f = np.array(faces)
    f[list(ids)] = f[list(ids)][:, ::-1]
    return f


def _two_boxes_sharing_an_edge():
    b1, b2 = trimesh.creation.box(), trimesh.creation.box()
    b2.apply_translation([1.0, 1.0, 0.0])  # shares the vertical edge x = y = 0.5 with b1
    return merge_by_position(np.r_[b1.vertices, b2.vertices], np.r_[b1.faces, b2.faces + 8])[1]


_CUBE = trimesh.creation.box().faces

# (name, faces, None if accepted else a regex the SurfaceError must match)
TOPOLOGY_CASES = [
    ("closed cube", _CUBE, None),
    (
        "cube, face 5 flipped",
        _flip(_CUBE, 5),
        r"1 faces oriented against their neighbours, first faces \[5\] \(3 edges",
    ),
    ("cube, faces 0 and 7 flipped", _flip(_CUBE, 0, 7), r"2 faces oriented .*first faces \[0, 7\]"),
    ("cube, every face flipped (inward)", _CUBE[:, ::-1], None),
    ("torus", trimesh.creation.torus(1.0, 0.3).faces, r"genus 1"),
    ("open cube", _CUBE[1:], r"3 open \(boundary\) edges"),
    (
        "two cubes sharing an edge",
        _two_boxes_sharing_an_edge(),
        r"1 non-manifold edges \(in > 2 faces\), first \[\[\d+, \d+\]\]",
    ),
]


@pytest.mark.parametrize(("name", "faces", "error"), TOPOLOGY_CASES, ids=[c[0] for c in TOPOLOGY_CASES])
def test_ball_topology_table(name, faces, error):
    if error is None:
        topo = check_ball_topology(faces, name)
        assert topo.is_sphere and topo.n_flipped_faces == 0 and topo.n_inconsistent_edges == 0
    else:
        with pytest.raises(vj.SurfaceError, match=rf"{name}: boundary is not a topological sphere .*{error}"):
            check_ball_topology(faces, name)


def test_flipped_face_named_on_a_large_surface_and_by_check_surface():
    """The minority side is the one named, whatever the face order; check_surface names it too."""
    s = trimesh.creation.icosphere(4)  # 5120 faces
    f = _flip(s.faces, 4000)
    topo = surface_topology(f)
    assert (topo.n_flipped_faces, topo.flipped_faces, topo.n_inconsistent_edges) == (1, (4000,), 3)
    assert topo.genus == 0 and topo.is_closed_manifold and not topo.is_sphere
    with pytest.raises(vj.SurfaceError, match=r"1 faces oriented against their neighbours, first faces \[4000\]"):
        vj.geometry.check_surface(s.vertices, f, "ico")
    # a degenerate face before it does not shift the index check_surface reports
    with pytest.raises(vj.SurfaceError, match=r"first faces \[4001\]"):
        vj.geometry.check_surface(s.vertices, np.r_[[[0, 0, 1]], f], "ico")


def test_many_flipped_faces_counted_first_few_named():
    s = trimesh.creation.icosphere(3)
    ids = list(range(0, 1280, 200))  # 7 faces, no two adjacent
    topo = surface_topology(_flip(s.faces, *ids))
    assert topo.n_flipped_faces == 7 and topo.flipped_faces == tuple(ids[:5])


def test_nonorientable_patch():
    """A Möbius band (a strip of 4 quads, its ends joined with a half twist) has no orientation."""
    top, bot = [0, 1, 2, 3], [4, 5, 6, 7]
    faces = []
    for k in range(4):
        a, b, c, d = top[k], top[(k + 1) % 4], bot[k], bot[(k + 1) % 4]
        if k == 3:  # the twist: the strip's last quad joins top to bottom
            b, d = bot[0], top[0]
        faces += [[a, b, d], [a, d, c]]
    topo = surface_topology(np.array(faces))
    assert topo.n_nonorientable_faces == 8 and topo.n_flipped_faces == 0 and topo.genus is None


# ---------------------------------------------------------------------------- repair
def test_self_intersecting_boxes_repaired_to_genus_0():
    b1, b2 = trimesh.creation.box(), trimesh.creation.box()
    b2.apply_translation([0.5, 0.5, 0.5])
    _, f, rep = repair_surface(np.r_[b1.vertices, b2.vertices], np.r_[b1.faces, b2.faces + 8])
    assert surface_topology(f).is_sphere, rep
    assert rep.n_faces_before == 24 and rep.hausdorff_rel >= 0 and "Hausdorff" in str(rep)


def test_tetrahedralize_keeping_topology_tetgen(ubend):
    mesh, rep = tetrahedralize_keeping_topology(ubend.vertices, ubend.faces, 0.1, meshers=("tetgen",))
    assert rep.mesher == "tetgen" and surface_topology(mesh.boundary_faces).is_sphere
    assert (~mesh.is_boundary_vertex).sum() > 0


def test_target_tets_simplifies_the_surface_tetgen_keeps(ubend, tmp_path):
    """TetGen keeps every surface triangle: a target below that floor is reached by simplifying the surface."""
    path = tmp_path / "ubend.obj"
    ubend.export(path)
    full, _ = tetrahedralize_keeping_topology(ubend.vertices, ubend.faces, 0.1, meshers=("tetgen",))
    target = full.n_tets // 3
    mesh, _, rep = mesh_surface_keeping_topology(path, 0.1, target_tets=target, meshers=("tetgen",))
    assert abs(mesh.n_tets / target - 1) <= 0.05, (mesh.n_tets, target, full.n_tets)
    assert rep.simplified.startswith("simplified ") and "Hausdorff" in rep.simplified
    assert surface_topology(mesh.boundary_faces).is_sphere
    # the volume is still the U-bend's, to the simplification's tolerance
    assert abs(abs(mesh.volumes).sum() / ubend.volume - 1) < 0.05


def test_cli_mesh_surface_target_tets_with_tetgen(ubend, tmp_path, capsys):
    from voldist_jax.app.cli import build_parser
    from voldist_jax.geometry import read_mesh

    path, out = tmp_path / "ubend.obj", tmp_path / "ubend.vtu"
    ubend.export(path)
    argv = ["mesh", "surface", str(path), "--out", str(out), "--mesher", "tetgen", "--target-tets", "3000"]
    args = build_parser().parse_args(argv)
    assert args.func(args) == 0
    assert abs(read_mesh(out).n_tets / 3000 - 1) <= 0.05
    said = capsys.readouterr().out
    assert "tetgen: " in said and "surface simplified" in said, said
    args = build_parser().parse_args(argv[:-1] + ["0"])
    with pytest.raises(vj.VoldistError, match="--target-tets must be >= 1, got 0"):
        args.func(args)


def test_simplify_surface_refuses_what_is_not_genus_0():
    t = trimesh.creation.torus(1.0, 0.3, major_sections=48, minor_sections=24)
    with pytest.raises(vj.SurfaceError, match="genus 1"):
        simplify_surface(t.vertices, t.faces, 600)


def test_tetrahedralize_refuses_torus():
    t = trimesh.creation.torus(1.0, 0.3)
    with pytest.raises(vj.SurfaceError, match="genus 1"):
        tetrahedralize_keeping_topology(t.vertices, t.faces, 0.1, meshers=("tetgen",))
