"""Sparse solves of the Newton systems: MKL PARDISO (``pypardiso``) or CHOLMOD (``cholespy``).

:func:`solve_spd` solves (H + μ diag(H)) x = rhs for a symmetric PSD block matrix of a
:class:`~._newton.NewtonSystem`, with more damping if a factorization fails. PARDISO keeps its
ordering and symbolic factorization for as long as the sparsity pattern stays the same.
"""

from __future__ import annotations

import functools
import glob
import os
import sys

import numpy as np
import scipy.sparse as sp

from .._errors import VoldistError


class _Pardiso:
    """MKL PARDISO (through ``pypardiso``) for SPD matrices of one sparsity pattern: the ordering and
    symbolic factorization (phase 11) once, then numeric factorization and solve (phase 23) per matrix."""

    def __init__(self):
        # reproducible factorizations: MKL_CBWR is set on the package's import (voldist_jax/__init__.py)
        if "PYPARDISO_MKL_RT" not in os.environ:  # else pypardiso searches sys.prefix recursively (0.5 s)
            found = sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")), key=len)
            if found:
                os.environ["PYPARDISO_MKL_RT"] = found[0]
        import pypardiso

        self.ps = pypardiso.PyPardisoSolver(mtype=2)
        self.pattern: tuple | None = None
        self.error = pypardiso.pardiso_wrapper.PyPardisoError

    def solve(self, up: sp.csr_matrix, rhs: np.ndarray, pattern: int) -> np.ndarray:
        """Solve with the upper triangle ``up``; ``pattern`` names its sparsity pattern (a system's token)."""
        ps = self.ps
        ps._check_A(up)
        b = ps._check_b(up, rhs)
        key = (pattern, up.shape[0], up.nnz)
        if key != self.pattern:
            if self.pattern is not None:
                # MKL: a new structure needs phase -1 (release everything) before its phase 11; analysing a
                # matrix of another size on a handle that still holds the old factorization corrupts memory
                ps.free_memory(everything=True)
            ps.set_phase(11)
            ps._call_pardiso(up, b)
            self.pattern = key
        ps.set_phase(23)
        return ps._call_pardiso(up, b)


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
    if p.pattern is not None:
        p.ps.free_memory(everything=True)
        p.pattern = None


def linear_solver_name(choice: str = "auto") -> str:
    """The sparse solver for ``choice``: ``auto`` is MKL PARDISO (``pypardiso``) if it loads, else CHOLMOD
    (``cholespy``). Asking for ``pardiso`` without it is an error that says how to install it."""
    if choice == "cholmod":
        return "cholmod"
    try:
        _pardiso()
        return "pardiso"
    except (ImportError, OSError) as e:  # not installed, or MKL's library not found
        if choice == "pardiso":
            raise VoldistError(
                f"linear_solver 'pardiso' needs pypardiso and MKL ({type(e).__name__}: {e}); "
                "install them with: pip install 'voldist_jax[pardiso]'"
            ) from None
        return "cholmod"


def solve_spd(system, blocks, rhs: np.ndarray, mu: float = 1e-10, backend: str = "auto") -> np.ndarray:
    """Solve (H + μ diag(H)) x = rhs for the symmetric PSD H of ``blocks`` (more damping if a factorization fails).

    ``blocks``: (n_blocks, 3, 3), or a :class:`~._sliding.FramedBlocks` (then μ scales the diagonal in its frames).

    ``system`` is the :class:`~._newton.NewtonSystem` the blocks belong to (not imported here: no cycle).

    MKL PARDISO where ``pypardiso`` is installed (``pip install voldist_jax[pardiso]``; 15× faster
    than CHOLMOD on a 36k-unknown 3-D Hessian here), else CHOLMOD through ``cholespy``.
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
                x = _cholmod(h + sp.diags(mu * h.diagonal()), rhs)
            if np.all(np.isfinite(x)):
                return back(x)
        except (ValueError, RuntimeError, _pardiso_error()):
            _forget_pattern()
        mu = max(100.0 * mu, 1e-8)
    diag = np.asarray(blocks)[system.diag_blocks][:, [0, 1, 2], [0, 1, 2]].reshape(-1)
    return back(rhs / np.maximum(diag, 1e-300))  # a diagonal step: still a descent direction


def _cholmod(a, rhs: np.ndarray) -> np.ndarray:
    from cholespy import CholeskySolverD, MatrixType

    a = sp.csr_matrix(a)
    a.sort_indices()
    s = CholeskySolverD(a.shape[0], a.indptr.astype(np.int32), a.indices.astype(np.int32), a.data, MatrixType.CSR)
    b = np.array(rhs, dtype=np.float64, order="C")  # a writable copy (nanobind rejects read-only arrays)
    x = np.zeros_like(b)
    s.solve(b, x)
    return x
