"""Projected Newton: per-element Hessians from the analytic eigensystem, clamped to PSD, one sparse solve a step.

Every energy of :mod:`voldist_jax.core._energies` is E = Σ_e c_e f(J_e / s), with J_e linear in the
image points: J_e = Σ_a y_a ⊗ G_e[a] (a tet: its 4 corners and barycentric gradients, Eq. 14; a
vertex: its ring's vertices and the ring-averaged gradients, Eq. 15). f is isotropic: a function
g(σ) of the singular values (with det = σ1σ2σ3 > 0 on an inversion-free map). Its Hessian in J has
a closed eigensystem (Teran, Sifakis, Irving & Fedkiw 2005; Smith, de Goes & Kim 2019,
*Analytic eigensystems for isotropic distortion energies*). With J = U diag(σ) Vᵀ:

- three scaling modes U diag(p_k) Vᵀ, with (λ_k, p_k) the eigenpairs of ∇²g(σ) (3×3);
- for each pair i < j a twist U (e_i e_jᵀ − e_j e_iᵀ) Vᵀ/√2 with λ = (g_i + g_j)/(σ_i + σ_j) and
  a flip U (e_i e_jᵀ + e_j e_iᵀ) Vᵀ/√2 with λ = (g_i − g_j)/(σ_i − σ_j) (→ g_ii − g_ij at a tie).

Clamping each λ at 0 gives the PSD projection of the 9×9 Hessian exactly (TinyAD and Smith et al.
project per element the same way); the element's Hessian in y is then Σ_k λ_k⁺ w_k w_kᵀ with
w_k = vec(G_e Q_kᵀ) / s. They are summed into a block-sparse matrix over the movable vertices
whose pattern is fixed per mesh (:class:`NewtonSystem`).

Each step solves (H + μ D) d = −∇E by a sparse Cholesky factorization (:func:`solve_spd`),
and takes libigl's flip-avoiding line search along d: start at min(1, 0.8 t_flip), where t_flip is
the first step at which a tet's det reaches 0 (:func:`~._linesearch.max_feasible_step`), and halve
until the Armijo condition holds. It stops when the relative energy decrease of a step is below
``rtol`` (or the Newton decrement below ``atol``).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from ...core import RestGeometry, get_energy, signed_det_3x3, svd_parts
from .._solvers import Problem, minimise
from ._linsolve import openblas_one_thread, solve_spd

_PAIRS = ((0, 1), (0, 2), (1, 2))
#: σ_i and σ_j count as tied where |σ_i − σ_j| ≤ TIE · σ1: the flip mode's eigenvalue is then the limit
#: g_ii − g_ij (here and in :mod:`._blocks`).
TIE = 1e-7
_TOKENS = itertools.count()


@jax.jit
def _along(x, dx, t):
    """x + t·dx over the variables' dict (one compiled program, not one eager op per entry)."""
    return {k: x[k] + t * dx[k] for k in x}


def _modes(sigma, u, v, grad, hess):
    """The 9 eigenpairs (λ (9,), Q (9, 3, 3)) of ∂²f/∂J² at J = U diag(σ) Vᵀ (module docstring)."""
    lam_s, p = jnp.linalg.eigh(hess)
    q = [u @ jnp.diag(p[:, k]) @ v.T for k in range(3)]
    lam = [lam_s[k] for k in range(3)]
    r2 = 1.0 / jnp.sqrt(2.0)
    for i, j in _PAIRS:
        e = jnp.zeros((3, 3), sigma.dtype)
        eij, eji = e.at[i, j].set(r2), e.at[j, i].set(r2)
        q.append(u @ (eij - eji) @ v.T)
        lam.append((grad[i] + grad[j]) / (sigma[i] + sigma[j]))
        gap = sigma[i] - sigma[j]
        tie = jnp.abs(gap) <= TIE * sigma[0]
        ratio = (grad[i] - grad[j]) / jnp.where(tie, 1.0, gap)
        q.append(u @ (eij + eji) @ v.T)
        lam.append(jnp.where(tie, 0.5 * (hess[i, i] + hess[j, j]) - hess[i, j], ratio))
    return jnp.stack(lam), jnp.stack(q)


def _sigma_fn(energy: str, params):
    raw = get_energy(energy).raw  # type: ignore[attr-defined]  # the unguarded formula (det > 0 here)
    return lambda s: raw(s, s[0] * s[1] * s[2], params)


