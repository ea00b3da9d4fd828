"""Fuzz (#12): corrupted meshes and configs fed to the CLI in-process end with exit 2, one
``voldist: error:`` line on stderr (no traceback), and leave every input file unchanged."""

import contextlib
import hashlib
import io
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import voldist_jax as vj
from voldist_jax.app.cli import main

FUZZ = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _t_text(points, tets) -> str:
    lines = [f"Vertex {i} {float(p[0])!r} {float(p[1])!r} {float(p[2])!r}" for i, p in enumerate(points)]
    lines += [f"Tet {i} {t[0]} {t[1]} {t[2]} {t[3]}" for i, t in enumerate(tets)]
    return "\n".join(lines) + "\n"


MESH = vj.cube_mesh(1)


@st.composite
def corrupt_mesh(draw):
    """(file name, bytes, kind) of a small mesh file that is certainly invalid as a source mesh."""
    pts = [list(map(float, p)) for p in MESH.points]
    tets = [list(map(int, t)) for t in MESH.tets]
    i = draw(st.integers(0, len(tets) - 1))
    v = draw(st.integers(0, len(pts) - 1))
    kind = draw(
        st.sampled_from(
            ["nan", "inf", "index", "negative", "repeat", "duplicate", "flat", "flip", "token", "short", "garbage"]
        )
    )
    if kind == "nan":
        pts[v][draw(st.integers(0, 2))] = float("nan")
    elif kind == "inf":
        pts[v][draw(st.integers(0, 2))] = float("inf")
    elif kind == "index":
        tets[i][draw(st.integers(0, 3))] = len(pts) + draw(st.integers(0, 10**30))
    elif kind == "negative":
        tets[i][draw(st.integers(0, 3))] = -draw(st.integers(1, 10**6))
    elif kind == "repeat":
        tets[i][1] = tets[i][0]
    elif kind == "duplicate":
        tets.append([tets[i][1], tets[i][2], tets[i][0], tets[i][3]])
    elif kind == "flat":
        for k in range(4):
            pts[tets[i][k]][2] = 0.0  # all four vertices of one tet in a plane
    elif kind == "flip":
        tets[i] = [tets[i][1], tets[i][0], tets[i][2], tets[i][3]]  # mixed orientation
    text = _t_text(pts, tets)
    if kind == "token":
        text = text.replace(f"Tet {i} ", f"Tet {i} {draw(st.sampled_from(['x', '1e30', '--', '0x1f']))} ", 1)
    elif kind == "short":
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("Tet")) + "\n"
    elif kind == "garbage":
        ext = draw(st.sampled_from([".vtu", ".msh", ".mat", ".vtk", ".t", ".off"]))
        return f"g{ext}", draw(st.binary(min_size=0, max_size=200)), kind
    return "c.t", text.encode(), kind


def _run(args, inputs) -> tuple[int, str]:
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs}
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([str(a) for a in args])
    after = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs}
    assert after == before, "an input file changed"
    return rc, err.getvalue()


def _assert_one_error(rc, err):
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and lines[0].startswith("voldist: error:"), err
    assert "Traceback" not in err


@FUZZ
@given(corrupt_mesh(), st.sampled_from(["measure-source", "measure-target", "optimize"]))
def test_corrupt_mesh_files(case, verb):
    name, content, kind = case
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        bad = d / name
        bad.write_bytes(content)
        good = d / "good.t"
        good.write_text(_t_text(MESH.points, MESH.tets))
        if verb == "measure-source":
            args = ["measure", bad, good, "--json", d / "r.json"]
        elif verb == "measure-target":
            args = ["measure", good, bad, "--json", d / "r.json"]
        else:
            args = ["optimize", bad, "--out", d / "o.vtu", "--max-steps", "2", "--quiet"]
        rc, err = _run(args, [bad, good])
        if kind == "flat" and verb == "measure-target":
            # a flattened *image* is a valid map to measure: its flat tets are counted, not refused
            assert rc == 0, err
            import json

            assert json.loads((d / "r.json").read_text())["n_inverted"] > 0
            return
        _assert_one_error(rc, err)
        assert not (d / "r.json").exists() and not (d / "o.vtu").exists()


BAD_VALUES = {
    "optimize.max_steps": [-5, "ten", 1.5, None, [1]],
    "optimize.energy": ["nosuch", 3, ""],
    "optimize.lam": [float("nan"), float("inf"), -1, "x"],
    "optimize.boundary": ["open", 1],
    "map.radius": [-1, 0, float("nan"), "big"],
    "map.kind": ["nosuch", 7],
    "map.center": ["middle", [1, 2], [1, 2, float("nan")]],
    "domain.kind": ["torus", None],
    "domain.n": [0, -3, 2.5],
    "domain.resolution": [-1, 99],
    "domain.edge_length": [0, -0.1, float("inf")],
    "measure.directions": [0, 2, "many"],
    "measure.weights": ["mass"],
    "name": ["../../x", "/abs", "a/b", "", 5],
    "params.n": [[0], [], "four", [1.5]],
    "bogus": [1],
}


@st.composite
def corrupt_config(draw):
    if draw(st.integers(0, 5)) == 0:  # arbitrary text or bytes
        return draw(st.one_of(st.text(max_size=80).map(str.encode), st.binary(max_size=80)))
    key = draw(st.sampled_from(sorted(BAD_VALUES)))
    value = draw(st.sampled_from(BAD_VALUES[key]))
    raw = {"name": "fz", "experiment": "fig1" if key.startswith("params") else "optimize"}
    section, _, leaf = key.partition(".")
    if leaf:
        raw[section] = {leaf: value}
    else:
        raw[section] = value
    import yaml

    text = yaml.safe_dump(raw)
    if draw(st.booleans()):
        text += "name: again\n"  # a duplicate key
    return text.encode()


@FUZZ
@given(corrupt_config(), st.sampled_from(["check-config", "run"]))
def test_corrupt_configs(content, verb):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cfg = d / "c.yaml"
        cfg.write_bytes(content)
        args = [verb, cfg] + (["--out", d / "runs", "--quiet"] if verb == "run" else [])
        rc, err = _run(args, [cfg])
        _assert_one_error(rc, err)
        assert not (d / "runs").exists()


def test_0_fuzz_inputs_are_valid_without_corruption(tmp_path):
    """The uncorrupted base mesh passes (so the fuzz cases fail for their corruption)."""
    (tmp_path / "s.t").write_text(_t_text(MESH.points, MESH.tets))
    mesh = vj.read_mesh(tmp_path / "s.t")
    assert mesh.n_tets == MESH.n_tets and np.isfinite(mesh.points).all()
    rc, err = _run(["measure", tmp_path / "s.t", tmp_path / "s.t", "--json", tmp_path / "r.json"], [tmp_path / "s.t"])
    assert rc == 0 and (tmp_path / "r.json").exists(), err
    cfg = tmp_path / "c.yaml"
    cfg.write_text("name: fz\nexperiment: optimize\n")
    assert _run(["check-config", cfg], [cfg])[0] == 0
