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

#: The choices of :attr:`OptimizeOptions.solver`: the optimistix minimisers, projected Newton, jaxopt's L-BFGS.
SOLVERS = ("lbfgs", "newton", "bfgs", "nonlinear_cg", "gradient_descent", "jaxopt_lbfgs")
#: The choices of :attr:`OptimizeOptions.level`: Eq. 15 vertex Jacobians, tet Jacobians, or both terms.
LEVELS = ("vertex", "tet", "both")
#: The choices of :attr:`OptimizeOptions.boundary`.
BOUNDARIES = ("fixed", "sphere", "free")
#: The choices of :attr:`OptimizeOptions.linear_solver` (Newton's sparse solve).
LINEAR_SOLVERS = ("auto", "pardiso", "cholmod", "scipy")
#: The choices of :attr:`OptimizeOptions.newton_hessian`.
NEWTON_HESSIANS = ("full", "tet")
#: The choices of :attr:`OptimizeOptions.target`: the mean of the energy, or the max of K (p-norm stages).
TARGETS = ("mean", "max")


def option(default, help: str, choices=None, check: Callable[[Any], bool] | None = None, must: str = ""):
    """A dataclass field with its help text, its choices (a tuple) and its check (value → ok).

    **Arguments:**

    - `default`: the field's default value.
    - `help`: the help text (the CLI flag's and the config key's).
    - `choices`: the allowed values, a tuple; None: any value of the field's type.
    - `check`: `value -> bool`, True where the value is allowed; None: no check.
    - `must`: what `check` requires, in words, for the error message (`"finite and > 0"`).

    **Returns:** a `dataclasses.field` whose metadata holds `help`, `choices`, `check` and `must`, read by
    :func:`check_fields`.
    """
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices, "check": check, "must": must})


def _finite_nonneg(v) -> bool:
    return math.isfinite(v) and v >= 0


def _finite_pos(v) -> bool:
    return math.isfinite(v) and v > 0


def check_fields(obj) -> None:
    """Check (and coerce int → float) every field of a frozen options dataclass built with :func:`option`.

    **Arguments:**

    - `obj`: the dataclass instance (:class:`OptimizeOptions`, :class:`~voldist_jax.ParametrizeOptions`);
      an `int` given for a `float` field is replaced by its float in place.

    **Returns:** None. **Raises:** :class:`~voldist_jax.VoldistError` naming the first field of the wrong
    type, outside its choices, or failing its check.
    """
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

    **Fields:** each field's help text (its metadata, shown by ``voldist optimize --help``) is its
    documentation; the groups are the energy (`energy`, `lam`, `delta`, `level`, `sigma_method`), the solver
    (`solver`, `linear_solver`, `newton_hessian`, `max_steps`, `rtol`, `atol`), what moves (`boundary`,
    `split_boundary_tets`), the untangling (`untangle_steps`, `untangle_patch_rings`, `untangle_eps0`) and
    the record (`report_every`). Every field is a Python `str`, `int`, `float` or `bool`.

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
        "newton",
        "newton: projected Newton with per-element PSD Hessians and a sparse Cholesky solve (boundary fixed, "
        "sphere or free); an optimistix minimiser (lbfgs: no linear solves, can end lower on mild maps given "
        "many steps); or jaxopt's L-BFGS",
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
    pad_buckets: bool = option(
        True,
        "pad the arrays of every compiled program up to a ladder of sizes (ratio 1.25), the padding of zero "
        "weight, so meshes of one size bucket share compiled programs (held, free or sliding boundary; results "
        "equal to round-off)",
    )
    target: str = option(
        "mean",
        "mean: minimize the energy (a cell average; max K of that map is the estimate of Eq. 18); max: then lower "
        "the largest dilatations, minimizing the cell average of ((K_δ + λ C_δ)/s)^p over the Eq. 15 vertices for "
        "p = 2, 4, ... up to max_p (its p-th root is a p-norm, whose limit is the max of Eq. 11; at level both the "
        "tets keep the mean energy, a barrier), and keep the map of lowest max K",
        TARGETS,
    )
    max_p: int = option(32, "target max: the last p of the p-norm stages (p doubles from 2)", check=lambda v: v >= 2,
                        must=">= 2")  # fmt: skip
    max_steps_per_p: int = option(
        40, "target max: the step budget of each p-norm stage", check=lambda v: v >= 1, must=">= 1"
    )
    sigma_method: str = option("jacobi", "3×3 singular-value kernel: jacobi (pure JAX) or lapack", SIGMA_METHODS)
    report_every: int = option(10, "record a history row every N steps", check=lambda v: v >= 1, must=">= 1")

    def __post_init__(self):
        check_fields(self)

    @classmethod
    def from_kwargs(cls, base: OptimizeOptions | None = None, **kwargs) -> OptimizeOptions:
        """``base`` with ``kwargs`` replaced; an unknown name is an error naming the valid ones.

        **Arguments:**

        - `base`: the options to start from; None: the defaults.
        - `**kwargs`: field names and their new values.

        **Returns:** a new :class:`OptimizeOptions` (validated). **Raises:** :class:`~voldist_jax.VoldistError`.

        >>> OptimizeOptions.from_kwargs(OptimizeOptions(lam=2.0), max_steps=5).lam
        2.0
        """
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise VoldistError(f"unknown optimizer option(s) {unknown}; valid: {names}")
        return dataclasses.replace(base or cls(), **kwargs)

    def as_dict(self) -> dict:
        """Every field by name (the ``options`` object of the JSON report)."""
        return dataclasses.asdict(self)


