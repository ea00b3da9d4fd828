from typing import Any
import equinox as eqx, jax, jax.numpy as jnp, numpy as np
from ..core._jacobian import RestGeometry, mapped_jacobians
from ..core._singular import determinant, singular_values
from ..core._stats import is_inverted
from ._garanzha import _chi
from ._objective import MapParam
from ._untangle import untangle_energy
from ._newton import _vertex_blocks, _assemble
def project_psd(h, mode: str = "clamp"):
    """A PSD matrix from the symmetric ``h``: its eigenvalues clamped at 0 (the nearest PSD matrix), or
    their absolute values (``mode="abs"``: the eigenvalue filter of Chen et al. 2024, which takes
    longer steps than clamping far from a minimum)."""
    w, v = jnp.linalg.eigh(h)
    return (v * (jnp.abs(w) if mode == "abs" else jnp.maximum(w, 0.0))) @ v.T


@eqx.filter_jit
def garanzha_hessian_blocks(groups: list, y, scale, eps, theta: float, n_blocks: int, mode: str = "clamp"):
    """The PSD-projected Hessian blocks of the Garanzha energy Σ_e coef_e f_ε(J_e(y)/s), inverted elements
    included (:func:`~._garanzha.garanzha_density` is finite for every det): ``jax.hessian`` of f in J (9×9),
    then :func:`project_psd`."""
    from ._garanzha import garanzha_density

    def one(j, gr, c):
        h = jax.hessian(lambda jf: garanzha_density(jf.reshape(3, 3), eps, theta))(j.reshape(9))
        return _vertex_blocks(project_psd(h, mode), gr, c, scale)

    return _assemble(one, groups, y, scale, n_blocks)


class _NewtonArgs(eqx.Module):
    rest: RestGeometry
    param: Any  # a MapParam: variables → image points
    scale: jax.Array
    eps: jax.Array


@jax.jit
def _newton_value_and_grad(x, a: _NewtonArgs):
    return jax.value_and_grad(lambda xx: untangle_energy(a.rest, a.param(xx) / a.scale, a.eps))(x)


@jax.jit
def _newton_inverted(x, a: _NewtonArgs):
    jt = mapped_jacobians(a.rest, a.param(x) / a.scale)
    d = determinant(jt)
    return jnp.sum(is_inverted(singular_values(jt), d)), jnp.min(d)


def newton_untangle(
    rest: RestGeometry,
    param: MapParam,
    x,
    scale,
    *,
    max_outer: int = 60,
    inner_steps: int = 10,
    eps0: float | None = None,
    linear_solver: str = "auto",
    log=None,
):
    """Garanzha et al. 2021's untangling with each ε solved by projected Newton over the whole mesh.

    ``param`` (a :class:`~._objective.MapParam`) maps the variables ``x`` to image points: its movable
    vertices move, and with ``param.slide`` the boundary vertices slide on its sphere (in the tangent
    directions, :func:`~._newton.sphere_tangent_blocks`); everything else is held bitwise. Each outer
    round takes up to ``inner_steps`` Newton steps on the regularized energy (PSD-projected per-tet
    Hessians, :func:`~._newton.garanzha_hessian_blocks`; a sparse Cholesky solve with Levenberg–Marquardt
    damping that shrinks after full steps; Armijo backtracking), then lowers ε by their rule. It stops as
    soon as no tet is inverted (the relative rule of :func:`~voldist_jax.is_inverted`). Returns
    (x, n_inverted, outer rounds).
    """
    from ._newton import NewtonSystem, _flat, _unflat, solve_spd, sphere_tangent_blocks, tet_group
    from ._patch import THETA

    free = np.asarray(param.free)
    unknowns = np.concatenate([free, np.asarray(param.bnd)]) if param.slide else free
    w = np.asarray(rest.volumes, np.float64)
    system = NewtonSystem(rest.n_vertices, unknowns, [tet_group(rest, w / w.sum())])
    a = _NewtonArgs(rest, param, jnp.asarray(scale, jnp.float64), jnp.asarray(1.0, jnp.float64))
    n, dmin = (float(v) for v in _newton_inverted(x, a))
    n = int(n)
    eps = float(np.sqrt(1e-12 + 0.04 * min(dmin, 0.0) ** 2))
    eps = eps if eps0 is None else min(eps, eps0)
    best = (n, x)
    it = 0
    for it in range(1, max_outer + 1):
        if n == 0:
            break
        a = eqx.tree_at(lambda t: t.eps, a, jnp.asarray(eps, jnp.float64))
        e, g = _newton_value_and_grad(x, a)
        e = e_first = float(e)
        steps = 0
        damp = 1e-3
        for steps in range(1, inner_steps + 1):
            gv = _flat(g)
            h = np.asarray(garanzha_hessian_blocks(system.groups, param(x), a.scale, a.eps, THETA, system.n_blocks))
            if param.slide:
                h = sphere_tangent_blocks(system, h, np.asarray(x["boundary"]), float(param.radius))
            d = -solve_spd(system, h, gv, mu=damp, backend=linear_solver)
            slope = float(gv @ d)
            if not slope < 0:
                d, slope = -gv, -float(gv @ gv)
            dx = _unflat(d, x)
            t, ok = 1.0, False
            while t > 1e-10:
                xn = {k: x[k] + t * dx[k] for k in x}
                en, gn = _newton_value_and_grad(xn, a)
                en = float(en)
                if np.isfinite(en) and en <= e + 1e-4 * t * slope:
                    ok = True
                    break
                t *= 0.5
            if not ok:
                damp = min(damp * 100.0, 1e6)
                continue
            damp = max(damp / 3.0, 1e-8) if t == 1.0 else min(damp * (4.0 if t < 0.1 else 2.0), 1e6)
            x, de, e, g = xn, e - en, en, gn
            if de <= 1e-9 * abs(e):
                break
        n, dmin = (float(v) for v in _newton_inverted(x, a))
        n = int(n)
        if n < best[0]:
            best = (n, x)
        if log:
            log(f"untangle (Newton) {it}: ε={eps:.3g} energy={e:.6g} inverted={n} min det={dmin:.3g} ({steps} steps)")
        sigma = max(1.0 - e / e_first, 0.1) if np.isfinite(e_first) and e_first > 0 else 0.1
        mu = (1.0 - sigma) * float(_chi(dmin, eps))
        eps = max(2.0 * np.sqrt(mu * (mu - dmin)) if dmin < mu else 1e-12, 1e-12)
    return best[1], best[0], it


