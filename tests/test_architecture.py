"""The package's shape: layers import only downstream, no import cycles, the library never prints,
modules stay small, the public API is explicit, static arguments are marked, a second optimize call
compiles nothing new."""

import ast
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import lowered_programs

import voldist_jax as vj
from voldist_jax._lazy import read_exports
from voldist_jax._xla_flags import FLAG, installed_jaxlib, tuned_xla_flags

PKG = Path(vj.__file__).resolve().parent
LAYERS = {
    "_errors": 0, "_xla_flags": 0, "_lazy": 0, "core": 1, "geometry": 2, "optim": 3, "parametrization": 4, "app": 5,
    "experiments": 6,
}  # fmt: skip


def _modules():
    """(dotted module name, path) of every module of the package, experiments included."""
    out = []
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG).with_suffix("")
        out.append((("voldist_jax." + ".".join(rel.parts)).removesuffix(".__init__"), p))
    exp = Path(__import__("voldist_jax.experiments").experiments.__path__[0])
    out += [(f"voldist_jax.experiments.{p.stem}", p) for p in sorted(exp.glob("*.py")) if p.stem != "__init__"]
    return out


def _layer(mod: str) -> int | None:
    parts = mod.split(".")
    if parts in (["voldist_jax"], ["voldist_jax", "internal"]):
        return None  # the public re-export module, and the tests' view of the internals
    return LAYERS[parts[1]]


def _imports(mod: str, path: Path) -> set[str]:
    """voldist_jax modules that ``mod`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    pkg = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("voldist_jax")}
        elif isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            name = ".".join(base + ([node.module] if node.module else []))
            if name.startswith("voldist_jax"):
                found.add(name)
                found |= {f"{name}.{a.name}" for a in node.names if f"{name}.{a.name}" in dict(_modules())}
    return found - {mod}


MODULES = _modules()


@pytest.mark.parametrize("mod,path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_point_only_downstream(mod, path):
    me = _layer(mod)
    if me is None:
        return
    for dep in _imports(mod, path):
        if dep == "voldist_jax":  # experiments and the app may use the public API
            assert me >= LAYERS["app"], f"{mod} imports the top-level package"
            continue
        assert _layer(dep) <= me, f"{mod} (layer {me}) imports {dep} (layer {_layer(dep)}): imports point downstream"


def test_no_import_cycles():
    graph = {m: {d for d in _imports(m, p) if d in dict(MODULES)} for m, p in MODULES}
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for d in graph[m]:
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " → ".join(stack[stack.index(d) :] + [d]))
            if d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])


@pytest.mark.parametrize("mod,path", [(m, p) for m, p in MODULES if _layer(m) is not None and _layer(m) <= 4])
def test_library_layers_never_print(mod, path):
    src = path.read_text()
    tree = ast.parse(src)
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "print"]
    assert not calls, f"{mod} calls print()"
    assert "rich" not in {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "from rich" not in src


def _private_imports(path: Path, pkg: list[str]):
    """(line, what) of each ``from X import _name`` in ``path``, and of each import of a private module of
    another subpackage (``voldist_jax.core._stats`` from outside ``core``)."""
    me = ".".join(pkg)
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom) or node.module == "__future__":
            continue
        base = pkg[: len(pkg) - node.level + 1] if node.level else []
        name = ".".join(base + ([node.module] if node.module else []))
        for a in node.names:
            full = f"{name}.{a.name}"
            if a.name.startswith("_") and not a.name.startswith("__"):
                if not (a.name[1:2].islower() and full.startswith(me + ".") and full.count(".") == me.count(".") + 1):
                    yield node.lineno, f"from {name} import {a.name}"  # a module's own submodule is allowed
        parts = name.split(".")
        private = [i for i, p in enumerate(parts) if p.startswith("_") and not p.startswith("__")]
        if name.startswith("voldist_jax.") and private and not me.startswith(".".join(parts[: private[0]])):
            yield node.lineno, f"from {name} import ..."


def test_no_private_names_cross_modules():
    """What two modules share is public within its package; a module reaches another subpackage only
    through that subpackage's public names, and the tests reach internals only through voldist_jax.internal."""
    bad = []
    for mod, path in MODULES:
        pkg = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        if mod in ("voldist_jax", "voldist_jax.internal"):
            continue
        bad += [f"{mod}:{line}: {what}" for line, what in _private_imports(path, pkg)]
    root = PKG.parent
    for folder in ("tests", "benchmarks"):
        for path in sorted((root / folder).glob("**/*.py")):
            bad += [
                f"{path.relative_to(root)}:{line}: {what}"
                for line, what in _private_imports(path, [folder])
                if not any(f"voldist_jax.{m} " in what for m in ("_errors", "_xla_flags", "_lazy"))
            ]
    assert not bad, "private names cross modules:\n" + "\n".join(bad)


