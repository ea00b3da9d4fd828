"""Layer 3, optimization: the minimizer framework. Options (:class:`OptimizeOptions`), the map's
parametrization by its movable vertices and the objective ``fn(y, args)`` (:mod:`._objective`), the
flip-avoiding line search, the solvers behind one interface, and the driver :func:`optimize_map`.

The projected-Newton backend is :mod:`voldist_jax.optim.newton`; untangling is
:mod:`voldist_jax.optim.untangle`. Imports only from :mod:`voldist_jax.core` and
:mod:`voldist_jax.geometry`. Never prints.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from ._driver import optimize_map as optimize_map
    from ._driver import untangle_map as untangle_map
    from ._linesearch import FlipAvoidingBacktracking as FlipAvoidingBacktracking
    from ._linesearch import det_cubic as det_cubic
    from ._linesearch import max_feasible_step as max_feasible_step
    from ._linesearch import smallest_positive_root as smallest_positive_root
    from ._objective import MapParam as MapParam
    from ._objective import Objective as Objective
    from ._objective import ObjectiveArgs as ObjectiveArgs
    from ._objective import make_args as make_args
    from ._objective import mean_scale as mean_scale
    from ._objective import objective_value as objective_value
    from ._objective import points_energy as points_energy
    from ._options import BOUNDARIES as BOUNDARIES
    from ._options import LEVELS as LEVELS
    from ._options import LINEAR_SOLVERS as LINEAR_SOLVERS
    from ._options import NEWTON_HESSIANS as NEWTON_HESSIANS
    from ._options import SOLVERS as SOLVERS
    from ._options import TARGETS as TARGETS
    from ._options import OptimizeOptions as OptimizeOptions
    from ._options import OptimizeResult as OptimizeResult
    from ._options import check_fields as check_fields
    from ._options import option as option
    from ._solvers import OPTIMISTIX as OPTIMISTIX
    from ._solvers import JaxoptLBFGS as JaxoptLBFGS
    from ._solvers import OptimistixSolver as OptimistixSolver
    from ._solvers import Problem as Problem
    from ._solvers import ProgressBar as ProgressBar
    from ._solvers import Solver as Solver
    from ._solvers import make_solver as make_solver
    from ._solvers import minimise as minimise
    from ._solvers import progress_bar as progress_bar
    from ._solvers import recorder as recorder

__getattr__, __dir__ = lazy_exports(__name__, __file__, submodules=("newton", "untangle"))
del TYPE_CHECKING, lazy_exports