def projected_hessian_j(energy: str, j, params, project: bool = True):
    """∂²f/∂J² (9×9, row-major vec(J)) of one element's energy at ``j`` (det > 0), PSD-projected by default.

    **Arguments:**

    - `energy`: a name from :data:`voldist_jax.ENERGIES`.
    - `j`: one Jacobian, shape `(3, 3)`, float, det > 0.
    - `params`: the energy's :class:`~voldist_jax.core.EnergyParams`.
    - `project`: clamp the eigenvalues at 0 (the PSD projection); False: the exact Hessian.

    **Returns:** shape `(9, 9)`, `j`'s dtype, symmetric.

    >>> import jax.numpy as jnp
    >>> from voldist_jax.core._energies import EnergyParams
    >>> h = projected_hessian_j("arap", jnp.eye(3), EnergyParams())   # Σ(σ−1)²: 2 on stretch, 0 on rotation
    >>> sorted(abs(round(float(x), 6)) for x in jnp.linalg.eigvalsh(h))
    [0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    """
    sigma, u, v = svd_parts(j)
    g = _sigma_fn(energy, params)
    lam, q = _modes(sigma, u, v, jax.grad(g)(sigma), jax.hessian(g)(sigma))
    if project:
        lam = jnp.maximum(lam, 0.0)
    qv = q.reshape(9, 9)
    return qv.T @ (lam[:, None] * qv)


class ElementGroup(eqx.Module):
    """Elements with m vertices each: J_e = Σ_a y[verts[e, a]] ⊗ grads[e, a]; energy weight ``coef``.

    ``block[e, a, b]`` is the index of the (verts[e, a], verts[e, b]) 3×3 block in the system
    (or the dump index ``n_blocks`` where either vertex is held or padding).

    **Fields:**

    - `verts`: shape `(E, m)`, int; padding points at the dummy vertex `n`.
    - `grads`: shape `(E, m, 3)`, float64.
    - `coef`: shape `(E,)`, float64.
    - `block`: shape `(E, m, m)`, int32.
    """

    verts: jax.Array
    grads: jax.Array
    coef: jax.Array
    block: jax.Array


class Elements(NamedTuple):
    """Elements of m vertices in NumPy: J_e = Σ_a y[verts[e, a]] ⊗ grads[e, a], weight ``coef``; ``ids``:
    the tet or vertex each element is.

    **Fields:** `verts` `(E, m)` int (padding: the dummy vertex `n`), `grads` `(E, m, 3)` float64, `coef`
    `(E,)` float64, `ids` `(E,)` int.
    """

    verts: np.ndarray
    grads: np.ndarray
    coef: np.ndarray
    ids: np.ndarray


def tet_group(rest: RestGeometry, coef) -> Elements:
    """The per-tet energy's elements: the tets and their Eq. 14 gradients.

    **Arguments:** `rest`, the mesh's :class:`~voldist_jax.core.RestGeometry` (`t` tets); `coef`, the
    per-tet weights, shape `(t,)`, float.

    **Returns:** :class:`Elements` with `m = 4`, `E = t`.
    """
    t = np.asarray(rest.tets)
    return Elements(t, np.asarray(rest.grads, np.float64), np.asarray(coef, np.float64), np.arange(t.shape[0]))


def vertex_groups(rest: RestGeometry, coef, weights: str = "volume", bucket: int = 8) -> list[Elements]:
    """The Eq. 15 vertex energy's elements, one group per ring size (padded to a multiple of ``bucket``):
    J_v = Σ_{t∋v} w(t, v) J_t = Σ_u y_u ⊗ g_vu, the rings of :func:`~voldist_jax.core.build_rings`.

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry` (`n` vertices).
    - `coef`: the per-vertex weights, shape `(n,)`, float.
    - `weights`: the ring weights w(t, v), ``"volume"`` or ``"uniform"``.
    - `bucket`: ring sizes are padded to a multiple of this (fewer groups, fewer compiled sizes).

    **Returns:** a list of :class:`Elements`, one per padded ring size; together every vertex once.
    """
    from ...core import build_rings

    w = np.asarray(rest.w_volume if weights == "volume" else rest.w_uniform, np.float64)
    n = rest.n_vertices
    verts, grads, order = build_rings(np.asarray(rest.tets), np.asarray(rest.grads, np.float64), w, n, pad=bucket)
    ids = np.argsort(order)  # the vertex of each row of the concatenated groups
    coef = np.asarray(coef, np.float64)
    out, start = [], 0
    for vb, gb in zip(verts, grads):
        rows = ids[start : start + vb.shape[0]]
        start += vb.shape[0]
        out.append(Elements(vb, gb, coef[rows], rows))
    return out


