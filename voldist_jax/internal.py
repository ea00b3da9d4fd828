"""Internals reached by the package's own tests and benchmarks: private modules and helpers.

Nothing here is public API and nothing is promised to stay. The library, the app and the experiments
never import this module; tests of internals import from here only, so that one file lists what they
reach into.
"""

from .app import _cli_domains as cli_domains
from .app import _jaxsetup as jaxsetup
from .app import _render as render
from .app import _runner as runner
from .core import _energies as energies
from .core import _svd3 as svd3
from .geometry import _refine as refine
from .optim.newton import _linsolve as linsolve
from .optim.newton import _newton as newton
from .optim.newton import _sliding as sliding
from .optim.untangle import _patch as patch
from .optim.untangle import _ring_untangle as ring_untangle
from .optim.untangle import _untangle as untangling
from .parametrization import _pipeline as pipeline

__all__ = [
    "cli_domains",
    "energies",
    "jaxsetup",
    "linsolve",
    "newton",
    "patch",
    "pipeline",
    "refine",
    "render",
    "ring_untangle",
    "runner",
    "sliding",
    "svd3",
    "untangling",
]
