"""Domains (Sections 2.2–2.3): cube meshes, wave surfaces Ω_{A,ω} (Eq. 25, 29), surface checks,
pytetwild tetrahedralization and its cache, and the ``voldist mesh`` / ``voldist map`` verbs."""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from conftest import DATA, data_path  # noqa: E402

from voldist_jax._errors import MeshError, SurfaceError, VoldistError  # noqa: E402
from voldist_jax.internal import cli_domains  # noqa: E402

build_parser = cli_domains.build_parser
from voldist_jax.core import TET_FACES, TetMesh, signed_volumes  # noqa: E402
from voldist_jax.geometry import (  # noqa: E402  # noqa: E402  # noqa: E402
    DEFAULT_POLE_CAP,
    cache_dir,
    check_surface,
    cube_mesh,
    mesh_from_surface_file,
    read_pair,
    read_raw,
    read_surface,
    spherical_angles,
    tetrahedralize,
    wave_mesh,
    wave_radius,
    wave_surface,
)

CAMEL = DATA / "surfaces" / "camel-gallop"


@pytest.fixture
def tmp_cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("VOLDIST_CACHE", str(d))
    return d


def face_counts(tets):
    f = np.sort(tets[:, TET_FACES].reshape(-1, 3), axis=1)
    _, c = np.unique(f, axis=0, return_counts=True)
    return c


# ============================================================================ cube
@pytest.mark.parametrize("split", [5, 6])
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_cube_mesh_positive_and_conforming(n, split):
    m = cube_mesh(n, split=split)
    assert m.n_vertices == (n + 1) ** 3 and m.n_tets == split * n**3
    assert not m.reoriented and (signed_volumes(m.points, m.tets) > 0).all()
    assert np.isclose(m.volumes.sum(), 8.0, rtol=0, atol=1e-12)
    c = face_counts(m.tets)
    assert set(np.unique(c)) <= {1, 2}  # every face in one tet (boundary) or exactly two (interior)
    assert (c == 1).sum() == 6 * 2 * n * n  # each square boundary face is two triangles
    assert np.allclose(m.points[m.boundary_vertices].__abs__().max(axis=1), 1.0)
    assert np.array_equal(np.unique(m.points), np.linspace(-1, 1, n + 1))


@pytest.mark.parametrize("bad", [dict(n=0), dict(n=2.5), dict(n=2, split=4)])
def test_cube_mesh_rejects_bad_arguments(bad):
    with pytest.raises(MeshError, match="cube_mesh"):
        cube_mesh(**bad)


# ============================================================================ waves (Eq. 25, 29)
def test_wave_radius_single_valued_and_continuous_at_poles():
    phi = np.linspace(-np.pi, np.pi, 101)
    waves = [(0.5, 10), (0.1, 3)]
    for pole in (0.0, np.pi):
        r = wave_radius(phi, np.full_like(phi, pole), waves)
        assert np.all(r == 1.0)  # one value whatever φ
    for eps in (1e-2, 1e-3, 1e-4):  # continuous: the spread over φ near a pole shrinks to 0
        for pole in (eps, np.pi - eps):
            r = wave_radius(phi, np.full_like(phi, pole), waves)
            assert np.ptp(r) < 20 * (eps / DEFAULT_POLE_CAP) ** 3
    # without the taper Eq. 25 is multivalued at the pole
    assert np.ptp(wave_radius(phi, np.zeros_like(phi), waves, pole_cap=0.0)) > 0.5


def test_wave_radius_is_eq25_away_from_poles_and_compositions_add():
    rng = np.random.default_rng(0)
    phi = rng.uniform(-np.pi, np.pi, 500)
    theta = rng.uniform(DEFAULT_POLE_CAP, np.pi - DEFAULT_POLE_CAP, 500)
    a, w = 0.5, 10
    eq25 = 1 + a * np.cos(w * phi) * np.cos(w * theta)
    assert np.allclose(wave_radius(phi, theta, [(a, w)]), eq25, rtol=0, atol=1e-15)
    composed = wave_radius(phi, theta, [(0.1, 20), (0.05, 4)])  # Eq. 29: Ω1∘Ω2 adds radial shifts
    parts = 1 + 0.1 * np.cos(20 * phi) * np.cos(20 * theta) + 0.05 * np.cos(4 * phi) * np.cos(4 * theta)
    assert np.allclose(composed, parts, rtol=0, atol=1e-15)


