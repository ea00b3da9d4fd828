"""Solver loops: an optimistix minimiser with the flip-avoiding search, or jaxopt's L-BFGS.

The loops step one iteration at a time (to record a history and report progress). The step,
init and terminate functions are module-level and ``eqx.filter_jit``-ed with the solver (whose
search holds the mesh as arrays), the objective (static) and its ``args`` as inputs, so they
compile once per energy, level and mesh size.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from equinox.internal import ω

from .._errors import VoldistError
from ._linesearch import FlipAvoidingBacktracking
from ._options import SOLVERS


def make_solver(name: str, search: FlipAvoidingBacktracking, rtol: float = 1e-7, atol: float = 1e-9):
    """An optimistix minimiser by name, with the flip-avoiding ``search`` swapped in."""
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
        raise VoldistError(f"unknown solver {name!r}; choose one of {list(SOLVERS)}")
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


def run_optimistix(solver_name, fn, args, x, search, max_steps, rtol, atol, record):
    """Minimize ``fn(x, args)`` from ``x``; ``record(step, accepted, x, force)`` after each step.

    Returns (x, steps, accepted steps, converged).
    """
    solver = make_solver(solver_name, search, rtol=rtol, atol=atol)
    state = _init(solver, fn, x, args)
    converged = False
    i = 0
    for i in range(1, max_steps + 1):
        x, state = _step(solver, fn, x, args, state)
        done, result = _terminate(solver, fn, x, args, state)
        record(i, int(getattr(state, "num_accepted_steps", i)), x, False)
        if bool(done):
            converged = result == optx.RESULTS.successful
            break
    accepted = int(getattr(state, "num_accepted_steps", i))
    record(i, accepted, x, True)
    return x, i, accepted, bool(converged)


def run_jaxopt(value, x, search: FlipAvoidingBacktracking, max_steps, tol, record):
    """jaxopt.LBFGS backend: its own zoom line search on the +inf-guarded energy ``value(x)``; a step
    that crosses a flip is cut back to 0.8× the first flip and the solver restarted from there."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import jaxopt

    solver = jaxopt.LBFGS(fun=value, maxiter=max_steps, tol=tol)
    state = solver.init_state(x)
    update = jax.jit(solver.update)
    ms = eqx.filter_jit(lambda x, dx: search.max_step(x, dx))
    value_j = value
    i, converged = 0, False
    for i in range(1, max_steps + 1):
        x_new, state_new = update(x, state)
        dx = (x_new**ω - x**ω).ω
        t = float(ms(x, dx))
        if t <= 1.0 or not np.isfinite(float(value_j(x_new))):
            x = (x**ω + (0.8 * min(t, 1.0)) * dx**ω).ω
            state = solver.init_state(x)
        else:
            x, state = x_new, state_new
        record(i, i, x, False)
        if float(state.error) <= tol:
            converged = True
            break
    record(i, i, x, True)
    return x, i, i, converged


def recorder(value, monitor, report_every: int, log, history: list):
    """``record(step, accepted, x, force)``: append a history row every ``report_every`` steps and log it."""
    t0 = time.perf_counter()

    def record(i, acc, x, force=False):
        if not (force or i % report_every == 0) or (force and history and history[-1]["step"] == i):
            return
        row = {"step": i, "accepted": acc, "energy": float(value(x)), **monitor(x), "seconds": time.perf_counter() - t0}
        history.append(row)
        log(
            f"step {i:5d}  energy {row['energy']:.6g}  K̄ {row['K_mean']:.4f}  max K {row['K_max']:.4g}  "
            f"inverted {row['n_inverted']}"
        )

    return record
