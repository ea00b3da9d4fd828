"""MkDocs hook: API pages listing every public name a package re-exports, grouped by topic.

A page holds a marker such as ``<!-- api-reference: voldist_jax.core -->``. At build time the hook reads
that package's ``__init__.py`` (its syntax tree, without importing it), takes every explicit re-export
(``from ._jacobian import rest_geometry as rest_geometry``, ``if TYPE_CHECKING:`` blocks included), groups
the names by the module that defines them, and writes one section per module with one mkdocstrings
block per name (``::: voldist_jax.core.rest_geometry``). A new public name therefore appears without an
edit here, and a name mkdocstrings cannot resolve fails ``mkdocs build --strict``.

``<!-- api-reference: PKG PREFIX... -->`` keeps the names defined in modules whose path (relative to PKG)
starts with one of the PREFIXes; ``<!-- api-reference: PKG else FALLBACK PREFIX... -->``: when PKG does
not exist or re-exports nothing, document what FALLBACK re-exports from those modules instead.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MARKER = re.compile(r"<!--\s*api-reference:\s*(.+?)\s*-->")

# Section titles by the defining module's last component (other modules: the module's name).
TITLES = {
    "_mesh": "Meshes",
    "_jacobian": "Jacobians and rest geometry (Eq. 14–15, 17)",
    "_rings": "Vertex rings (Eq. 15 as a gather)",
    "_singular": "Singular values (Eq. 16)",
    "_svd3": "The 3×3 singular-value kernel",
    "_dilatation": "Dilatations H, K, C, C′ (Eq. 7–9, 20–21)",
    "_stats": "Measures and statistics (Eq. 11–12, 26–27)",
    "_energies": "Energies (Eq. 28 and others)",
    "_scale": "Many maps, many devices",
    "_precision": "Precision",
    "_io": "Mesh files",
    "_domains": "Domains (cube, wave Eq. 25, 29)",
    "_maps": "Maps (Eq. 22–24, affine, Möbius)",
    "_raycast": "Ray casting",
    "_surfaces": "Surfaces and tetrahedralization",
    "_surface_repair": "Surface repair and topology-keeping meshing",
    "_topology": "Surface topology",
    "_refine": "Refinement (mesh surgery)",
    "_options": "Options and results",
    "_objective": "The objective fn(y, args)",
    "_linesearch": "Flip-avoiding line search",
    "_solvers": "Solvers",
    "_driver": "The driver",
    "_newton": "Projected Newton",
    "_blocks": "Hessian blocks",
    "_sliding": "Sliding boundary (tangent frames)",
    "_linsolve": "Sparse SPD solves (PARDISO, CHOLMOD)",
    "_garanzha": "The Garanzha barrier",
    "_untangle": "Untangling the whole map",
    "_patch": "Patch untangling",
    "_ring_untangle": "Untangling the ring averages",
    "_sphere": "The boundary on the sphere",
    "_pipeline": "The ball pipeline",
    "_parametrize": "The ball pipeline",
    "_sphere_map": "Sphere map of the boundary",
    "_harmonic": "Harmonic extension",
    "_relax": "Relaxation on the sphere",
    "_errors": "Errors",
}


def _init_file(package: str) -> Path | None:
    base = ROOT.joinpath(*package.split("."))
    init = base / "__init__.py"
    return init if init.is_file() else None


def reexports(package: str) -> list[tuple[str, str]]:
    """(defining module relative to ``package``, name) for each explicit public re-export, in file order."""
    init = _init_file(package)
    if init is None:
        return []
    out = []
    for node in ast.walk(ast.parse(init.read_text(), filename=str(init))):
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            for alias in node.names:
                if alias.asname == alias.name and not alias.name.startswith("_"):
                    out.append((node.module, alias.name))
    return out


def _select(spec: str) -> tuple[str, list[tuple[str, str]]]:
    package, *prefixes = spec.split()
    names = reexports(package)
    if prefixes:
        names = [(m, n) for m, n in names if any(m.startswith(p) for p in prefixes)]
    return package, names


def _names_for(spec: str) -> tuple[str, list[tuple[str, str]]]:
    primary, _, fallback = spec.partition(" else ")
    package, names = _select(primary)
    if not names and fallback.strip():
        package, names = _select(fallback)
    return package, names


def api_markdown(spec: str) -> str:
    """The sections for one marker."""
    package, names = _names_for(spec)
    if not names:
        return f"*`{spec.split()[0]}` re-exports no public names in this version.*\n"
    groups: dict[str, list[str]] = {}
    for module, name in names:
        groups.setdefault(module, []).append(name)
    lines = []
    for module, members in groups.items():
        last = module.split(".")[-1]
        lines += [f"## {TITLES.get(last, last.lstrip('_').replace('_', ' ').capitalize())}", ""]
        lines += [f"Defined in `{package}.{module}`, public as `{package}.NAME`.", ""]
        for name in members:
            lines += [
                f"::: {package}.{name}",
                "    options:",
                "      show_root_heading: true",
                "      show_root_full_path: false",
                "      heading_level: 3",
                "",
            ]
    return "\n".join(lines)


def on_page_markdown(markdown: str, page, config, files) -> str:
    """MkDocs ``on_page_markdown`` event: expand every API marker of the page."""
    return MARKER.sub(lambda m: api_markdown(m.group(1)), markdown)


if __name__ == "__main__":
    import sys

    print(api_markdown(" ".join(sys.argv[1:]) or "voldist_jax"))
