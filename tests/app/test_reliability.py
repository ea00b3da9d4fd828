"""Reliability (#12): no input is overwritten, checks before work, all-or-nothing outputs, one error contract."""

import hashlib
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

import voldist_jax as vj
from voldist_jax.app.cli import main


def _digest(paths) -> dict:
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths if Path(p).is_file()}


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("voldist: error:"), err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.fixture
def cube(tmp_path):
    m = vj.cube_mesh(2)
    vj.write_mesh(tmp_path / "s.vtu", m.points, m.tets)
    vj.write_mesh(tmp_path / "t.vtu", m.points * [2.0, 1, 1], m.tets)
    return tmp_path


# --------------------------------------------------------------------------- 1, 2: outputs
def _case_paths(d: Path) -> dict:
    (d / "file").write_text("x")
    (d / "adir.vtu").mkdir()
    os.link(d / "s.vtu", d / "hard.vtu")
    (d / "opt.source.vtu").write_bytes((d / "s.vtu").read_bytes())
    return {}


OPT_REFUSALS = [
    # (SOURCE, extra args, message)
    ("opt.source.vtu", ["--out", "opt.vtu", "--split-boundary-tets"], "refusing to overwrite an input"),
    ("s.vtu", ["--out", "hard.vtu"], "refusing to overwrite an input"),
    ("s.vtu", ["--out", "o.vtu", "--json", "hard.vtu"], "refusing to overwrite an input"),
    ("s.vtu", ["--out", "o.vtu", "--csv", "s.vtu"], "refusing to overwrite an input"),
    ("s.vtu", ["--out", "o.xyz"], "no writer for '.xyz'; known: .vtu"),
    ("s.vtu", ["--out", "adir.vtu"], "is an existing directory"),
    ("s.vtu", ["--out", "file/sub/o.vtu"], "file is a file, not a folder"),
    ("s.vtu", ["--out", "o.vtu", "--json", "file/r.json"], "file is a file, not a folder"),
    ("s.vtu", ["--out", "o.vtu", "--json", "o.vtu"], "give different paths"),
    ("s.vtu", ["--out", "o.vtu", "--fixed-base", "1"], "--fixed-base needs --fixed"),
    ("s.vtu", ["--out", "o.vtu", "--fixed", "file", "--boundary", "sphere"], "not sphere"),
    ("s.vtu", ["--out", "o.vtu", "--fixed", "nofile.txt"], "vertex id file not found"),
]


@pytest.mark.parametrize("source,extra,msg", OPT_REFUSALS, ids=[" ".join(c[1]) for c in OPT_REFUSALS])
def test_optimize_refuses_before_any_work(cube, capsys, monkeypatch, source, extra, msg):
    _case_paths(cube)
    monkeypatch.chdir(cube)
    before = _digest(cube.iterdir())
    listing = sorted(p.name for p in cube.iterdir())
    monkeypatch.setattr("voldist_jax.optim.optimize_map", lambda *a, **k: pytest.fail("computed"))
    assert main(["optimize", source, *extra]) == 2
    assert msg in _err_line(capsys)
    assert _digest(cube.iterdir()) == before and sorted(p.name for p in cube.iterdir()) == listing


@pytest.mark.parametrize(
    "args,msg",
    [
        (["measure", "s.vtu", "t.vtu", "--json", "hard.vtu"], "refusing to overwrite an input"),
        (["measure", "s.vtu", "t.vtu", "--vtu", "x.xyz"], "no writer for '.xyz'"),
        (["measure", "s.vtu", "t.vtu", "--vtu", "file/x.vtu"], "is a file, not a folder"),
        (["map", "ball", "s.vtu", "--out", "hard.vtu"], "refusing to overwrite an input"),
        (["map", "ball", "s.vtu", "--out", "adir.vtu"], "is an existing directory"),
        (["mesh", "cube", "--n", "2", "--out", "o.obj"], "no writer for '.obj'"),
        (["mesh", "cube", "--n", "2", "--out", "file/o.vtu"], "is a file, not a folder"),
        (["mesh", "cube", "--n", "400", "--out", "big.vtu"], "over the limit"),
        (["mesh", "cube", "--n", "0", "--out", "o.vtu"], "--n must be >= 1"),
    ],
)
def test_other_verbs_refuse_before_work(cube, capsys, monkeypatch, args, msg):
    _case_paths(cube)
    monkeypatch.chdir(cube)
    before = _digest(cube.iterdir())
    listing = sorted(p.name for p in cube.iterdir())
    assert main(args) == 2
    assert msg in _err_line(capsys)
    assert _digest(cube.iterdir()) == before and sorted(p.name for p in cube.iterdir()) == listing