class NewtonSystem:
    """The block-sparse pattern (3×3 blocks over the movable vertices) of a set of element groups.

    **Arguments:**

    - `n_vertices`: the mesh's vertex count `n`.
    - `free`: the unknown vertices in order, shape `(n_free,)`, int (with a sliding boundary: the
      movable ones, then the boundary ones).
    - `groups`: the :class:`Elements` of the energy (:func:`tet_group`, :func:`vertex_groups`).

    **Attributes:** `n_free`; `n_blocks`, the 3×3 blocks of the pattern; `block_rows`, `block_cols`
    `(n_blocks,)` int, their unknowns, sorted by row; `diag_blocks`, the ids of the diagonal blocks;
    `groups`, the :class:`ElementGroup` s (elements sorted by their first unknown); `token`, the name of
    the pattern for the solver's symbolic factorization.
    """

    def __init__(self, n_vertices: int, free: np.ndarray, groups):
        self.token = next(_TOKENS)  # names this sparsity pattern for the solver's symbolic factorization
        self.n = n_vertices
        dof = np.full(n_vertices + 1, -1, np.int64)
        dof[free] = np.arange(free.size)
        self.n_free = free.size
        rows, cols = [], []
        for verts, *_ in groups:
            d = dof[verts]
            r = np.repeat(d, d.shape[1], axis=1).reshape(-1)
            c = np.tile(d, (1, d.shape[1])).reshape(-1)
            ok = (r >= 0) & (c >= 0)
            rows.append(r[ok])
            cols.append(c[ok])
        key = np.unique(np.concatenate(rows) * self.n_free + np.concatenate(cols))
        self._dof, self._key = dof, key
        self.block_rows, self.block_cols = key // self.n_free, key % self.n_free
        self.n_blocks = key.size
        self.indptr = np.searchsorted(self.block_rows, np.arange(self.n_free + 1)).astype(np.int32)
        self.indices = self.block_cols.astype(np.int32)
        self.diag_blocks = np.flatnonzero(self.block_rows == self.block_cols)
        self.groups = []
        for verts, grads, coef, _ in groups:
            # elements in the order of their first unknown: the block sums of blocks_of_groups then write
            # to nearby blocks, which stay in cache (a mesher's tet order scatters them)
            d = dof[verts]
            order = np.argsort(np.min(np.where(d >= 0, d, free.size), axis=1), kind="stable")
            verts, grads, coef = verts[order], np.asarray(grads)[order], np.asarray(coef)[order]
            blk = self.block_ids(verts)
            self.groups.append(
                ElementGroup(  # placed from NumPy: jnp.asarray would compile a program per shape
                    jax.device_put(np.asarray(verts)),
                    jax.device_put(np.asarray(grads)),
                    jax.device_put(np.asarray(coef)),
                    jax.device_put(blk.astype(np.int32)),
                )
            )

        # the upper triangle in CSR (what PARDISO reads), as a gather from the flattened blocks
        up = sp.triu(self._bsr(np.arange(1, 9 * self.n_blocks + 1, dtype=np.float64).reshape(-1, 3, 3)), format="csr")
        up.sort_indices()
        self._up_gather = up.data.astype(np.int64) - 1
        self._up_indptr, self._up_indices = up.indptr, up.indices
        up_rows = np.repeat(np.arange(up.shape[0]), np.diff(up.indptr))
        self._up_diag = np.flatnonzero(up_rows == up.indices)
        self._patterns: dict[int, tuple] = {}

    def block_ids(self, verts) -> np.ndarray:
        """The block of each vertex pair of elements: ``out[e, a, b]`` is the index of the
        (verts[e, a], verts[e, b]) 3×3 block, or the dump index ``n_blocks`` where either vertex is held.

        **Arguments:** `verts`, shape `(E, m)`, int: elements of the groups the system was built from (any
        order; padding points at the dummy vertex `n`).

        **Returns:** shape `(E, m, m)`, int64.
        """
        d = self._dof[np.asarray(verts)]
        e, m = d.shape
        r, c = np.repeat(d, m, axis=1).reshape(-1), np.tile(d, (1, m)).reshape(-1)
        ok = (r >= 0) & (c >= 0)
        blk = np.full(r.shape, self.n_blocks, np.int64)
        blk[ok] = np.searchsorted(self._key, r[ok] * self.n_free + c[ok])
        return blk.reshape(e, m, m)

    def _bsr(self, blocks):
        return sp.bsr_matrix((blocks, self.indices, self.indptr), shape=(3 * self.n_free,) * 2)

    def matrix(self, blocks: np.ndarray) -> sp.csr_matrix:
        """The (3 n_free)² CSR matrix of the (n_blocks, 3, 3) block values."""
        return self._bsr(blocks).tocsr()

    def upper(self, blocks: np.ndarray, mu: float = 0.0, radial: int = 0) -> sp.csr_matrix:
        """The upper triangle of (H + μ diag(H)) in CSR with sorted indices, its pattern fixed per system.

        ``radial``: the last ``radial`` unknown vertices' blocks are in local frames whose third unknown
        couples to nothing (:class:`~._sliding.FramedBlocks`): their off-diagonal entries are left out of the pattern.
        """
        gather, indices, indptr, diag, _ = self._pattern(radial)
        data = np.asarray(blocks, np.float64).reshape(-1)[gather]
        data[diag] *= 1.0 + mu
        n = 3 * self.n_free
        return sp.csr_matrix((data, indices, indptr), shape=(n, n))

    def token_for(self, radial: int = 0) -> int:
        """The name of :meth:`upper`'s pattern with ``radial`` decoupled unknowns (for PARDISO's analysis)."""
        return self._pattern(radial)[4]

    def _pattern(self, radial: int):
        if radial not in self._patterns:
            n = 3 * self.n_free
            rows = np.repeat(np.arange(n), np.diff(self._up_indptr))
            cols = self._up_indices
            rad = np.zeros(n, bool)
            rad[3 * (self.n_free - radial) + 2 :: 3] = radial > 0
            keep = ~((rad[rows] | rad[cols]) & (rows != cols))
            indptr = np.concatenate([[0], np.cumsum(np.bincount(rows[keep], minlength=n))]).astype(
                self._up_indptr.dtype
            )
            token = self.token if radial == 0 else next(_TOKENS)
            diag = np.flatnonzero(rows[keep] == cols[keep])
            self._patterns[radial] = (self._up_gather[keep], cols[keep], indptr, diag, token)
        return self._patterns[radial]


