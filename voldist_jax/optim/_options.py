"""The optimizer's options and result: one definition each.

:class:`OptimizeOptions` is the single list of the optimizer's options. The signature of
:func:`~voldist_jax.optimize_map`, the ``optimize`` section of an experiment config, the flags of
``voldist optimize`` and the ``options`` object of its JSON are all derived from its fields, so a
new option is one field here. Each field's metadata holds its help text and, where they apply,
its choices and its check; :meth:`OptimizeOptions.__post_init__` runs them all.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import VoldistError
from ..core import ENERGY_NAMES, SIGMA_METHODS

if TYPE_CHECKING:  # for the result's annotations only: the options load without JAX (voldist --help)
    from ..core import RestGeometry, TetMesh

SOLVERS = ("lbfgs", "newton", "bfgs", "nonlinear_cg", "gradient_descent", "jaxopt_lbfgs")
LEVELS = ("vertex", "tet", "both")
BOUNDARIES = ("fixed", "sphere", "free")
LINEAR_SOLVERS = ("auto", "pardiso", "cholmod", "scipy")
NEWTON_HESSIANS = ("full", "tet")


def option(default, help: str, choices=None, check: Callable[[Any], bool] | None = None, must: str = ""):
    """A dataclass field with its help text, its choices (a tuple) and its check (value → ok)."""
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices, "check": check, "must": must})


def _finite_nonneg(v) -> bool:
    return math.isfinite(v) and v >= 0


def _finite_pos(v) -> bool:
    return math.isfinite(v) and v > 0


def check_fields(obj) -> None:
    """Check (and coerce int → float) every field of a frozen options dataclass built with :func:`option`."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        want = f.type if isinstance(f.type, type) else {"int": int, "float": float, "bool": bool, "str": str}[f.type]
        if want is float and isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            object.__setattr__(obj, f.name, float(v))
            v = float(v)
        if not isinstance(v, want) or (want is int and isinstance(v, bool)):
            raise VoldistError(f"{f.name} must be {want.__name__}, got {v!r}")
        choices, check = f.metadata["choices"], f.metadata["check"]
        if choices is not None and v not in choices:
            raise VoldistError(f"{f.name} must be one of {list(choices)}, got {v!r}")
        if check is not None and not check(v):
            raise VoldistError(f"{f.name} must be {f.metadata['must']}, got {v!r}")


