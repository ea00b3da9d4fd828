"""Projected Newton: the analytic element Hessians, their assembly, the linear solvers and the solver itself."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import voldist_jax as vj
from voldist_jax._errors import VoldistError
from voldist_jax.core import EnergyParams, get_energy
from voldist_jax.internal import linsolve as ls
from voldist_jax.internal import newton as nw
from voldist_jax.internal import sliding as sl
from voldist_jax.optim import MapParam

jax.config.update("jax_enable_x64", True)

P = EnergyParams(lam=jnp.asarray(1.0), delta=jnp.asarray(1e-2), exp_scale=jnp.asarray(1.0))
SMOOTH = ["symmetric_dirichlet", "arap", "amips", "conformal_amips", "exp_symmetric_dirichlet", "K+lambda*C_smooth"]


def _f_svd(energy):
    """f(J) through LAPACK's SVD (differentiable twice away from repeated σ)."""
    raw = get_energy(energy).raw

    def f(jv):
        s = jnp.linalg.svd(jv.reshape(3, 3), compute_uv=False)
        return raw(s, jnp.linalg.det(jv.reshape(3, 3)), P)

    return f


def _sd_closed(jv):
    """Symmetric Dirichlet without σ: ‖J‖² + ‖J⁻¹‖² (smooth also at repeated σ)."""
    j = jv.reshape(3, 3)
    return jnp.sum(j**2) + jnp.sum(jnp.linalg.inv(j) ** 2)


def _random_j(seed):
    rng = np.random.default_rng(seed)
    q1, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    q2, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    q1 *= np.sign(np.linalg.det(q1))
    q2 *= np.sign(np.linalg.det(q2))
    return jnp.asarray(q1 @ np.diag([1.9, 1.2, 0.6]) @ q2.T)


@pytest.mark.parametrize("energy", SMOOTH)
@pytest.mark.parametrize("seed", [0, 1])
def test_analytic_hessian_equals_autodiff_away_from_ties(energy, seed):
    j = _random_j(seed)
    want = jax.hessian(_f_svd(energy))(j.reshape(-1))
    got = nw.projected_hessian_j(energy, j, P, project=False)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-7 * float(jnp.max(jnp.abs(want))))


@pytest.mark.parametrize("energy", SMOOTH)
def test_projection_clamps_the_eigenvalues_of_the_true_hessian(energy):
    j = _random_j(3)
    h = np.asarray(jax.hessian(_f_svd(energy))(j.reshape(-1)))
    lam, vec = np.linalg.eigh(h)
    want = (vec * np.maximum(lam, 0)) @ vec.T
    got = np.asarray(nw.projected_hessian_j(energy, j, P))
    np.testing.assert_allclose(got, want, atol=1e-7 * np.abs(h).max())
    assert np.linalg.eigvalsh(got).min() > -1e-9 * np.abs(h).max()


TIES = {
    "identity": np.eye(3),
    "diag(2,1,1)": np.diag([2.0, 1.0, 1.0]),
    "rotated diag(1,1,0.5)": None,
}


@pytest.mark.parametrize("case", list(TIES))
def test_symmetric_dirichlet_hessian_at_repeated_singular_values(case):
    j = TIES[case]
    if j is None:
        c, s = np.cos(0.7), np.sin(0.7)
        r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        j = r @ np.diag([1.0, 1.0, 0.5]) @ r.T @ r
    j = jnp.asarray(j)
    want = np.asarray(jax.hessian(_sd_closed)(j.reshape(-1)))
    got = np.asarray(nw.projected_hessian_j("symmetric_dirichlet", j, P, project=False))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, want, atol=1e-6 * np.abs(want).max())


def test_kink_energies_stay_finite_and_psd_at_ties():
    for energy in ("K+lambda*C_smooth", "K_smooth", "C_smooth"):
        for j in (jnp.eye(3), jnp.diag(jnp.array([2.0, 1.0, 1.0]))):
            h = np.asarray(nw.projected_hessian_j(energy, j, P))
            assert np.all(np.isfinite(h)), energy
            assert np.linalg.eigvalsh(h).min() >= -1e-9 * max(1.0, np.abs(h).max()), energy