def hessian_blocks(energy: str, groups: list, y, scale, params, n_blocks: int):
    """The (n_blocks, 3, 3) PSD-projected Hessian blocks (NumPy) of Σ_groups Σ_e coef_e f(J_e(y)/s).

    Two steps: :func:`element_parts` (one compiled program over the Jacobians of every group at once:
    the 3×3 SVD and the energy's σ-derivatives, shared by every system with the same element count),
    then :func:`~._blocks.blocks_of_groups` (the eigensystem and the sum into the blocks, numba).

    **Arguments:**

    - `energy`: a name from :data:`voldist_jax.ENERGIES`.
    - `groups`: the :class:`NewtonSystem`'s :class:`ElementGroup` s.
    - `y`: image points, shape `(n, 3)`, float64.
    - `scale`: the map's mean scale s.
    - `params`: the energy's :class:`~voldist_jax.core.EnergyParams`.
    - `n_blocks`: the system's block count.

    **Returns:** shape `(n_blocks, 3, 3)`, float64 (NumPy), each block of a PSD sum.
    """
    # here, not at the top: importing numba and loading its cached loop is slow, and only Newton needs it
    # (voldist --help and the L-BFGS runs load no numba)
    from ._blocks import blocks_of_groups

    js, coef = group_jacobians(groups, y, scale)
    return blocks_of_groups(element_parts(energy, js, coef, params), groups, n_blocks, float(scale), TIE)