def test_experiments_use_only_the_public_api():
    for mod, path in MODULES:
        if mod.startswith("voldist_jax.experiments."):
            for dep in _imports(mod, path):
                assert dep in ("voldist_jax", "voldist_jax.app"), f"{mod} imports {dep}"


def test_public_api_is_explicit_and_private_modules_stay_private():
    src = (PKG / "__init__.py").read_text()
    assert "dir()" not in src and "__all__" not in src
    public = {n for n in dir(vj) if not n.startswith("_")} - set(vj._SUBPACKAGES) - {"internal"}
    for name in public:
        assert f"import {name} as {name}" in src, f"{name} is exported without an explicit re-export"
    for name, sub in read_exports(vj.__file__).items():  # every lazy name resolves to the subpackage's own object
        assert getattr(vj, name) is getattr(importlib.import_module(sub, "voldist_jax"), name)
    for sub in ("core", "geometry", "optim", "optim.newton", "optim.untangle", "parametrization", "app"):
        init = (PKG / sub.replace(".", "/") / "__init__.py").read_text()
        names = re.findall(r"^    from \.{1,2}\w+ import (\w+) as (\w+)$", init, re.M)
        assert names and all(a == b for a, b in names), f"voldist_jax.{sub} re-exports nothing explicitly"
        mod = importlib.import_module(f"voldist_jax.{sub}")
        assert all(hasattr(mod, a) for a, _ in names)
    assert not hasattr(vj, "untangle") and not hasattr(vj, "split_all_boundary_tets")


def test_documented_losses_jit_with_static_names():
    m = vj.cube_mesh(2)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    y = jnp.asarray(vj.cube_ball_map(m.points))
    want = float(vj.vertex_energy(rest, y, "K+lambda*C"))
    assert float(jax.jit(vj.vertex_energy, static_argnames="energy")(rest, y, "K+lambda*C")) == pytest.approx(want)
    assert float(eqx.filter_jit(vj.vertex_energy)(rest, y, "K+lambda*C")) == pytest.approx(want)
    g = jax.grad(vj.vertex_energy, argnums=1)(rest, y, "K+lambda*C")
    assert g.shape == y.shape and np.isfinite(np.asarray(g)).all()
    assert float(jax.jit(vj.tet_energy, static_argnames="energy")(rest, y, "arap")) >= 0.0


def test_second_optimize_call_does_not_recompile():
    m = vj.cube_mesh(3)
    y = vj.cube_ball_map(m.points)
    vj.optimize_map(m, y, max_steps=3)
    rng = np.random.default_rng(0)
    y2 = y + 1e-3 * rng.normal(size=y.shape) * ~m.is_boundary_vertex[:, None]
    with lowered_programs() as traced:
        r = vj.optimize_map(m, y2, max_steps=3, lam=2.0)  # same size, other map and λ: same compiled programs
    assert r.steps >= 1
    assert traced == [], f"traced again: {traced}"


def test_package_import_sizes_the_xla_cpu_pool():
    env = {k: v for k, v in os.environ.items() if k not in ("PJRT_NPROC", "NPROC")}
    code = "import os, voldist_jax; print(os.environ.get('PJRT_NPROC'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) >= 8
    env["NPROC"] = "3"  # a user's own setting wins
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "None"