def _stretch_problem(level):
    """cube_mesh(3) under a stretch (σ > 1 everywhere): ARAP's element Hessians are PSD there, so no clamping."""
    mesh = vj.cube_mesh(3)
    a = np.array([[1.3, 0.1, 0.0], [0.0, 1.2, 0.05], [0.0, 0.0, 1.1]])
    y = mesh.points @ a.T + 0.01 * np.sin(3 * mesh.points)
    rest = vj.rest_geometry(mesh, dtype=jnp.float64)
    free = np.flatnonzero(~mesh.is_boundary_vertex)
    groups = []
    if level in ("tet", "both"):
        w = np.asarray(rest.volumes)
        groups.append(nw.tet_group(rest, w / w.sum()))
    if level in ("vertex", "both"):
        w = np.asarray(rest.cell_volumes)
        groups += nw.vertex_groups(rest, w / w.sum())
    return mesh, rest, y, free, groups


def _energy(rest, y, level, energy="arap"):
    # LAPACK's SVD: differentiable twice (the Jacobi kernel's JVP is first order only)
    e = 0.0
    if level in ("vertex", "both"):
        e = e + vj.vertex_energy(rest, y, energy, P, sigma_method="lapack")
    if level in ("tet", "both"):
        e = e + vj.tet_energy(rest, y, energy, P, sigma_method="lapack")
    return e


@pytest.mark.parametrize("level", ["tet", "vertex", "both"])
def test_assembled_hessian_equals_the_dense_hessian_of_the_energy(level):
    mesh, rest, y, free, groups = _stretch_problem(level)
    system = nw.NewtonSystem(mesh.n_vertices, free, groups)
    blocks = nw.hessian_blocks("arap", system.groups, jnp.asarray(y), 1.0, P, system.n_blocks)
    h = system.matrix(np.asarray(blocks)).toarray()
    yj = jnp.asarray(y)

    def e_free(xf):
        return _energy(rest, yj.at[free].set(xf.reshape(-1, 3)), level)

    want = np.asarray(jax.hessian(e_free)(yj[free].reshape(-1)))
    np.testing.assert_allclose(h, want, atol=1e-9 * np.abs(want).max())
    up = system.upper(np.asarray(blocks)).toarray()
    np.testing.assert_allclose(up, np.triu(want), atol=1e-9 * np.abs(want).max())


@pytest.mark.parametrize(
    ("energy", "a"),
    [
        ("K+lambda*C_smooth", [[2.0, 0.3, 0.0], [0.0, 0.7, 0.1], [0.2, 0.0, 0.4]]),  # indefinite: modes clamped
        ("K+lambda*C_smooth", [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]),  # a tie σ1 = σ2
        ("symmetric_dirichlet", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # a triple tie
        ("arap", [[0.5, 0.2, 0.0], [-0.1, 0.6, 0.0], [0.0, 0.3, 0.9]]),  # σ < 1: arap's flips are negative
        ("amips", [[1.5, -0.4, 0.2], [0.3, 1.1, 0.0], [0.0, 0.1, 0.8]]),
    ],
)
def test_compiled_blocks_equal_the_projected_hessian_of_one_tet(energy, a):
    """The numba loop (:mod:`voldist_jax.optim._blocks`) against :func:`projected_hessian_j` contracted with
    the tet's gradients by hand: block (a, b) = Σ_jl H[i j, k l] G[a, j] G[b, l]."""
    mesh = vj.one_tet()
    rest = vj.rest_geometry(mesh, dtype=jnp.float64)
    r = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))[0]
    r = r * np.sign(np.linalg.det(r))
    y = mesh.points @ (r @ np.asarray(a)).T
    system = nw.NewtonSystem(mesh.n_vertices, np.arange(4), [nw.tet_group(rest, np.array([0.7]))])
    h = system.matrix(np.asarray(nw.hessian_blocks(energy, system.groups, jnp.asarray(y), 1.0, P, system.n_blocks)))
    jt = np.asarray(vj.mapped_jacobians(rest, jnp.asarray(y)))[0]
    hj = 0.7 * np.asarray(nw.projected_hessian_j(energy, jnp.asarray(jt), P)).reshape(3, 3, 3, 3)
    g = np.asarray(rest.grads)[0]
    want = np.einsum("ijkl,aj,bl->aibk", hj, g, g).reshape(12, 12)
    np.testing.assert_allclose(h.toarray(), want, atol=1e-10 * np.abs(want).max())
    assert np.linalg.eigvalsh(want).min() >= -1e-10 * np.abs(want).max()  # PSD