@eqx.filter_jit
def group_jacobians(groups: list, y, scale):
    """J_e(y)/s of every element of every group, concatenated (E, 3, 3), and their weights (E,).

    **Arguments:** `groups`, the :class:`ElementGroup` s; `y`, image points `(n, 3)`, float64; `scale`, s.

    **Returns:** `(js, coef)`: shape `(E, 3, 3)` and `(E,)`, float64.
    """
    yp = jnp.concatenate([y, jnp.zeros((1, 3), y.dtype)]) / scale
    js = [jnp.einsum("eai,eaj->eij", yp[g.verts], g.grads) for g in groups]
    return jnp.concatenate(js), jnp.concatenate([g.coef for g in groups])


@eqx.filter_jit
def element_parts(energy: str, js, coef, params):
    """(σ, U, V, ∂g/∂σ, ∂²g/∂σ², coef) of each element (E, ...), coef 0 where det J_e ≤ 0 (or coef ≤ 0).

    **Arguments:** `energy` (a name from :data:`voldist_jax.ENERGIES`, static), `js` `(E, 3, 3)` and `coef`
    `(E,)` from :func:`group_jacobians`, `params` (:class:`~voldist_jax.core.EnergyParams`).

    **Returns:** σ `(E, 3)`, U `(E, 3, 3)`, V `(E, 3, 3)`, ∂g/∂σ `(E, 3)`, ∂²g/∂σ² `(E, 3, 3)`, coef `(E,)`;
    float64.
    """
    ok = (signed_det_3x3(js) > 0) & (coef > 0)
    sigma, u, v = svd_parts(jnp.where(ok[:, None, None], js, jnp.eye(3, dtype=js.dtype)))
    g = _sigma_fn(energy, params)
    return sigma, u, v, jax.vmap(jax.grad(g))(sigma), jax.vmap(jax.hessian(g))(sigma), jnp.where(ok, coef, 0.0)


def _flat(x: dict) -> np.ndarray:
    """The variables (``movable`` rows, then ``boundary`` rows if present) as one vector."""
    return np.concatenate([np.asarray(x[k], np.float64).reshape(-1) for k in ("movable", "boundary") if k in x])


def _unflat(d: np.ndarray, like: dict) -> dict:
    out, i = {}, 0
    for k in ("movable", "boundary"):
        if k in like:
            m = like[k].shape[0]
            out[k] = jnp.asarray(d[3 * i : 3 * (i + m)].reshape(m, 3))
            i += m
    return out


@dataclasses.dataclass(frozen=True)
class ProjectedNewton:
    """Projected Newton (a :class:`~voldist_jax.optim.Solver`): solve with the PSD-projected Hessian's blocks,
    bound the step before the first flip, then backtrack (Armijo) on the energy.

    **Arguments:**

    - `system`: the :class:`NewtonSystem` (the unknowns and the sparse pattern of their 3×3 blocks).
    - `hess`: `x -> (n_blocks, 3, 3)` PSD blocks at `x`.
    - `rtol`, `atol`: stop when the decrease is at most `rtol·max(|E|, floor)` or half the Newton decrement
      at most `atol` (0: that test off).
    - `backend`: the sparse solver (see :func:`solve_spd`).
    - `floor`: the least energy scale of the `rtol` test (0: purely relative; the patch untangling's
      Garanzha rounds use 1, the energy at the identity).
    - `mu`: the damping μ of the first solve, (H + μ diag(H)) (see :func:`solve_spd`).

    The variables are `{"movable": (n_free, 3)}`, and `{"boundary": (n_bnd, 3)}` when the boundary slides:
    the system's unknowns in that order.
    """

    system: NewtonSystem
    hess: Callable[[Any], np.ndarray]
    rtol: float = 1e-7
    atol: float = 1e-9
    backend: str = "auto"
    floor: float = 0.0
    mu: float = 1e-10

    def init(self, problem, x):
        """(energy, gradient, accepted steps, whether the last step was taken, converged)."""
        e, g = problem.value_and_grad(x)
        return float(e), g, 0, True, False

    def step(self, problem, x, state):
        """One Newton step (a descent direction, bounded before a flip, then halved until Armijo holds)."""
        e, g, accepted, _, _ = state
        gv = _flat(g)
        h = self.hess(x)
        d = -solve_spd(self.system, h, gv, self.mu, backend=self.backend)
        slope = float(gv @ d)
        if not slope < 0:  # not a descent direction (numerically singular): more damping
            d = -solve_spd(self.system, h, gv, 1e-4, backend=self.backend)
            slope = float(gv @ d)
            if not slope < 0:
                d, slope = -gv, -float(gv @ gv)
        dx = _unflat(d, x)
        t = min(1.0, 0.8 * float(problem.max_step(x, dx)))
        while t > 1e-12:
            xn = _along(x, dx, t)
            en, gn = problem.value_and_grad(xn)
            en = float(en)
            if np.isfinite(en) and en <= e + 1e-4 * t * slope:
                converged = e - en <= self.rtol * max(abs(en), self.floor) or -0.5 * slope <= self.atol
                return xn, (en, gn, accepted + 1, True, converged)
            t *= 0.5
        return x, (e, g, accepted, False, False)

    def terminate(self, problem, x, state):
        """Done when no step could be taken or the stopping test holds."""
        _, _, _, ok, converged = state
        return (not ok) or converged, converged

    def accepted(self, state) -> int:
        """The steps taken."""
        return int(state[2])


