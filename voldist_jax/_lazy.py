"""Lazy re-exports for the package's ``__init__`` modules (PEP 562).

Each ``__init__`` lists its public names once, as explicit ``from ._module import name as name`` lines under
``if TYPE_CHECKING:`` (what type checkers and documentation tools read), and ends with::

    __getattr__, __dir__ = lazy_exports(__name__, __file__)

A name's module is imported on first access, so importing a package costs nothing until a name is used:
``voldist --help`` answers without loading JAX.
"""

from __future__ import annotations

import ast
import importlib
import sys
from collections.abc import Callable
from typing import Any


def read_exports(file: str) -> dict[str, str]:
    """The names an ``__init__`` re-exports under ``if TYPE_CHECKING:``, each with its module.

    **Arguments:**

    - `file`: the path of the ``__init__.py``.

    **Returns:** ``{name: relative module}``, e.g. ``{"measure": "._stats"}``, in the order written.
    """
    with open(file, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    out: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom):
                    for a in imp.names:
                        out[a.asname or a.name] = "." * imp.level + (imp.module or "")
    return out


def lazy_exports(name: str, file: str, submodules: tuple[str, ...] = ()) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for the package ``name`` whose ``__init__`` is ``file``.

    **Arguments:**

    - `name`: the package's ``__name__``.
    - `file`: its ``__file__``.
    - `submodules`: subpackages reachable as attributes (imported on first access too).

    **Returns:** the two module-level functions of PEP 562.
    """
    exports: dict[str, str] = {}

    def __getattr__(attr: str) -> Any:
        if attr in submodules:
            return importlib.import_module(f".{attr}", name)
        if not exports:
            exports.update(read_exports(file))
        if attr not in exports:
            raise AttributeError(f"module {name!r} has no attribute {attr!r}")
        value = getattr(importlib.import_module(exports[attr], name), attr)
        setattr(sys.modules[name], attr, value)  # next time a plain attribute
        return value

    def __dir__() -> list[str]:
        if not exports:
            exports.update(read_exports(file))
        return sorted(set(vars(sys.modules[name])) | set(exports) | set(submodules))

    return __getattr__, __dir__
