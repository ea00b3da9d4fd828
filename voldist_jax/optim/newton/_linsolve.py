"""Sparse solves of the Newton systems: MKL PARDISO (``pypardiso``), CHOLMOD (``cholespy``) or SciPy's SuperLU.

:func:`solve_spd` solves (H + μ diag(H)) x = rhs for a symmetric PSD block matrix of a
:class:`~._newton.NewtonSystem`, with more damping if a factorization fails. PARDISO keeps its
ordering and symbolic factorization for as long as the sparsity pattern stays the same.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import glob
import os
import sys
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..._errors import VoldistError

#: Relative residual ‖b − A x‖ / ‖b‖ that a single-precision factorization's refined solution must reach.
REFINE_TOL = 1e-8
#: Refinement steps in double precision at most before the double-precision factorization solves instead.
REFINE_STEPS = 3
_FAILED = ()  # a handle's pattern while its analysis has not succeeded


class _Pardiso:
    """MKL PARDISO (through ``pypardiso``) for SPD matrices of one sparsity pattern: the ordering and
    symbolic factorization (phase 11) once, then numeric factorization and solve per matrix.

    ``single``: factor in single precision (MKL's ``iparm[27] = 1``) and refine the solution in double
    precision (x += A⁻¹(b − A x) with the float64 matrix) until ‖b − A x‖ ≤ ``REFINE_TOL`` ‖b‖, at most
    ``REFINE_STEPS`` times; if it fails there, or the factorization fails, the double-precision
    factorization solves. In float32 the factor takes half the memory and each SIMD instruction twice the
    numbers, so it factors faster, and the refinement restores double precision: on spot's sliding Newton
    system (18,918 unknowns, 4.26 M nonzeros in the factor) one step reached a relative residual of
    10⁻⁸–10⁻¹⁰.
    """

    def __init__(self, single: bool = True):
        # reproducible factorizations: MKL_CBWR is set on the package's import (voldist_jax/__init__.py)
        if "PYPARDISO_MKL_RT" not in os.environ:  # else pypardiso searches all of sys.prefix for MKL
            found = sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")), key=len)
            if found:
                os.environ["PYPARDISO_MKL_RT"] = found[0]
        import pypardiso

        self.error = pypardiso.pardiso_wrapper.PyPardisoError
        self.single = single
        self.handles: dict[bool, Any] = {}
        self.patterns: dict[bool, tuple | None] = {False: None, True: None}
        self._handle(single)  # finding MKL now: a missing library is an ImportError/OSError here

    def _handle(self, single: bool):
        if single not in self.handles:
            import pypardiso

            ps = pypardiso.PyPardisoSolver(mtype=2)
            if single:
                # pypardiso leaves iparm at 0, where MKL ignores every entry; fill MKL's defaults first
                init = ps.libmkl.pardisoinit
                init.restype = None
                init(
                    ctypes.c_void_p(ps.pt.ctypes.data),
                    ctypes.byref(ctypes.c_int32(2)),
                    ctypes.c_void_p(ps.iparm.ctypes.data),
                )
                ps.iparm[27] = 1  # single precision: a, b and x are float32
                # no refinement inside MKL (in float32 it cannot pass float32's accuracy): _solve_refined
                # refines in float64, so MKL's default 2 steps would be two more solves that gain nothing
                ps.iparm[7] = 0
            self.handles[single] = ps
        return self.handles[single]

    def forget(self) -> None:
        """Release every factorization (phase -1): the next matrix is analysed afresh."""
        for single, ps in self.handles.items():
            if self.patterns[single] is not None:
                ps.free_memory(everything=True)
                self.patterns[single] = None

    def _factor_solve(self, single: bool, up: sp.csr_matrix, b: np.ndarray, pattern: int) -> np.ndarray:
        ps = self._handle(single)
        key = (pattern, up.shape[0], up.nnz)
        if key != self.patterns[single]:
            if self.patterns[single] is not None:
                # MKL: a new structure needs phase -1 (release everything) before its phase 11; analysing a
                # matrix of another size on a handle that still holds the old factorization corrupts memory
                ps.free_memory(everything=True)
            self.patterns[single] = _FAILED  # until the analysis succeeds: a failed one is released first too
            ps.set_phase(11)
            ps._call_pardiso(up, b)
            self.patterns[single] = key
        ps.set_phase(23)
        return ps._call_pardiso(up, b)

    def solve(self, up: sp.csr_matrix, rhs: np.ndarray, pattern: int) -> np.ndarray:
        """Solve with the upper triangle ``up``; ``pattern`` names its sparsity pattern (a system's token)."""
        ps = self._handle(self.single)
        ps._check_A(up)
        b = ps._check_b(up, rhs)
        if self.single:
            x = self._solve_refined(up, b, pattern)
            if x is not None:
                return x
        return self._factor_solve(False, up, b, pattern)

    def _solve_refined(self, up: sp.csr_matrix, b: np.ndarray, pattern: int) -> np.ndarray | None:
        """The single-precision factorization's solution refined in double precision, or None.

        Every float32 right-hand side is scaled to unit norm (no underflow of tiny residuals)."""
        norm_b = float(np.linalg.norm(b))
        if b.ndim != 1 or not (0.0 < norm_b < np.inf):
            return None
        up32 = sp.csr_matrix((up.data.astype(np.float32), up.indices, up.indptr), shape=up.shape)
        d = up.diagonal()
        ps = self._handle(True)
        try:
            x = norm_b * self._factor_solve(True, up32, (b / norm_b).astype(np.float32), pattern).astype(np.float64)
            for step in range(REFINE_STEPS + 1):
                r = b - (up @ x + up.T @ x - d * x)
                norm_r = float(np.linalg.norm(r))
                if norm_r <= REFINE_TOL * norm_b:
                    return x
                if not np.isfinite(norm_r) or step == REFINE_STEPS:
                    return None
                ps.set_phase(33)
                x = x + norm_r * ps._call_pardiso(up32, (r / norm_r).astype(np.float32)).astype(np.float64)
        except self.error:
            return None
        return None


@contextlib.contextmanager
def openblas_one_thread():
    """numpy's and scipy's OpenBLAS on one thread inside the block (``threadpoolctl``; MKL keeps its threads).

    After each call OpenBLAS's idle threads spin for a while, and on few cores they take the cores from
    the PARDISO factorization that follows (and from XLA's programs), which then runs slower.

    **Returns:** a context manager (no value).
    """
    from threadpoolctl import ThreadpoolController

    with ThreadpoolController().select(internal_api="openblas").limit(limits=1):
        yield


@functools.cache
def _pardiso() -> _Pardiso:
    return _Pardiso()  # finding MKL and creating the handle: once per process


def _pardiso_error() -> type[Exception]:
    try:
        return _pardiso().error
    except (ImportError, OSError):
        return RuntimeError


def _forget_pattern() -> None:
    """After a failed factorization: analyse the next matrix afresh (phase -1, then 11)."""
    try:
        p = _pardiso()
    except (ImportError, OSError):
        return
    p.forget()


def linear_solver_name(choice: str = "auto") -> str:
    """The sparse solver for ``choice``: ``auto`` is MKL PARDISO (``pypardiso``) if it loads, else CHOLMOD
    (``cholespy``) if it imports, else SciPy's SuperLU (the fallback where neither has a wheel, e.g.
    linux-aarch64). Asking for ``pardiso`` or ``cholmod`` without it is an error that says how to install it.

    **Arguments:**

    - `choice`: one of ``auto``, ``pardiso``, ``cholmod``, ``scipy``.

    **Returns:** the solver that will run: ``pardiso``, ``cholmod`` or ``scipy``.
    """
    if choice == "scipy":
        return "scipy"
    if choice != "cholmod":
        try:
            _pardiso()
            return "pardiso"
        except (ImportError, OSError) as e:  # not installed, or MKL's library not found
            if choice == "pardiso":
                raise VoldistError(
                    f"linear_solver 'pardiso' needs pypardiso and MKL ({type(e).__name__}: {e}); they install "
                    "with voldist_jax on x86_64 (pip install pypardiso)"
                ) from None
    try:
        import cholespy  # noqa: F401
    except ImportError as e:
        if choice == "cholmod":
            raise VoldistError(f"linear_solver 'cholmod' needs cholespy ({e}): pip install cholespy") from None
        return "scipy"
    return "cholmod"


def solve_spd(system, blocks, rhs: np.ndarray, mu: float = 1e-10, backend: str = "auto") -> np.ndarray:
    """Solve (H + μ diag(H)) x = rhs for the symmetric PSD H of ``blocks`` (more damping if a factorization fails).

    ``blocks``: (n_blocks, 3, 3), or a :class:`~._sliding.FramedBlocks` (then μ scales the diagonal in its frames).

    ``system`` is the :class:`~._newton.NewtonSystem` the blocks belong to (not imported here: no cycle).

    MKL PARDISO where ``pypardiso`` is installed (``pip install voldist_jax[pardiso]``: it keeps the
    ordering and symbolic factorization across steps, factors in single precision and runs threaded), else
    CHOLMOD through ``cholespy``, which analyses every matrix afresh.

    **Arguments:**

    - `system`: the :class:`~._newton.NewtonSystem` (`n_free` unknown vertices).
    - `blocks`: shape `(n_blocks, 3, 3)`, float64, or a :class:`~._sliding.FramedBlocks`.
    - `rhs`: shape `(3 n_free,)`, float64.
    - `mu`: the first damping μ (multiplied by 100, at least to 10⁻⁸, after each failure).
    - `backend`: one of :data:`~voldist_jax.optim.LINEAR_SOLVERS`.

    **Returns:** x, shape `(3 n_free,)`, float64 (in the global frame); after six failures, the diagonal
    step `rhs / diag(H)`.
    """
    backend = linear_solver_name(backend)
    framed = hasattr(blocks, "frames")  # a _sliding.FramedBlocks: solve in its frames
    radial = blocks.frames.shape[0] if framed else 0
    if framed:
        rhs, back, blocks = blocks.to_local(rhs), blocks.to_global, blocks.blocks
    else:
        back = np.asarray
    for _ in range(6):
        try:
            if backend == "pardiso":
                x = _pardiso().solve(system.upper(blocks, mu, radial), rhs, system.token_for(radial))
            else:
                h = system.matrix(blocks)
                x = (_cholmod if backend == "cholmod" else _superlu)(h + sp.diags(mu * h.diagonal()), rhs)
            if np.all(np.isfinite(x)):
                return back(x)
        except (ValueError, RuntimeError, _pardiso_error()):
            _forget_pattern()
        mu = max(100.0 * mu, 1e-8)
    diag = np.asarray(blocks)[system.diag_blocks][:, [0, 1, 2], [0, 1, 2]].reshape(-1)
    return back(rhs / np.maximum(diag, 1e-300))  # a diagonal step: still a descent direction


def _superlu(a, rhs: np.ndarray) -> np.ndarray:
    """SciPy's SuperLU with a symmetric ordering: the solver of last resort (no CHOLMOD, no PARDISO)."""
    from scipy.sparse.linalg import splu

    return splu(sp.csc_matrix(a), permc_spec="MMD_AT_PLUS_A").solve(np.asarray(rhs, dtype=np.float64))


def _cholmod(a, rhs: np.ndarray) -> np.ndarray:
    from cholespy import CholeskySolverD, MatrixType

    a = sp.csr_matrix(a)
    a.sort_indices()
    s = CholeskySolverD(a.shape[0], a.indptr.astype(np.int32), a.indices.astype(np.int32), a.data, MatrixType.CSR)
    b = np.array(rhs, dtype=np.float64, order="C")  # a writable copy (nanobind rejects read-only arrays)
    x = np.zeros_like(b)
    s.solve(b, x)
    return x
