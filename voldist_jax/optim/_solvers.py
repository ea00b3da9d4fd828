"""Solvers behind one interface, in the shape of optimistix's minimisers: ``init``, ``step``, ``terminate``.

A :class:`Problem` is what every solver needs of the objective: its value and gradient over the
optimization variables ``x`` (a dict of ``(n, 3)`` arrays) and the flip-free step bound along a
direction. A :class:`Solver` turns a problem and a start into steps; :func:`minimise` is the one loop
that drives any of them, records a history and reports progress. The backends:

- :class:`OptimistixSolver`: an optimistix minimiser (L-BFGS, BFGS, nonlinear CG, gradient descent)
  with :class:`~._linesearch.FlipAvoidingBacktracking` swapped in as its search;
- :class:`JaxoptLBFGS`: jaxopt's L-BFGS with its own zoom search, cut back before a flip;
- :class:`voldist_jax.optim.newton.ProjectedNewton`: projected Newton with sparse solves.

The optimistix pieces are module-level ``eqx.filter_jit`` functions taking the solver (whose search
holds the mesh as arrays), the objective (static) and its ``args`` as inputs, so they compile once per
energy, level and mesh size.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from typing import Any, Protocol

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from equinox.internal import ω

from .._errors import VoldistError
from ._linesearch import FlipAvoidingBacktracking
from ._objective import objective_value


@dataclasses.dataclass(frozen=True)
class Problem:
    """The objective as the solvers see it.

    **Arguments:**

    - `value_and_grad`: `x -> (E, dE/dx)`, with `E` a scalar and the gradient shaped like `x`.
    - `max_step`: `(x, dx) -> t`, the first step length along `dx` at which a tet flips (`inf` if none).
    - `fn`, `args`: the objective in optimistix's `fn(x, args) -> (E, aux)` form, for the solvers that
      trace it themselves (optimistix, jaxopt); None for the others.
    - `search`: the flip-avoiding line search the optimistix solvers use.
    """

    value_and_grad: Callable[[Any], tuple[Any, Any]]
    max_step: Callable[[Any, Any], Any]
    fn: Any = None
    args: Any = None
    search: FlipAvoidingBacktracking | None = None


class Solver(Protocol):
    """What :func:`minimise` needs of a solver (optimistix's ``AbstractMinimiser`` contract, on the host).

    Every method takes the :class:`Problem` and the variables `x` (a dict of `(n, 3)` float64 arrays);
    the state is the solver's own (any pytree or tuple).
    """

    def init(self, problem: Problem, x) -> Any:
        """The solver's state at the start ``x``."""
        ...

    def step(self, problem: Problem, x, state) -> tuple[Any, Any]:
        """One iteration: the new ``(x, state)``."""
        ...

    def terminate(self, problem: Problem, x, state) -> tuple[bool, bool]:
        """``(done, converged)`` after a step."""
        ...

    def accepted(self, state) -> int:
        """How many steps were accepted so far."""
        ...


def minimise(solver: Solver, problem: Problem, x, max_steps: int, record) -> tuple[Any, int, int, bool]:
    """Run ``solver`` on ``problem`` from ``x`` for at most ``max_steps`` iterations.

    **Arguments:**

    - `solver`: any :class:`Solver`.
    - `problem`: the :class:`Problem`.
    - `x`: the start (a dict of `(n, 3)` arrays).
    - `max_steps`: the step budget.
    - `record`: `record(step, accepted, x, force)`, called after each step and once at the end
      (see :func:`recorder`).

    **Returns:** `(x, steps, accepted steps, converged)`.
    """
    state = solver.init(problem, x)
    i, converged = 0, False
    for i in range(1, max_steps + 1):
        x, state = solver.step(problem, x, state)
        done, converged = solver.terminate(problem, x, state)
        record(i, solver.accepted(state), x, False)
        if done:
            break
    record(i, solver.accepted(state), x, True)
    return x, i, solver.accepted(state), bool(converged)


# ---------------------------------------------------------------------------------------------- optimistix
#: The solver names that :func:`make_solver` builds from optimistix.
OPTIMISTIX = ("lbfgs", "bfgs", "nonlinear_cg", "gradient_descent")


def make_solver(name: str, search: FlipAvoidingBacktracking, rtol: float = 1e-7, atol: float = 1e-9):
    """An optimistix minimiser by name, with the flip-avoiding ``search`` swapped in.

    **Arguments:** `name` (one of :data:`OPTIMISTIX`), `search`, and the tolerances `rtol`, `atol`.

    **Returns:** the `optimistix.AbstractMinimiser`.
    """
    s: Any
    if name == "lbfgs":
        s = optx.LBFGS(rtol=rtol, atol=atol)
    elif name == "bfgs":
        s = optx.BFGS(rtol=rtol, atol=atol)
    elif name == "nonlinear_cg":
        return optx.NonlinearCG(rtol=rtol, atol=atol, search=search)
    elif name == "gradient_descent":
        s = optx.GradientDescent(learning_rate=1.0, rtol=rtol, atol=atol)
    else:
        raise VoldistError(f"unknown optimistix solver {name!r}; choose one of {list(OPTIMISTIX)}")
    return eqx.tree_at(lambda m: m.search, s, search)


@eqx.filter_jit
def _init(solver, fn, x, args):
    return solver.init(fn, x, args, {}, jax.ShapeDtypeStruct((), jnp.float64), None, frozenset())


@eqx.filter_jit
def _step(solver, fn, x, args, state):
    x, state, _ = solver.step(fn, x, args, {}, state, frozenset())
    return x, state


@eqx.filter_jit
def _terminate(solver, fn, x, args, state):
    return solver.terminate(fn, x, args, {}, state, frozenset())


@dataclasses.dataclass(frozen=True)
class OptimistixSolver:
    """An optimistix minimiser (by name) stepped one iteration at a time with the problem's search.

    **Arguments:** `name` (one of :data:`OPTIMISTIX`), `rtol`, `atol` (optimistix's stopping test).
    """

    name: str = "lbfgs"
    rtol: float = 1e-7
    atol: float = 1e-9

    def init(self, problem: Problem, x):
        """(optimistix solver, its state, steps so far)."""
        assert problem.search is not None and problem.fn is not None
        solver = make_solver(self.name, problem.search, rtol=self.rtol, atol=self.atol)
        return solver, _init(solver, problem.fn, x, problem.args), 0

    def step(self, problem: Problem, x, state):
        """One optimistix step."""
        solver, inner, i = state
        x, inner = _step(solver, problem.fn, x, problem.args, inner)
        return x, (solver, inner, i + 1)

    def terminate(self, problem: Problem, x, state):
        """optimistix's own test; converged only on ``RESULTS.successful``."""
        solver, inner, _ = state
        done, result = _terminate(solver, problem.fn, x, problem.args, inner)
        return bool(done), bool(done) and result == optx.RESULTS.successful

    def accepted(self, state) -> int:
        """optimistix's accepted-step count where the state keeps one, else the steps taken."""
        _, inner, i = state
        return int(getattr(inner, "num_accepted_steps", i))


# ---------------------------------------------------------------------------------------------- jaxopt
@dataclasses.dataclass(frozen=True)
class JaxoptLBFGS:
    """jaxopt's L-BFGS with its own zoom line search on the +inf-guarded energy; a step that crosses a
    flip is cut back to 0.8× the first flip and the solver restarted from there.

    **Arguments:** `max_steps` (jaxopt's `maxiter`) and `tol` (its gradient-norm tolerance).
    """

    max_steps: int = 300
    tol: float = 1e-7

    def init(self, problem: Problem, x):
        """(jaxopt solver, its compiled update, the step bound, its state, steps so far)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            import jaxopt

        solver = jaxopt.LBFGS(fun=self._value(problem), maxiter=self.max_steps, tol=self.tol)
        return solver, jax.jit(solver.update), solver.init_state(x), 0

    @staticmethod
    def _value(problem: Problem):
        return lambda xx: objective_value(problem.fn, xx, problem.args)

    def step(self, problem: Problem, x, state):
        """One jaxopt update, cut back before the first flip (and a restart) when it crosses one."""
        solver, update, inner, i = state
        x_new, inner_new = update(x, inner)
        dx = (x_new**ω - x**ω).ω
        t = float(problem.max_step(x, dx))
        if t <= 1.0 or not np.isfinite(float(self._value(problem)(x_new))):
            x = (x**ω + (0.8 * min(t, 1.0)) * dx**ω).ω
            return x, (solver, update, solver.init_state(x), i + 1)
        return x_new, (solver, update, inner_new, i + 1)

    def terminate(self, problem: Problem, x, state):
        """jaxopt's error (the gradient norm) at or below ``tol``."""
        done = float(state[2].error) <= self.tol
        return done, done

    def accepted(self, state) -> int:
        """Every step counts as accepted (a cut step is a step)."""
        return int(state[3])


class ProgressBar(Protocol):
    """What a ``progress`` argument may offer besides being called with each line: a bar per solver stage.

    :func:`voldist_jax.optim.optimize_map` calls ``begin(name, total)`` when a solver starts (``total``: the
    step budget), ``advance(step, row)`` after every step (``row``: the recorded measures, or None between
    records) and ``end()`` when it stops. The CLI draws these with rich; a plain callable gets lines only.
    """

    def begin(self, name: str, total: int) -> None:
        """A solver stage starts."""
        ...

    def advance(self, step: int, row: dict | None) -> None:
        """A step was taken."""
        ...

    def end(self) -> None:
        """The stage stopped."""
        ...


def progress_bar(progress) -> ProgressBar | None:
    """``progress`` itself if it offers :class:`ProgressBar`'s methods, else None."""
    return progress if all(callable(getattr(progress, m, None)) for m in ("begin", "advance", "end")) else None


def recorder(value, monitor, report_every: int, log, history: list, bar: ProgressBar | None = None):
    """``record(step, accepted, x, force)``: append a history row every ``report_every`` steps and log it.

    **Arguments:**

    - `value`: `x -> E` for the record.
    - `monitor`: `x -> dict` of the monitored measures (`K_mean`, `K_max`, `C_mean`, `n_inverted`).
    - `report_every`: the row and log interval in steps.
    - `log`: a callable receiving each progress line.
    - `history`: the list the rows are appended to.
    - `bar`: a :class:`ProgressBar` advanced at every step, or None.

    **Returns:** the `record` callable.
    """
    t0 = time.perf_counter()

    def record(i, acc, x, force=False):
        if not (force or i % report_every == 0) or (force and history and history[-1]["step"] == i):
            if bar is not None and not force:
                bar.advance(i, None)
            return
        row = {"step": i, "accepted": acc, "energy": float(value(x)), **monitor(x), "seconds": time.perf_counter() - t0}
        history.append(row)
        if bar is not None:
            bar.advance(i, row)
        log(
            f"step {i:5d}  energy {row['energy']:.6g}  K̄ {row['K_mean']:.4f}  max K {row['K_max']:.4g}  "
            f"inverted {row['n_inverted']}"
        )

    return record
