"""The Newton systems' sparse solves: PARDISO's single-precision factorization refined in double precision,
its fallback, and OpenBLAS's thread limit during Newton runs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg.norm)

from voldist_jax.internal import linsolve as ls


def _pardiso_or_skip():
    pytest.importorskip("pypardiso", reason="pypardiso (MKL PARDISO) is not installed: pip install .[pardiso]")


def _laplacian_upper(n: int, shift: float, seed: int = 0) -> tuple[sp.csr_matrix, np.ndarray]:
    """The upper triangle of a 2-D grid Laplacian (n × n, Neumann) + shift·I with random positive edge
    weights: SPD, condition number about 8 / shift."""
    rng = np.random.default_rng(seed)
    idx = np.arange(n * n).reshape(n, n)
    edges = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1)])  # fmt: skip
    w = rng.uniform(0.5, 1.5, len(edges))
    m = n * n
    lap = sp.coo_matrix((np.concatenate([-w, -w]), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                        shape=(m, m)).tocsr()  # fmt: skip
    a = lap - sp.diags(np.asarray(lap.sum(axis=1)).ravel()) + shift * sp.identity(m)
    up = sp.triu(a).tocsr()
    up.sort_indices()
    return up, rng.standard_normal(m)


def _full(up):
    return up + sp.triu(up, 1).T


def test_single_precision_factorization_is_refined_to_double_precision_accuracy():
    _pardiso_or_skip()
    up, b = _laplacian_upper(60, 1e-2)
    single, double = ls._Pardiso(single=True), ls._Pardiso(single=False)
    try:
        for scale in (1.0, 1.0, 1e-40):  # twice: the symbolic factorization is kept; 1e-40: below float32's range
            x = single.solve(up, scale * b, 7)
            assert np.linalg.norm(scale * b - _full(up) @ x) <= ls.REFINE_TOL * np.linalg.norm(scale * b)
        assert single.handles[True].iparm[27] == 1  # MKL's single-precision switch, with its defaults filled in
        assert single.handles[True].iparm[0] == 1
        assert False not in single.handles  # no fallback was needed: the double-precision handle never opened
        want = double.solve(up, b, 7)
        assert np.linalg.norm(x / 1e-40 - want) <= 1e-6 * np.linalg.norm(want)
    finally:
        single.forget()
        double.forget()


def test_too_ill_conditioned_for_single_precision_falls_back_to_double():
    """Condition number ~1e11: float32's factorization cannot be refined to 1e-8, so the float64 one solves
    (backward stable: the residual is small relative to ‖A‖ ‖x‖, not to ‖b‖)."""
    _pardiso_or_skip()
    up, b = _laplacian_upper(40, 1e-10, seed=1)
    p = ls._Pardiso(single=True)
    x = p.solve(up, b, 8)
    assert p.patterns[False] is not None  # the double-precision factorization was used
    p.forget()
    a = _full(up)
    assert np.linalg.norm(b - a @ x) <= 1e-12 * sp.linalg.norm(a) * np.linalg.norm(x)


def test_a_new_pattern_is_analysed_afresh_on_both_handles():
    _pardiso_or_skip()
    p = ls._Pardiso(single=True)
    for n, token in ((30, 1), (25, 2), (30, 1)):
        up, b = _laplacian_upper(n, 1e-2, seed=n)
        x = p.solve(up, b, token)
        assert np.linalg.norm(b - _full(up) @ x) <= ls.REFINE_TOL * np.linalg.norm(b)
        assert p.patterns[True] == (token, up.shape[0], up.nnz)
    p.forget()
    assert p.patterns == {False: None, True: None}


def test_openblas_runs_on_one_thread_inside_newton_runs_and_is_restored():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    if not threadpoolctl.ThreadpoolController().select(internal_api="openblas").lib_controllers:
        pytest.skip("no OpenBLAS loaded (numpy and scipy use another BLAS here)")

    def openblas_threads():
        return [
            c.num_threads for c in threadpoolctl.ThreadpoolController().select(internal_api="openblas").lib_controllers
        ]

    with threadpoolctl.ThreadpoolController().select(internal_api="openblas").limit(limits=2):  # even on 1 core
        before = openblas_threads()
        assert before == [2] * len(before)
        with ls.openblas_one_thread():
            assert openblas_threads() == [1] * len(before)
        assert openblas_threads() == before