def report(default=None, *, json: bool = True):
    """A result field; ``json=False`` keeps it out of :meth:`OptimizeResult.as_dict`."""
    return dataclasses.field(default=default, metadata={"json": json})


@dataclasses.dataclass
class OptimizeResult:
    """What :func:`~voldist_jax.optimize_map` returns. :meth:`as_dict` gives every JSON-able field.

    **Fields:**

    - `mesh`: the source :class:`~voldist_jax.TetMesh` (with split tets, if any were split), `n'` vertices.
    - `points`: the optimized image points, shape `(n', 3)`, float64.
    - `init`: the start map on `mesh`, shape `(n', 3)`, float64.
    - `options`: the :class:`OptimizeOptions` of the run.
    - `energy_before`, `energy_after`: the energy of the start map (`inf` if it inverts tets) and of the result.
    - `steps`, `accepted_steps`: solver iterations, and those whose step was taken.
    - `seconds`: the wall time of the whole call.
    - `solver`: the solver's name; `converged`: whether its stopping test held (else the budget ran out).
    - `n_inverted_start`, `n_inverted_after`: tets inverted (det ≤ 0 or flat by the measure's rule) in the
      start map and in the result.
    - `untangled`: every tet positive after untangling; `untangle_iterations`: the global Garanzha rounds.
    - `n_split`: interior vertices added by `split_boundary_tets`
      (:func:`~voldist_jax.geometry.refine_all_boundary_tets`); `all_boundary_tets`: tets of the source with
      all four vertices on the boundary.
    - `sphere_repair`: a :class:`~voldist_jax.optim.untangle.SphereRepair` (`boundary='sphere'`), else None.
    - `n_pinned_vertices`: vertices whose Eq. 15 Jacobian no allowed move changes (`pinned_vertices`);
      `K_max_pinned`: their largest K (a floor for max K; nan if there are none).
    - `history`: one dict per recorded step (`step`, `accepted`, `energy`, `K_mean`, `K_max`, `C_mean`,
      `n_inverted`, `seconds`).
    - `message`: the outcome in words.
    - `rest`: `mesh`'s :class:`~voldist_jax.core.RestGeometry` (float64) the optimizer used.
    - `target_max`: with `target='max'`, `{"mean_optimal": {K_mean, K_max, C_mean, energy}, "stages": [{p, steps,
      converged, K_mean, K_max, C_mean}, ...], "kept": p or "mean"}`: the mean-optimal map's figures, each
      p-norm stage's, and which map the result is (the lowest max K); None with `target='mean'`.
    """

    mesh: TetMesh = report(json=False)
    points: np.ndarray = report(json=False)
    init: np.ndarray = report(json=False)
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
    n_split: int = report()
    all_boundary_tets: int = report()
    sphere_repair: Any = report()
    n_pinned_vertices: int = report()
    K_max_pinned: float = report()
    history: list = report(json=False)
    message: str = report()
    rest: RestGeometry | None = report(json=False)
    target_max: dict | None = report()

    def as_dict(self) -> dict:
        """The JSON-able fields (``sphere_repair`` as its counts), plus ``options``."""
        out = {}
        for f in dataclasses.fields(self):
            if f.metadata.get("json", True):
                v = getattr(self, f.name)
                out[f.name] = v.as_dict() if hasattr(v, "as_dict") else v
        out["options"] = self.options.as_dict()
        return out