def run_newton(
    system: NewtonSystem, value_and_grad, hess, search_max, x, max_steps, rtol, atol, record, backend="auto"
):
    """:func:`~voldist_jax.optim.minimise` with :class:`ProjectedNewton`, numpy's BLAS on one thread.

    **Arguments:** the :class:`ProjectedNewton` fields (`system`, `hess`, `rtol`, `atol`, `backend`), the
    :class:`~voldist_jax.optim.Problem` callables `value_and_grad` and `search_max` (its `max_step`), the
    start `x`, `max_steps` and `record` (see :func:`~voldist_jax.optim.minimise`).

    **Returns:** `(x, steps, accepted, converged)`.
    """
    solver = ProjectedNewton(system, hess, rtol, atol, backend)
    with openblas_one_thread():
        return minimise(solver, Problem(value_and_grad, search_max), x, max_steps, record)


def newton_parts(rest: RestGeometry, param, energy: str, level: str, args, free: np.ndarray, hessian: str = "full"):
    """The element groups of ``level`` and the pieces :func:`run_newton` needs for ``optimize_map``.

    ``free``: the vertices whose positions are unknowns (with a sliding boundary: the movable ones,
    then the boundary ones). ``hessian='tet'``: the matrix is the per-tet term's Hessian, times the
    number of terms of ``level`` (a vertex Jacobian is a ring average of tet Jacobians, so the
    vertex term's curvature is close to the tet term's), on the 1-ring pattern of the tets.
    On spot (29,113 tets, boundary sliding) it has 82,998 blocks against 362,748: each step is cheaper
    and the same energy is reached sooner, though the full Hessian's steps go further each (a lower
    energy after as many steps) (measured: docs/benchmarks.md, bench_parametrize ``--newton-hessian``).

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry` (`n` vertices).
    - `param`: the run's :class:`~voldist_jax.optim.MapParam` (not read: the pattern depends on `free`).
    - `energy`: the energy's name (not read either); `level`: ``"vertex"``, ``"tet"`` or ``"both"``.
    - `args`: the :class:`~voldist_jax.optim.ObjectiveArgs`; its `keep_t`, `keep_v` zero the weights of
      what is left out.
    - `free`: the unknown vertices, shape `(n_free,)`, int.
    - `hessian`: ``"full"`` or ``"tet"`` (:data:`~voldist_jax.optim.NEWTON_HESSIANS`).

    **Returns:** `(system, seconds)`: the :class:`NewtonSystem` and the seconds its pattern took to build.
    """
    keep_t = None if args.keep_t is None else np.asarray(args.keep_t)
    keep_v = None if args.keep_v is None else np.asarray(args.keep_v)
    groups = []
    proxy = hessian == "tet"
    if level in ("tet", "both") or proxy:
        w = np.asarray(rest.volumes, np.float64) * (1.0 if keep_t is None else keep_t)
        terms = 2.0 if (proxy and level == "both") else 1.0
        groups.append(tet_group(rest, terms * w / w.sum()))
    if level in ("vertex", "both") and not proxy:
        w = np.asarray(rest.cell_volumes, np.float64) * (1.0 if keep_v is None else keep_v)
        groups += vertex_groups(rest, w / w.sum())
    t0 = time.perf_counter()
    system = NewtonSystem(rest.n_vertices, free, groups)
    return system, time.perf_counter() - t0