def test_vertex_groups_rebuild_the_eq15_jacobians():
    mesh = vj.cube_mesh(2)
    rest = vj.rest_geometry(mesh, dtype=jnp.float64)
    y = mesh.points + 0.1 * np.sin(2 * mesh.points[:, [1, 2, 0]])
    want = np.asarray(vj.vertex_jacobians(rest, vj.mapped_jacobians(rest, jnp.asarray(y))))
    got = np.full_like(want, np.nan)
    yp = np.vstack([y, np.zeros((1, 3))])  # padding points at the dummy vertex n
    for g in nw.vertex_groups(rest, np.ones(mesh.n_vertices)):
        got[g.ids] = np.einsum("eai,eaj->eij", yp[g.verts], g.grads)
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("backend", ["pardiso", "cholmod"])
def test_linear_solvers_solve_the_newton_system(backend):
    if backend == "pardiso":
        pytest.importorskip("pypardiso", reason="pypardiso (MKL PARDISO) is not installed: pip install .[pardiso]")
    mesh, rest, y, free, groups = _stretch_problem("tet")
    system = nw.NewtonSystem(mesh.n_vertices, free, groups)
    blocks = np.asarray(nw.hessian_blocks("arap", system.groups, jnp.asarray(y), 1.0, P, system.n_blocks))
    h = system.matrix(blocks)
    rhs = np.random.default_rng(0).standard_normal(h.shape[0])
    for _ in range(2):  # twice: PARDISO reuses the symbolic factorization of the same pattern
        x = nw.solve_spd(system, blocks, rhs, mu=0.0, backend=backend)
        assert np.linalg.norm(h @ x - rhs) <= 1e-9 * np.linalg.norm(rhs)


def test_newton_reaches_the_lbfgs_minimum_in_few_steps():
    mesh = vj.cube_mesh(4)
    y0 = vj.cube_ball_map(mesh.points)
    kw = dict(energy="symmetric_dirichlet", level="tet", progress=lambda s: None)
    ref = vj.optimize_map(mesh, y0, solver="lbfgs", max_steps=2000, rtol=1e-12, atol=1e-14, **kw)
    res = vj.optimize_map(mesh, y0, solver="newton", max_steps=50, **kw)
    assert res.converged and res.solver == "newton"
    assert res.steps < 25 < ref.steps
    assert res.n_inverted_after == 0
    assert res.energy_after <= ref.energy_after * (1 + 1e-8)
    np.testing.assert_array_equal(res.points[mesh.boundary_vertices], y0[mesh.boundary_vertices])


def test_newton_lowers_eq28_on_both_levels_without_inverting():
    mesh = vj.cube_mesh(3)
    y0 = vj.cube_ball_map(mesh.points)
    res = vj.optimize_map(mesh, y0, solver="newton", max_steps=15, split_boundary_tets=True, progress=lambda s: None)
    assert res.energy_after < res.energy_before
    assert res.n_inverted_after == 0
    assert res.history[-1]["K_mean"] < res.history[0]["K_mean"]


def test_newton_with_free_boundary_and_anchors():
    mesh = vj.cube_mesh(3)
    y0 = vj.cube_ball_map(mesh.points)
    anchors = np.array([0, mesh.n_vertices - 1])
    res = vj.optimize_map(
        mesh,
        y0,
        solver="newton",
        energy="symmetric_dirichlet",
        level="tet",
        fixed=anchors,
        max_steps=30,
        progress=lambda s: None,
    )
    assert res.n_inverted_after == 0 and res.energy_after < res.energy_before
    np.testing.assert_array_equal(res.points[anchors], y0[anchors])


def test_newton_with_cholmod_matches_the_default_solver():
    mesh = vj.cube_mesh(3)
    y0 = vj.cube_ball_map(mesh.points)
    kw = dict(solver="newton", energy="symmetric_dirichlet", level="tet", max_steps=30, progress=lambda s: None)
    a = vj.optimize_map(mesh, y0, linear_solver="cholmod", **kw)
    b = vj.optimize_map(mesh, y0, **kw)
    assert a.converged and b.converged
    np.testing.assert_allclose(a.energy_after, b.energy_after, rtol=1e-9)


def test_asking_for_pardiso_without_it_says_how_to_install(monkeypatch):
    def missing():
        raise ImportError("No module named 'pypardiso'")

    monkeypatch.setattr(ls, "_pardiso", missing)
    with pytest.raises(VoldistError, match=r"needs pypardiso and MKL.*pip install pypardiso"):
        ls.linear_solver_name("pardiso")
    assert ls.linear_solver_name("auto") == "cholmod"