def test_wave_radius_rejects_non_integer_frequency():
    with pytest.raises(VoldistError, match="integer"):
        wave_radius(0.0, 1.0, [(0.1, 2.5)])


def test_wave_surface_closed_outward_and_on_the_radius():
    s = wave_surface([(0.3, 6)], resolution=3)
    assert s.is_watertight and s.is_winding_consistent and s.volume > 0
    check_surface(s.vertices, s.faces)
    r = np.linalg.norm(s.vertices, axis=1)
    phi, theta = spherical_angles(s.vertices / r[:, None])
    assert np.allclose(r, wave_radius(phi, theta, [(0.3, 6)]), rtol=0, atol=1e-12)
    poles = np.flatnonzero(np.abs(np.abs(s.vertices[:, 2]) - r) < 1e-12)
    assert len(poles) == 2 and np.allclose(r[poles], 1.0, atol=1e-15)
    with pytest.raises(VoldistError, match="must be > 0"):
        wave_surface([(0.6, 2), (0.5, 3)])


# ============================================================================ surface checks
def test_surface_check_rejects_camel_01_and_02_accepts_03():
    with pytest.raises(SurfaceError, match=r"camel-gallop-01\.off: .*5 non-manifold edges \(in > 2 faces\)"):
        s = read_surface(data_path("surfaces/camel-gallop/camel-gallop-01.off"))
        check_surface(s.vertices, s.faces, "camel-gallop-01.off")
    with pytest.raises(SurfaceError, match=r"camel-gallop-02\.off: .*1 non-manifold edges .*\[\[2652, 2763\]\]"):
        mesh_from_surface_file(data_path("surfaces/camel-gallop/camel-gallop-02.off"))  # refused before pytetwild runs
    s = read_surface(data_path("surfaces/camel-gallop/camel-gallop-03.off"))
    check_surface(s.vertices, s.faces, "camel-gallop-03.off")


def test_surface_check_names_open_and_flipped_surfaces():
    import trimesh

    s = trimesh.creation.icosphere(1)
    with pytest.raises(SurfaceError, match=r"3 boundary edges \(in 1 face: not watertight\)"):
        check_surface(s.vertices, s.faces[1:])
    f = s.faces.copy()
    f[0] = f[0, ::-1]
    with pytest.raises(SurfaceError, match="3 edges whose two faces disagree in orientation"):
        check_surface(s.vertices, f)
    with pytest.raises(SurfaceError, match="1 degenerate faces"):
        check_surface(s.vertices, np.vstack([s.faces, [[0, 0, 1]]]))


# ============================================================================ tetrahedralize + cache
def test_tetrahedralize_caches_identical_mesh(tmp_cache, tmp_path, monkeypatch):
    import trimesh

    monkeypatch.chdir(tmp_path)
    s = trimesh.creation.icosphere(2)
    m1 = tetrahedralize(s, edge_length=0.25)
    files = list(tmp_cache.glob("tets-*.npz"))
    assert cache_dir() == tmp_cache and len(files) == 1
    assert not (tmp_path / "__tracked_surface.stl").exists()  # pytetwild ran in a scratch folder
    m2 = tetrahedralize(s, edge_length=0.25)
    assert np.array_equal(m1.points, m2.points) and np.array_equal(m1.tets, m2.tets)
    assert (signed_volumes(m1.points, m1.tets) > 0).all()
    assert np.isclose(m1.volumes.sum(), s.volume, rtol=0.05)
    assert len(list(tmp_cache.glob("tets-*.npz"))) == 1
    tetrahedralize(s, edge_length=0.3)  # other parameters: another entry
    assert len(list(tmp_cache.glob("tets-*.npz"))) == 2
    with pytest.raises(VoldistError, match="edge_length must be > 0"):
        tetrahedralize(s, edge_length=-1)