@pytest.mark.parametrize(
    "environ, jaxlib, expected",
    [
        ({}, "0.10.2", FLAG),
        ({"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}, "0.10.0",
         f"--xla_force_host_platform_device_count=4 {FLAG}"),
        ({"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}, "0.10.2", None),  # the user's own choice
        ({"VOLDIST_XLA_FLAGS": "0"}, "0.10.2", None),  # switched off
        ({"VOLDIST_XLA_FLAGS": "off", "XLA_FLAGS": "--a=1"}, "0.10.2", None),
        ({}, "0.11.0", None),  # untested jaxlib: XLA would abort on a flag it no longer knows
        ({}, "0.9.1", None),
        ({}, "0.10.dev20260101", FLAG),
        ({}, "x.y", None),
        ({}, None, None),  # no jaxlib
    ],
)  # fmt: skip
def test_tuned_xla_flags(environ, jaxlib, expected):
    assert tuned_xla_flags(environ, jaxlib) == expected


def test_package_import_adds_the_xla_flag_and_xla_accepts_it():
    """On the installed jaxlib: importing the package sets the flag where it is tested, and XLA then starts
    and runs a program (an unknown flag would abort the process)."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "VOLDIST_XLA_FLAGS")}
    code = (
        "import os, voldist_jax, jax.numpy as jnp; x = float(jnp.ones(3).sum()); print(os.environ.get('XLA_FLAGS'), x)"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    flags, total = out.stdout.split()
    assert total == "3.0"
    assert flags == (FLAG if tuned_xla_flags({}, installed_jaxlib()) else "None")
    env["VOLDIST_XLA_FLAGS"] = "0"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[0] == "None"


def test_an_eager_parametrization_call_is_one_program():
    """``MapParam(x)`` outside jit compiles one program (not one per eager op: 20 before), then none."""
    from jax import monitoring

    compiles: list[str] = []

    def listener(ev, d, **kw):
        if ev == "/jax/core/compile/backend_compile_duration":
            compiles.append(ev)

    monitoring.register_event_duration_secs_listener(listener)
    try:
        _check_one_program(compiles)
    finally:  # the listener would outlive the test, appending for every later compile
        monitoring.unregister_event_duration_listener(listener)


def _check_one_program(compiles: list[str]) -> None:
    from voldist_jax.optim import MapParam

    m = vj.cube_mesh(4)
    y = jnp.asarray(vj.cube_ball_map(m.points))
    bnd = np.flatnonzero(m.is_boundary_vertex)[:41]  # sizes no other test uses: nothing cached in-process
    free = np.flatnonzero(~m.is_boundary_vertex)[:23]
    p = MapParam(y, jnp.asarray(free), jnp.asarray(bnd), jnp.zeros(3), jnp.asarray(1.0), True)
    x = p.variables()
    compiles.clear()
    y1 = p(x)
    assert len(compiles) <= 1
    compiles.clear()
    y2 = p(x)
    assert compiles == []
    np.testing.assert_allclose(np.asarray(y1), np.asarray(y2))
    np.testing.assert_allclose(np.asarray(y1)[free], np.asarray(y)[free])
    r = np.linalg.norm(np.asarray(y1)[bnd], axis=1)  # the sliding rows are put on the unit sphere
    np.testing.assert_allclose(r, 1.0, rtol=1e-12)


HEAVY = ("jax", "jaxlib", "numba", "matplotlib", "trimesh", "meshio", "scipy", "equinox", "optimistix")


VERBS = [[], ["measure"], ["mesh"], ["mesh", "cube"], ["map"], ["optimize"], ["parametrize"], ["run"],
         ["check-config"], ["render"], ["view"], ["compare"]]  # fmt: skip


@pytest.mark.parametrize("argv", VERBS, ids=lambda a: " ".join(a) or "voldist")
def test_help_loads_no_heavy_module(argv):
    """``voldist [VERB] --help`` builds every parser without JAX, numba, matplotlib, trimesh, meshio or scipy
    (what made it take seconds); which modules load is checked, not the time."""
    code = (
        "import sys\nfrom voldist_jax.app.cli import main\n"
        f"try:\n    main({argv + ['--help']!r})\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "usage: voldist" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout.splitlines()[-1]


def test_importing_the_package_loads_no_jax():
    code = "import sys, voldist_jax, voldist_jax.core, voldist_jax.optim, voldist_jax.app; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_jax_free_names_match_the_registries():
    """The options and the CLI validate against core's JAX-free name lists; they must be the registries' keys."""
    from voldist_jax.core import ENERGIES, ENERGY_NAMES

    assert tuple(ENERGIES) == ENERGY_NAMES
