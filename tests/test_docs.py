"""The documentation's checks that need no docs tools: public names have docstrings, the README's
library example runs. (``mkdocs build --strict`` in .ci/run checks links and the API pages.)"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = (
    "voldist_jax",
    "voldist_jax.app",
    "voldist_jax.core",
    "voldist_jax.geometry",
    "voldist_jax.optim",
    "voldist_jax.optim.newton",
    "voldist_jax.optim.untangle",
    "voldist_jax.parametrization",
)


def _reexports(package: str) -> list[str]:
    """Public names re-exported explicitly (``from ._x import name as name``) by a package's ``__init__``,
    read from its syntax tree (lazy ``if TYPE_CHECKING:`` imports included)."""
    init = ROOT.joinpath(*package.split("."), "__init__.py")
    if not init.is_file():
        return []
    return [
        a.name
        for node in ast.walk(ast.parse(init.read_text()))
        if isinstance(node, ast.ImportFrom) and node.level >= 1
        for a in node.names
        if a.asname == a.name and not a.name.startswith("_")
    ]


def _own_doc(obj) -> str:
    """The docstring written for ``obj``, not one Python generates (dataclass and NamedTuple signatures)."""
    doc = inspect.getdoc(obj) or ""
    name = getattr(obj, "__name__", "")
    return "" if inspect.isclass(obj) and doc.startswith(f"{name}(") else doc.strip()


@pytest.mark.parametrize("package", [p for p in PACKAGES if _reexports(p)])
def test_public_names_have_docstrings(package):
    mod = importlib.import_module(package)
    missing = []
    for name in _reexports(package):
        obj = getattr(mod, name)
        if (inspect.isfunction(obj) or inspect.isclass(obj) or callable(obj)) and not _own_doc(obj):
            missing.append(name)
    assert not missing, f"{package}: public names without a docstring: {missing}"


def test_readme_library_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "the README has one library example"
    out = subprocess.run(
        [sys.executable, "-c", blocks[0]], cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "inverted 0" in out.stdout