def test_measure_outputs_all_or_nothing(cube, capsys, monkeypatch):
    """If the second output fails to write, the first is not left behind either."""
    monkeypatch.chdir(cube)

    def boom(*a, **k):
        raise OSError(28, "No space left on device", "r.vtu")

    monkeypatch.setattr("voldist_jax.geometry.write_mesh", boom)  # the name the app calls
    assert main(["measure", "s.vtu", "t.vtu", "--json", "new/r.json", "--vtu", "new/r.vtu"]) == 2
    assert "No space left" in _err_line(capsys)
    assert not (cube / "new").exists()
    assert not [p for p in cube.iterdir() if p.name.startswith(".")]


def test_output_modes_follow_umask(tmp_path):
    old = os.umask(0o027)
    try:
        m = vj.one_tet()
        vj.write_mesh(tmp_path / "a.vtu", m.points, m.tets)
        vj.write_mesh(tmp_path / "a.t", m.points, m.tets)
    finally:
        os.umask(old)
    for name in ("a.vtu", "a.t"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o640


# --------------------------------------------------------------------------- 3: no silent nonsense
@pytest.mark.parametrize("lam", ["nan", "inf", "-1"])
def test_cli_lambda_must_be_finite_nonneg(cube, capsys, lam):
    assert main(["optimize", str(cube / "s.vtu"), "--out", str(cube / "o.vtu"), "--lam", lam]) == 2
    assert "lam must be finite and >= 0" in _err_line(capsys)
    assert not (cube / "o.vtu").exists()


def test_duplicate_tets_are_an_error():
    m = vj.one_tet()
    tets = np.r_[m.tets, m.tets[:, [1, 2, 0, 3]]]  # the same 4 vertices, an even permutation
    with pytest.raises(vj.MeshError, match=r"1 duplicate tets .* tets involved: \[0, 1\]"):
        vj.TetMesh(m.points, tets)


@pytest.mark.parametrize(
    "center,msg",
    [((3.0, 0, 0), "is outside"), ((1.0, 0.3, 0.2), "is on the boundary"), ((1.0 - 1e-9, 0, 0), "is on the boundary")],
)
def test_radial_map_center_must_be_inside(center, msg):
    m = vj.cube_mesh(2)
    with pytest.raises(vj.MapError, match=msg):
        vj.ball_map(m, center=np.asarray(center))
    with pytest.raises(vj.MapError, match=msg):
        vj.cylinder_map(m, center=np.asarray(center))
    vj.ball_map(m, center=np.asarray([0.5, 0.1, -0.2]))  # inside: fine


CONFIG_ERRORS = [
    ("name: x\nexperiment: fig1\nname: y\n", [], "duplicate key 'name' at line 3 (first at line 1)"),
    ("name: x\nexperiment: fig1\nparams: {n: [1], n: [2]}\n", [], "duplicate key 'n'"),
    ("name: x\nexperiment: [fig1\n", [], "not valid YAML"),
    ("\x00\x01binary\xff", [], "not a text"),
    ("name: x\nexperiment: nosuch\n", [], "unknown experiment 'nosuch'"),
    ("name: ../../x\nexperiment: fig1\n", [], "name: must be a plain folder name"),
    ("name: /abs\nexperiment: fig1\n", [], "name: must be a plain folder name"),
    ("name: x\nexperiment: fig1\nparams: {maps: [cube-ball, nosuch]}\n", [], "params.maps: must be one of"),
    ("name: x\nexperiment: fig1\n", ["params.n=[0]"], "params.n: must be"),
    ("name: x\nexperiment: optimize\n", ["optimize.max_steps=-5"], "optimize.max_steps must be >= 0"),
    ("name: x\nexperiment: optimize\n", ["optimize.energy=nosuch"], "optimize.energy must be one of"),
    ("name: x\nexperiment: optimize\n", ["map.radius=-1"], "map.radius: must be finite and > 0"),
    ("name: x\nexperiment: optimize\n", ["domain.edge_length=0"], "domain.edge_length: must be"),
    ("name: x\nexperiment: optimize\n", ["measure.directions=1"], "measure.directions: must be"),
    ("name: x\nexperiment: optimize\n", ["sweep={optimize.lam: [1.0, -2.0]}"], "optimize.lam must be finite"),
    ("name: x\nexperiment: fig5\nparams: {amplitudes: [-1]}\n", [], "params.amplitudes: must be"),
    ("name: x\nexperiment: fig2\nparams: {a: [0]}\n", [], "params.a: must be"),
    ("name: x\nexperiment: optimize\n", ["optimize.lam=[1"], "not valid YAML"),
]


@pytest.mark.parametrize("verb", ["check-config", "run"])
@pytest.mark.parametrize("text,sets,msg", CONFIG_ERRORS, ids=[c[2][:30] for c in CONFIG_ERRORS])
def test_config_checks_shared_by_check_and_run(tmp_path, capsys, verb, text, sets, msg):
    (tmp_path / "c.yaml").write_bytes(text.encode("latin-1"))
    extra = ["--out", str(tmp_path / "runs")] if verb == "run" else []
    args = [verb, str(tmp_path / "c.yaml"), *extra, *[a for s in sets for a in ("--set", s)]]
    assert main(args) == 2
    line = _err_line(capsys)
    assert msg in line, line
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("verb", ["check-config", "run"])
def test_missing_data_file_is_found_before_the_work(tmp_path, capsys, monkeypatch, verb):
    """A ``data:`` path that does not exist fails check-config and run alike, naming the file."""
    monkeypatch.setenv("VOLDIST_DATA", str(tmp_path / "data"))
    (tmp_path / "data").mkdir()
    (tmp_path / "c.yaml").write_text("name: x\nexperiment: fig2\ndomain:\n  kind: tets\n  path: data:tets/nosuch.t\n")
    extra = ["--out", str(tmp_path / "runs")] if verb == "run" else []
    assert main([verb, str(tmp_path / "c.yaml"), *extra]) == 2
    line = _err_line(capsys)
    assert "data:tets/nosuch.t" in line and "not found" in line, line
    assert not (tmp_path / "runs").exists()


# --------------------------------------------------------------------------- 4: one error contract
BAD_INPUTS = [
    ("bad.vtu", b"<VTKFile garbage", "bad.vtu"),
    ("bad.msh", b"$MeshFormat\nnonsense\n", "bad.msh"),
    ("bad_s.mat", b"MATLAB 5.0 garbage" * 20, "bad_s.mat"),
    ("big.t", b"Vertex 0 0 0 0\nVertex 1 1 0 0\nVertex 2 0 1 0\nVertex 3 0 0 1\nTet 0 0 1 2 1e30\n", "big.t:5"),
    ("huge.t", b"Vertex 0 0 0 0\nTet 0 0 1 2 1000000000000000000000000000000\n", "out of range"),
    ("surf.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n", "triangle surface"),
    ("dup.t", b"Vertex 0 0 0 0\nVertex 1 1 0 0\nVertex 2 0 1 0\nVertex 3 0 0 1\nTet 0 0 1 2 3\nTet 1 1 0 3 2\n", "dup"),
]


@pytest.mark.parametrize("name,content,msg", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_source_files_one_line(tmp_path, capsys, name, content, msg):
    (tmp_path / name).write_bytes(content)
    before = _digest([tmp_path / name])
    assert main(["measure", str(tmp_path / name), str(tmp_path / name)]) == 2
    assert msg in _err_line(capsys)
    assert _digest([tmp_path / name]) == before


def test_help_documents_exit_codes(capsys):
    with pytest.raises(SystemExit):
        main(["optimize", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "0 ok; 1 the result is not injective" in out and "130 interrupted" in out
    assert "default 1 for .mat (ABCD), 0 for .npy and text" in out


# --------------------------------------------------------------------------- 6: positional constraints
@pytest.mark.parametrize(
    "name,content,base,want",
    [
        ("a.txt", "1 2\n5\n", None, [1, 2, 5]),
        ("a.txt", "1 2 5", 1, [0, 1, 4]),
        ("a.npy", np.array([3, 0, 3]), None, [0, 3]),
    ],
)
def test_read_vertex_ids(tmp_path, name, content, base, want):
    from voldist_jax.geometry import read_vertex_ids

    p = tmp_path / name
    np.save(p, content) if name.endswith(".npy") else p.write_text(content)
    np.testing.assert_array_equal(read_vertex_ids(p, base, n_vertices=10), want)


def test_read_vertex_ids_abcd_and_errors(tmp_path, data):
    from voldist_jax.geometry import read_vertex_ids

    ids = read_vertex_ids(data("tets/abcd/bar_30K_anchors.mat"))
    assert ids.size == 242 and ids.min() == 0 and ids.max() == 6170  # 1-based in the file
    (tmp_path / "a.txt").write_text("0 10\n")
    with pytest.raises(vj.MeshFormatError, match=r"1 vertex ids out of range .* first \[10\]"):
        read_vertex_ids(tmp_path / "a.txt", n_vertices=10)
    (tmp_path / "b.txt").write_text("0 1.5\n")
    with pytest.raises(vj.MeshFormatError, match="must be integers"):
        read_vertex_ids(tmp_path / "b.txt")


def test_abcd_30k_bar_untangles_with_its_anchors_and_no_flat_tet(data):
    """ABCD's 30K bar, its 242 anchors held: untangled by the measure's rule (flat counts as inverted).

    Counting by sign, the LP moves once left 18 tets of det ~1e-16 here, and the optimizer could not
    take a step (README, "ABCD's untangling problems")."""
    from voldist_jax.geometry import read_vertex_ids

    d = "tets/abcd/"
    mesh, y0 = vj.read_pair(data(d + "twisted_3d_bar_30K_s.mat"), data(d + "twisted_3d_bar_30K_t.mat"))
    fixed = read_vertex_ids(data(d + "bar_30K_anchors.mat"), n_vertices=mesh.n_vertices)
    res = vj.optimize_map(mesh, y0, boundary="free", fixed=fixed, max_steps=0, untangle_eps0=10.0, progress=print)
    assert res.untangled and res.n_inverted_after == 0
    assert vj.measure(res.mesh, res.points).summary["n_inverted"] == 0
    np.testing.assert_array_equal(res.points[fixed], y0[fixed])


def test_free_boundary_untangle_with_fixed_corners(tmp_path, capsys):
    """`optimize --fixed` holds only the listed vertices (bitwise); every other one, boundary included, moves."""
    m = vj.cube_mesh(3)
    y = m.points.copy()
    interior = np.flatnonzero(~m.is_boundary_vertex)
    y[interior[0]] += [0.9, 0.9, 0.9]
    y[interior[-1]] -= [0.9, 0.0, 0.9]
    assert int((vj.signed_volumes(y, m.tets) <= 0).sum()) == 8
    corners = np.flatnonzero((np.abs(m.points) == 1).all(axis=1))[:4]
    face = np.flatnonzero((np.abs(m.points[:, 2]) == 1) & (np.abs(m.points[:, :2]) < 1).all(axis=1))[0]
    y[face, :2] += 0.12  # a boundary vertex off its place: a free boundary lets the optimizer move it
    vj.write_mesh(tmp_path / "s.vtu", m.points, m.tets)
    vj.write_mesh(tmp_path / "t.vtu", y, m.tets)
    (tmp_path / "fixed.txt").write_text(" ".join(str(i + 1) for i in corners) + "\n")
    args = ["optimize", str(tmp_path / "s.vtu"), str(tmp_path / "t.vtu"), "--out", str(tmp_path / "o.vtu")]
    args += ["--fixed", str(tmp_path / "fixed.txt"), "--fixed-base", "1", "--boundary", "free", "--max-steps", "5"]
    assert main([*args, "--quiet"]) == 0
    assert "fixed: 4 vertices" in capsys.readouterr().out
    _, out = vj.read_pair(tmp_path / "s.vtu", tmp_path / "o.vtu")
    assert int((vj.signed_volumes(out, m.tets) <= 0).sum()) == 0
    np.testing.assert_array_equal(out[corners], y[corners])
    assert np.abs(out[face] - y[face]).max() > 1e-3  # the boundary moved


# --------------------------------------------------------------------------- 5: run folders
def test_failed_run_leaves_no_folder_and_incomplete_runs_are_reported(tmp_path, monkeypatch, capsys):
    import voldist_jax.experiments.optimize as exp
    from voldist_jax.internal import runner

    INCOMPLETE, incomplete_runs, run_experiment = runner.INCOMPLETE, runner.incomplete_runs, runner.run_experiment

    def fail(cfg, ctx):
        (ctx.point_dir / "half.vtu").write_text("partial")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(exp, "run_point", fail)
    cfg = REPO / "configs" / "optimize.yaml"
    sets = ["domain.kind=cube", "domain.n=2", "map.kind=cube-ball"]
    with pytest.raises(RuntimeError, match="disk on fire"):
        run_experiment(cfg, sets, out=tmp_path / "runs", progress=False)
    assert not (tmp_path / "runs").exists()  # nothing it created is left, not even empty folders
    old = tmp_path / "runs" / "optimize" / "20200101-000000-000000"
    old.mkdir(parents=True)
    (old / INCOMPLETE).write_text("")
    assert incomplete_runs(tmp_path / "runs" / "optimize") == [old]
    with pytest.raises(RuntimeError):
        run_experiment(cfg, sets, out=tmp_path / "runs", progress=True)
    assert "incomplete earlier run of optimize" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "runs" / "optimize").iterdir()) == [old.name]


def test_run_out_under_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["run", str(REPO / "configs" / "fig1.yaml"), "--out", str(tmp_path / "f" / "runs")]) == 2
    assert "is a file, not a folder" in _err_line(capsys)


# --------------------------------------------------------------------------- 7: the shipped main-job mesh
def test_default_wave_is_the_shipped_mesh():
    from importlib.resources import files

    from voldist_jax.geometry import wave_mesh

    m = wave_mesh([(0.1, 10)], edge_length=0.08, resolution=4)
    with files("voldist_jax").joinpath("data/default_wave.npz").open("rb") as fh, np.load(fh) as z:
        np.testing.assert_array_equal(m.points, z["points"])
        np.testing.assert_array_equal(m.tets, z["tets"])
    assert "shipped" in m.name and m.n_tets == 11689


_SIGNAL_SCRIPT = """
import os, signal, sys, time
import voldist_jax.geometry as dom  # the public names the app calls
from voldist_jax.app.cli import main

out, mode = sys.argv[1], sys.argv[2]
real = dom.cube_mesh

def killed(*a, **k):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)  # the handler raises KeyboardInterrupt here
    sys.exit("SIGTERM did not interrupt")

def swallowing(*a, **k):
    try:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100):
            time.sleep(0.01)
    except KeyboardInterrupt:
        pass  # swallowed, as a library might
    return real(*a, **k)

before = signal.getsignal(signal.SIGTERM)
dom.cube_mesh = killed if mode == "term" else swallowing
rc = main(["mesh", "cube", "--n", "2", "--out", os.path.join(out, "c.vtu")])
assert signal.getsignal(signal.SIGTERM) == before, "handler not restored"
assert not os.listdir(out), os.listdir(out)
dom.cube_mesh = real
rc2 = main(["mesh", "cube", "--n", "1", "--out", os.path.join(out, "d.vtu")])  # the flag is per call
print("rc", rc, rc2)
"""


@pytest.mark.parametrize(
    "mode",
    [
        pytest.param("term", id="SIGTERM is an interrupt with no output"),
        pytest.param("int", id="a swallowed SIGINT still writes nothing"),
    ],
)
def test_signals_interrupt_with_no_output(tmp_path, mode):
    """A real signal to a real process (a subprocess: a signal that slipped past the handler would
    otherwise kill the whole test run, as it did once in a loaded CI run). SIGTERM raises
    KeyboardInterrupt; a library that swallows it cannot make the CLI publish outputs after it."""
    import subprocess
    import sys

    out = tmp_path / "out"
    out.mkdir()
    r = subprocess.run(
        [sys.executable, "-c", _SIGNAL_SCRIPT, str(out), mode], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "rc 130 0" in r.stdout
    assert "interrupted" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["d.vtu"]