def test_wave_mesh_encloses_the_wave_volume(tmp_cache):
    m = wave_mesh([(0.2, 4)], edge_length=0.1, resolution=3)
    s = wave_surface([(0.2, 4)], resolution=3)
    assert isinstance(m, TetMesh) and np.isclose(m.volumes.sum(), s.volume, rtol=0.03)


# ============================================================================ CLI
def run_cli(*argv) -> int:
    args = build_parser().parse_args([str(a) for a in argv])
    return args.func(args)


def test_cli_mesh_cube_and_maps(tmp_path, capsys):
    src = tmp_path / "cube.vtu"
    assert run_cli("mesh", "cube", "--n", 3, "--split", 5, "--out", src) == 0
    raw = read_raw(src)
    assert raw.points.shape == (64, 3) and raw.tets.shape == (135, 4)
    for kind, extra in [
        ("cube-ball", []),
        ("cube-cylinder", []),
        ("ball", ["--center", "0,0,0", "--radius", 2]),
        ("cylinder", ["--axis", "z"]),
        ("affine", ["--matrix", "2,0,0,0,1,0,0,0,1"]),
        ("mobius", []),
    ]:
        out = tmp_path / f"{kind}.vtu"
        assert run_cli("map", kind, src, "--out", out, *extra) == 0
        mesh, y = read_pair(src, out)
        assert (signed_volumes(y, mesh.tets) > 0).all(), kind
    text = capsys.readouterr().out
    assert "multi-hit directions (not star-shaped): 0" in text and "inverted tets: 0 of 135" in text
    with pytest.raises(VoldistError, match="refusing to overwrite"):
        run_cli("map", "ball", src, "--out", src)
    with pytest.raises(VoldistError, match="9 finite"):
        run_cli("map", "affine", src, "--out", tmp_path / "x.vtu", "--matrix", "1,2,3")
    with pytest.raises(VoldistError, match="--center"):
        run_cli("map", "ball", src, "--out", tmp_path / "x.vtu", "--center", "middle")
    with pytest.raises(VoldistError, match="in pairs"):
        run_cli("mesh", "wave", "--amplitude", 0.1, "--amplitude", 0.2, "--frequency", 3, "--out", tmp_path / "w.vtu")


def test_cli_map_keeps_source_tets_as_written(tmp_path):
    """A .t source with 1-based ids and negative tets: OUT has the same raw tets, so read_pair pairs them."""
    src = data_path("tets/qc_tool/bunny_attributes.t")
    out = tmp_path / "bunny_ball.t"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert run_cli("map", "ball", src, "--out", out, "--center", "bbox", "--radius", 0.69) == 0
        mesh, y = read_pair(src, out)
    assert np.array_equal(read_raw(out).tets, read_raw(src).tets)
    assert np.linalg.norm(y, axis=1).max() <= 0.69 + 1e-12


def test_cli_mesh_surface_refuses_bad_surface(tmp_path, tmp_cache):
    with pytest.raises(SurfaceError, match="non-manifold"):
        run_cli(
            "mesh",
            "surface",
            data_path("surfaces/camel-gallop/camel-gallop-01.off"),
            "--out",
            tmp_path / "c.vtu",
            "--no-repair",
        )
    with pytest.raises(VoldistError, match="refusing to overwrite"):
        run_cli("mesh", "surface", CAMEL / "camel-gallop-03.off", "--out", CAMEL / "camel-gallop-03.off")


@pytest.mark.slow
def test_cli_mesh_surface_and_wave(tmp_path, tmp_cache):
    out = tmp_path / "camel.vtu"
    assert (
        run_cli(
            "mesh",
            "surface",
            data_path("surfaces/camel-gallop/camel-gallop-03.off"),
            "--out",
            out,
            "--edge-length",
            0.1,
        )
        == 0
    )
    assert read_raw(out).tets.shape[0] > 100
    w = tmp_path / "w.vtu"
    assert (
        run_cli(
            "mesh",
            "wave",
            "--amplitude",
            0.1,
            "--frequency",
            10,
            "--amplitude",
            0.05,
            "--frequency",
            3,
            "--resolution",
            4,
            "--out",
            w,
        )
        == 0
    )
    assert read_raw(w).tets.shape[0] > 100
