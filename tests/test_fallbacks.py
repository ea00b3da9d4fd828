"""The portable install's fallbacks, each run for real with its package hidden (``sys.modules[name] = None``
makes ``import name`` fail, as on a platform without its wheel), in a subprocess: TetGen for pytetwild,
SciPy's SuperLU for cholespy (and PARDISO), the exact float64 ray caster for embreex."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest


def _run_hidden(hidden: list[str], body: str) -> dict:
    """Run ``body`` with the packages ``hidden``; it prints one JSON line, returned as a dict."""
    code = "import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in hidden) + textwrap.dedent(body)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1]) | {"stderr": out.stderr}


def test_without_pytetwild_meshing_falls_back_to_tetgen_and_says_so():
    r = _run_hidden(
        ["pytetwild"],
        """
        import json, logging, trimesh
        import voldist_jax as vj
        from voldist_jax.geometry import pytetwild_available, tetrahedralize_keeping_topology
        logging.basicConfig(level=logging.WARNING)
        s = trimesh.creation.icosphere(2)
        m = vj.tetrahedralize(s, edge_length=0.2, name="ico")
        km, rep = tetrahedralize_keeping_topology(s.vertices, s.faces, edge_length=0.2, name="ico")
        print(json.dumps({"available": pytetwild_available(), "tets": m.n_tets, "vol": float(vj.signed_volumes(
            m.points, m.tets).min()), "mesher": rep.mesher, "reason": rep.reason, "k_tets": km.n_tets}))
        """,
    )
    assert r["available"] is False
    assert r["tets"] > 20 and r["vol"] > 0  # a real, positively oriented mesh
    assert "pytetwild is not installed" in r["stderr"] and "TetGen" in r["stderr"]  # the log line names it
    assert r["mesher"] == "tetgen" and r["k_tets"] > 20
    assert "pytetwild: skipped: pytetwild is not installed" in r["reason"]


def test_without_cholespy_and_pardiso_newton_solves_with_scipy_and_says_so():
    body = """
        import json
        import voldist_jax as vj
        from voldist_jax.optim.newton import linear_solver_name
        m = vj.cube_mesh(3)
        lines = []
        res = vj.optimize_map(m, vj.cube_ball_map(m.points), solver="newton", max_steps=8, progress=lines.append)
        print(json.dumps({"auto": linear_solver_name("auto"), "energy": res.energy_after, "steps": res.steps,
                          "inverted": res.n_inverted_after, "log": [l for l in lines if "linear solver" in l]}))
        """
    fallback = _run_hidden(["pypardiso", "cholespy"], body)
    assert fallback["auto"] == "scipy"
    assert fallback["log"] and "linear solver scipy" in fallback["log"][0]
    reference = _run_hidden([], body)  # the same run with the installed solver
    assert reference["auto"] in ("pardiso", "cholmod")
    assert fallback["inverted"] == 0 and fallback["steps"] == reference["steps"]
    assert fallback["energy"] == pytest.approx(reference["energy"], rel=1e-6)


def test_asking_for_a_missing_solver_says_how_to_install_it():
    r = _run_hidden(
        ["cholespy"],
        """
        import json
        from voldist_jax import VoldistError
        from voldist_jax.optim.newton import linear_solver_name
        try:
            linear_solver_name("cholmod")
            msg = ""
        except VoldistError as e:
            msg = str(e)
        print(json.dumps({"msg": msg}))
        """,
    )
    assert "needs cholespy" in r["msg"] and "pip install cholespy" in r["msg"]


def test_without_embreex_rays_go_to_the_exact_caster():
    r = _run_hidden(
        ["embreex", "trimesh.ray.ray_pyembree"],
        """
        import json
        import voldist_jax as vj
        m = vj.cube_mesh(3)
        y, rep = vj.ball_map(m, return_report=True)
        ref = vj.cube_ball_map(m.points)
        print(json.dumps({"engine": rep.engine, "err": float(abs(y - ref).max())}))
        """,
    )
    assert r["engine"] == "triangle (float64)"
    assert r["err"] < 1e-9  # the cube's closed form (Eq. 22) and the ray cast agree