@dataclasses.dataclass(frozen=True)
class OptimizeOptions:
    """Options of :func:`~voldist_jax.optimize_map` (all validated on construction).

    >>> OptimizeOptions(lam=2.0).lam
    2.0
    >>> OptimizeOptions(lam=-1.0)
    Traceback (most recent call last):
    ...
    voldist_jax._errors.VoldistError: lam must be finite and >= 0, got -1.0
    """

    energy: str = option("K+lambda*C_smooth", "energy name (Eq. 28 with smooth maxima by default)", ENERGY_NAMES)
    lam: float = option(1.0, "λ of Eq. 28 (weight of C)", check=_finite_nonneg, must="finite and >= 0")
    delta: float = option(
        1e-2, "smoothing δ of the smooth max (within δ/2 of max)", check=_finite_pos, must="finite and > 0"
    )
    solver: str = option(
        "lbfgs",
        "optimistix minimiser, jaxopt's L-BFGS, or newton: projected Newton with per-element PSD Hessians "
        "and a sparse Cholesky solve (boundary fixed or free)",
        SOLVERS,
    )
    linear_solver: str = option(
        "auto",
        "newton's sparse solver: pardiso (MKL; x86_64), cholmod (cholespy), scipy (SuperLU), or auto (the first "
        "of these that is installed)",
        LINEAR_SOLVERS,
    )
    newton_hessian: str = option(
        "full",
        "newton's matrix: full (the PSD-projected Hessian of every term; the Eq. 15 vertex terms couple "
        "2-ring neighbours) or tet (the per-tet term's, once per term of the level: a 1-ring proxy with "
        "about 4x fewer blocks, cheaper steps, linear convergence)",
        NEWTON_HESSIANS,
    )
    max_steps: int = option(500, "step budget", check=lambda v: v >= 0, must=">= 0")
    rtol: float = option(
        1e-7, "relative tolerance of the solver's stopping test", check=_finite_pos, must="finite and > 0"
    )
    atol: float = option(
        1e-9, "absolute tolerance of the solver's stopping test", check=_finite_pos, must="finite and > 0"
    )
    level: str = option(
        "both",
        "vertex: Eq. 15 Jacobians (the paper's Eq. 28); tet: per tet, volume-weighted; "
        "both: their sum, the tet term a barrier that keeps single tets from flattening",
        LEVELS,
    )
    boundary: str = option(
        "fixed",
        "fixed: boundary vertices stay bitwise where the start put them; sphere: "
        "projected onto the start's sphere, unfolded there, sliding on it; free: every vertex moves",
        BOUNDARIES,
    )
    split_boundary_tets: bool = option(
        False,
        "give tets whose 4 vertices are on the boundary an interior vertex "
        "(split their interior edges) so that they, and the vertices they pin, can "
        "change",
    )
    untangle_steps: int = option(
        20,
        "outer rounds of the global Garanzha untangling (0: none, only the local LP moves and patches)",
        check=lambda v: v >= 0,
        must=">= 0",
    )
    untangle_patch_rings: int = option(
        24,
        "largest patch of the local untangling, in vertex rings around what is inverted (patches of 2, 6, 12, "
        "24 rings up to it)",
        check=lambda v: v >= 1,
        must=">= 1",
    )
    untangle_eps0: float = option(
        3e-3,
        "largest first ε of the volume untangling (it starts at Garanzha's rule 0.2·|min det| if that is smaller; "
        "keep it below θ/2 = 0.0039 unless the start is badly tangled: above, a collapsed tet costs less than a "
        "healthy one)",
        check=_finite_pos,
        must="finite and > 0",
    )
    sigma_method: str = option("jacobi", "3×3 singular-value kernel: jacobi (pure JAX) or lapack", SIGMA_METHODS)
    report_every: int = option(10, "record a history row every N steps", check=lambda v: v >= 1, must=">= 1")

    def __post_init__(self):
        check_fields(self)

    @classmethod
    def from_kwargs(cls, base: OptimizeOptions | None = None, **kwargs) -> OptimizeOptions:
        """``base`` with ``kwargs`` replaced; an unknown name is an error naming the valid ones."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise VoldistError(f"unknown optimizer option(s) {unknown}; valid: {names}")
        return dataclasses.replace(base or cls(), **kwargs)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def report(default=None, *, json: bool = True):
    """A result field; ``json=False`` keeps it out of :meth:`OptimizeResult.as_dict`."""
    return dataclasses.field(default=default, metadata={"json": json})


@dataclasses.dataclass
class OptimizeResult:
    """What :func:`~voldist_jax.optimize_map` returns. :meth:`as_dict` gives every JSON-able field."""

    mesh: TetMesh = report(json=False)  # the source mesh (with split tets, if any were split)
    points: np.ndarray = report(json=False)  # optimized image points
    init: np.ndarray = report(json=False)  # the start map on ``mesh``
    options: OptimizeOptions = report(json=False)
    energy_before: float = report()
    energy_after: float = report()
    steps: int = report()
    accepted_steps: int = report()
    seconds: float = report()
    solver: str = report()
    converged: bool = report()
    n_inverted_after: int = report()
    n_inverted_start: int = report()
    untangled: bool = report()
    untangle_iterations: int = report()
    n_split: int = report()  # interior vertices added by split_boundary_tets (refine_all_boundary_tets)
    all_boundary_tets: int = report()
    sphere_repair: Any = report()  # a SphereRepair (boundary='sphere'), else None
    n_pinned_vertices: int = report()  # vertices whose Eq. 15 Jacobian no allowed move changes (pinned_vertices)
    K_max_pinned: float = report()  # their largest K (a floor for max K; nan if there are none)
    history: list = report(json=False)
    message: str = report()
    rest: RestGeometry | None = report(json=False)  # ``mesh``'s rest geometry (float64) the optimizer used

    def as_dict(self) -> dict:
        """The JSON-able fields (``sphere_repair`` as its counts), plus ``options``."""
        out = {}
        for f in dataclasses.fields(self):
            if f.metadata.get("json", True):
                v = getattr(self, f.name)
                out[f.name] = v.as_dict() if hasattr(v, "as_dict") else v
        out["options"] = self.options.as_dict()
        return out