def test_sphere_tangent_blocks_are_the_gauss_newton_hessian_in_the_sliding_variables():
    mesh, rest, y, free, groups = _stretch_problem("tet")
    bnd = mesh.boundary_vertices
    c, r = np.full(3, 0.5), 0.9
    u0 = (y[bnd] - c) * np.random.default_rng(1).uniform(0.5, 2.0, (bnd.size, 1))  # |u| != r: P scales by r/|u|
    param = MapParam(jnp.asarray(y), jnp.asarray(free), jnp.asarray(bnd), jnp.asarray(c), jnp.asarray(r), True)
    x = {"movable": jnp.asarray(y[free]), "boundary": jnp.asarray(u0)}
    unknowns = np.concatenate([free, bnd])
    system = nw.NewtonSystem(mesh.n_vertices, unknowns, [nw.tet_group(rest, np.asarray(rest.volumes))])
    yx = param(x)
    blocks = np.asarray(nw.hessian_blocks("arap", system.groups, yx, 1.0, P, system.n_blocks))
    framed = sl.sphere_tangent_blocks(system, blocks, u0, r)
    got = system.matrix(framed.global_blocks(system)).toarray()

    # want: Jᵀ H_y J (J = dy/dx over the unknown rows) + α ûûᵀ + μα (I − ûûᵀ) on the boundary diagonal
    hy = system.matrix(blocks).toarray()
    jac = jax.jacfwd(lambda v: param(nw._unflat(v, x))[unknowns].reshape(-1))(jnp.asarray(nw._flat(x)))
    jac = np.asarray(jac)
    want = jac.T @ hy @ jac
    gn_diag = np.array([want[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(unknowns.size)])
    alpha = np.mean(np.abs(np.einsum("kii->ki", gn_diag)))
    uh = u0 / np.linalg.norm(u0, axis=1, keepdims=True)
    for k in range(bnd.size):
        i = 3 * (free.size + k)
        rad = np.outer(uh[k], uh[k])
        want[i : i + 3, i : i + 3] += alpha * rad + sl.TANGENT_DAMPING * alpha * (np.eye(3) - rad)
    np.testing.assert_allclose(got, want, atol=1e-10 * np.abs(want).max())
    assert np.linalg.eigvalsh(got).min() > -1e-10 * np.abs(want).max()
    # in the frames the radial unknowns couple to nothing: exact zeros off their diagonal
    loc = system.matrix(framed.blocks).toarray()
    radial = 3 * (free.size + np.arange(bnd.size)) + 2
    off = loc[radial].copy()
    off[np.arange(bnd.size), radial] = 0.0
    assert not off.any()


@pytest.mark.parametrize("backend", ["pardiso", "cholmod"])
def test_framed_blocks_solve_the_sliding_system_with_the_radial_unknowns_left_out(backend):
    """The frames change the basis, not the system: the solution is the global-frame solve's; PARDISO's
    pattern leaves the radial unknowns' (zero) couplings out."""
    if backend == "pardiso":
        pytest.importorskip("pypardiso", reason="pypardiso (MKL PARDISO) is not installed: pip install .[pardiso]")
    mesh, rest, y, free, groups = _stretch_problem("tet")
    bnd = mesh.boundary_vertices
    u0 = (y[bnd] - 0.5) * np.random.default_rng(2).uniform(0.5, 2.0, (bnd.size, 1))
    unknowns = np.concatenate([free, bnd])
    system = nw.NewtonSystem(mesh.n_vertices, unknowns, [nw.tet_group(rest, np.asarray(rest.volumes))])
    blocks = np.asarray(nw.hessian_blocks("arap", system.groups, jnp.asarray(y), 1.0, P, system.n_blocks))
    framed = sl.sphere_tangent_blocks(system, blocks, u0, 0.9)
    h = system.matrix(framed.global_blocks(system))
    rhs = np.random.default_rng(3).standard_normal(h.shape[0])
    x = nw.solve_spd(system, framed, rhs, mu=0.0, backend=backend)
    assert np.linalg.norm(h @ x - rhs) <= 1e-9 * np.linalg.norm(rhs)
    full, reduced = system.upper(framed.blocks).tocoo(), system.upper(framed.blocks, radial=bnd.size)
    rad = np.zeros(full.shape[0], bool)
    rad[3 * free.size + 2 :: 3] = True
    dropped = (rad[full.row] | rad[full.col]) & (full.row != full.col)
    assert dropped.sum() > 0 and not full.data[dropped].any()  # only exact zeros are left out
    assert reduced.nnz == full.nnz - dropped.sum()
    np.testing.assert_array_equal(reduced.toarray(), full.toarray())
    assert system.token_for(bnd.size) != system.token_for(0) == system.token


def test_newton_slides_the_boundary_on_the_sphere_to_the_lbfgs_minimum():
    mesh = vj.cube_mesh(3)
    y0 = vj.cube_ball_map(mesh.points)
    kw = dict(energy="symmetric_dirichlet", level="tet", boundary="sphere", progress=lambda s: None)
    ref = vj.optimize_map(mesh, y0, solver="lbfgs", max_steps=2000, rtol=1e-12, atol=1e-14, **kw)
    res = vj.optimize_map(mesh, y0, solver="newton", max_steps=60, **kw)
    assert res.converged and res.steps < 30 < ref.steps
    assert res.n_inverted_after == 0
    assert res.energy_after <= ref.energy_after * (1 + 1e-7)
    held = vj.optimize_map(mesh, y0, solver="newton", max_steps=60, **{**kw, "boundary": "fixed"})
    assert res.energy_after < held.energy_after  # sliding found a lower energy than the held boundary
    yb = res.points[mesh.boundary_vertices]
    r = np.linalg.norm(yb - yb.mean(0), axis=1)
    assert np.ptp(r) <= 1e-12 * r.mean()  # still on one sphere
    assert not np.array_equal(yb, y0[mesh.boundary_vertices])  # and it did slide


def test_tet_proxy_hessian_reaches_the_full_newton_minimum():
    """``newton_hessian='tet'``: a 1-ring proxy matrix (fewer blocks), the same minimum in more steps.
    Symmetric Dirichlet on both levels (smooth): full 10 steps, tet 25, the same energy to 1e-12."""
    mesh = vj.cube_mesh(3)
    y0 = vj.cube_ball_map(mesh.points)
    kw = dict(solver="newton", split_boundary_tets=True, rtol=1e-12, atol=1e-14, energy="symmetric_dirichlet")
    logs: list[str] = []
    full = vj.optimize_map(mesh, y0, max_steps=100, progress=lambda s: None, **kw)
    tet = vj.optimize_map(mesh, y0, max_steps=200, newton_hessian="tet", progress=logs.append, **kw)
    assert full.converged and tet.converged and tet.n_inverted_after == 0
    assert tet.energy_after == pytest.approx(full.energy_after, rel=1e-10)
    assert tet.steps > full.steps  # linear, not quadratic, convergence
    np.testing.assert_array_equal(tet.points[mesh.boundary_vertices], y0[mesh.boundary_vertices])
    rest = vj.rest_geometry(full.mesh, dtype=jnp.float64)
    free = np.flatnonzero(~full.mesh.is_boundary_vertex)
    args = type("A", (), {"keep_t": None, "keep_v": None})()
    n_full = nw.newton_parts(rest, None, "symmetric_dirichlet", "both", args, free)[0].n_blocks
    n_tet = nw.newton_parts(rest, None, "symmetric_dirichlet", "both", args, free, "tet")[0].n_blocks
    assert n_tet < n_full / 2
    assert any("tet Hessian" in s for s in logs)


def test_unknown_newton_hessian_is_refused_with_the_choices():
    with pytest.raises(VoldistError, match="newton_hessian.*full.*tet"):
        vj.OptimizeOptions(newton_hessian="dense")


def test_held_and_sliding_stages_share_the_compiled_point_energy():
    """The energy of image points is compiled once per mesh size: a held and a sliding run on one mesh
    (other optimization variables) and the start energy all run the same program."""
    from conftest import lowered_programs

    mesh = vj.cube_mesh(2, split=6)
    y0 = vj.cube_ball_map(mesh.points)
    kw = dict(solver="newton", max_steps=2, split_boundary_tets=False, progress=lambda s: None)
    vj.optimize_map(mesh, y0, boundary="fixed", **kw)
    with lowered_programs() as traced:
        res = vj.optimize_map(mesh, y0, boundary="sphere", **kw)
    assert res.steps >= 1
    assert "jit_points_value_and_grad" not in traced, traced
    assert traced, "the sliding stage's own programs should have been traced (the check would be vacuous)"
