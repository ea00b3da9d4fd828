"""Patch untangling: the Garanzha barrier on a few rings around the tets that stay inverted.

The global rounds of :func:`~._untangle.untangle` can stall on a handful of tets, typically where a
too small ε let an inverted region collapse onto a flat one (an edge shrunk to a point): with a
small ε the barrier is steep and L-BFGS over the whole mesh cannot climb out. On a patch (the
movable vertices within k rings of those tets, everything else held) the same energy is cheap to
minimize to convergence, so the ε schedule can restart, and the patch grows until the tets untangle
(or the largest patch fails).

Each ε is solved by the package's one projected Newton loop (:class:`~..newton.ProjectedNewton` driven by
:func:`~.._solvers.minimise`): per-tet 12×12 Hessians by ``jax.hessian``, clamped to PSD, summed into the
3×3 blocks of a :class:`~..newton.NewtonSystem` over the patch's vertices and solved by
:func:`~..newton.solve_spd` with SciPy's SuperLU (small systems; a new pattern every patch), the diagonal
shifted by 10⁻¹⁰ of its mean; Armijo backtracking with no step bound (the energy is finite on inverted tets;
when polishing, a step that makes a det ≤ 0 costs +inf). The energy and gradient are in NumPy: a patch has a
different size every time, and a compiled energy would be traced again for each.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ...core import TetMesh, flat_tolerance
from .._solvers import Problem, minimise
from ..newton import Elements, NewtonSystem, ProjectedNewton, openblas_one_thread
from ._garanzha import chi, garanzha_density, garanzha_terms

#: Garanzha et al. 2021's weight θ of the volume term (their 1/128).
THETA = 1.0 / 128
#: The growing patches of :func:`patch_untangle`, in vertex rings.
PATCH_RINGS = (2, 6, 12, 24)


def bad_jacobians(j) -> np.ndarray:
    """Mask of the (m, 3, 3) Jacobians that :func:`~voldist_jax.is_inverted` counts: det J ≤ ε^¾ σ1(J)³.

    Inverted, or flat to working precision: a det of 10⁻¹⁶ is positive but not a tet. Counting by
    sign alone let single-vertex moves "untangle" ABCD's 30K bar into 18 such flat tets, and the
    optimizer then could not take one step (its energy was +inf).

    **Arguments:** `j`, Jacobians of shape `(m, 3, 3)`, float.

    **Returns:** shape `(m,)`, bool.

    >>> import numpy as np
    >>> bad_jacobians(np.stack([np.eye(3), np.diag([1.0, 1.0, 1e-13]), -np.eye(3)])).tolist()
    [False, True, True]
    """
    j = np.asarray(j, dtype=np.float64)
    return np.linalg.det(j) <= flat_tolerance(np.float64) * np.linalg.norm(j, ord=2, axis=(-2, -1)) ** 3


def bad_tets(y, tets, grads) -> np.ndarray:
    """:func:`bad_jacobians` of the map ``y`` on ``tets`` (rest barycentric gradients ``grads``).

    **Arguments:**

    - `y`: image points, shape `(n, 3)`, float.
    - `tets`: shape `(t, 4)`, int.
    - `grads`: the rest barycentric gradients of those tets, shape `(t, 4, 3)`, float.

    **Returns:** shape `(t,)`, bool: inverted or flat to working precision.
    """
    q = np.asarray(y, dtype=np.float64)[tets]
    return bad_jacobians(np.swapaxes(q, 1, 2) @ np.asarray(grads, dtype=np.float64))


def _cofactor(j):
    """Cofactor matrices of (m, 3, 3) ``j``: d det / d J."""
    r0, r1, r2 = j[:, 0], j[:, 1], j[:, 2]
    return np.stack([np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)], axis=1)


def garanzha_energy_grad(q, grads, weights, eps, theta: float = THETA):
    """Σ w·f(J) / Σ w and its gradient with respect to the tets' corner points ``q`` (m, 4, 3).

    f = (1−θ) tr(JᵀJ)/(3 χ^{2/3}) + θ (det² + 1)/(2χ), χ = (det + √(ε² + det²))/2 (Garanzha et al. 2021),
    J = Σ_i q_i ⊗ ∇λ_i.

    **Arguments:**

    - `q`: the tets' corner points, shape `(m, 4, 3)`, float64.
    - `grads`: their rest barycentric gradients ∇λ_i, shape `(m, 4, 3)`, float64.
    - `weights`: per-tet weights w (rest volumes), shape `(m,)`, float64, positive sum.
    - `eps`: the regularization ε; `theta`: the weight θ of the volume term.

    **Returns:** `(E, dE/dq)`: a float, and shape `(m, 4, 3)`, float64. At the identity f = 1:

    >>> import numpy as np
    >>> q = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]])
    >>> g = np.array([[[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]])
    >>> e, _ = garanzha_energy_grad(q, g, np.ones(1), 1e-9)
    >>> round(float(e), 9)
    1.0
    """
    j = np.swapaxes(q, 1, 2) @ grads  # J_ab = Σ_i q_ia ∂λ_i/∂x_b
    cof = _cofactor(j)
    d = np.sum(j * cof, axis=(1, 2)) / 3.0
    root = np.sqrt(eps**2 + d**2)
    c = chi(d, eps, np)
    dc = c / root
    fro = np.sum(j * j, axis=(1, 2))
    c23 = c ** (2.0 / 3.0)
    f = garanzha_terms(fro, d, eps, theta, np)
    df_dd = (1 - theta) * (-2.0 / 9.0) * fro / (c23 * c) * dc + theta * (d / c - (d**2 + 1.0) * dc / (2.0 * c**2))
    df_dj = (1 - theta) * 2.0 * j / (3.0 * c23[:, None, None]) + df_dd[:, None, None] * cof
    w = weights / weights.sum()
    gq = grads @ np.swapaxes(df_dj * w[:, None, None], 1, 2)  # gq_ia = Σ_b (w ∂f/∂J)_ab ∂λ_i/∂x_b
    return float(np.sum(w * f)), gq


def _rings(tets, seed_verts, movable, k):
    """Movable vertices within ``k`` rings (through tets) of ``seed_verts``."""
    n = movable.size
    inside = np.zeros(n, bool)
    inside[seed_verts] = True
    for _ in range(k):
        touch = inside[tets].any(axis=1)
        inside[np.unique(tets[touch])] = True
    return np.flatnonzero(inside & movable)


def _elem_energy(q, g, eps, theta):
    """:func:`~._garanzha.garanzha_density` of one tet with corners ``q`` (4, 3), J_ab = Σ_i q_ia ∂λ_i/∂x_b."""
    return garanzha_density(q.T @ g, eps, theta)


_HESS: dict = {}


def _psd_hessians(q, g, eps, theta=THETA):
    """Per-tet 12×12 Hessians of the Garanzha energy, projected onto the PSD cone (eigenvalues clamped
    at 0), by ``jax.hessian`` under ``vmap``. Tets are padded to a power of two so that few sizes compile."""

    if "fn" not in _HESS:

        def one(qf, gg, e):
            h = jax.hessian(lambda z: _elem_energy(z.reshape(4, 3), gg, e, theta))(qf)
            w, v = jnp.linalg.eigh(h)
            return (v * jnp.maximum(w, 0.0)) @ v.T

        _HESS["fn"] = jax.jit(jax.vmap(one, in_axes=(0, 0, None)))
    m = q.shape[0]
    size = 1 << max(int(np.ceil(np.log2(max(m, 1)))), 6)
    qp = np.zeros((size, 12))
    gp = np.zeros((size, 4, 3))
    qp[:m] = q.reshape(m, 12)
    gp[:m] = g
    gp[m:] = g[0]
    qp[m:] = q[0].reshape(12)
    with jax.enable_x64(True):
        h = np.asarray(_HESS["fn"](jnp.asarray(qp), jnp.asarray(gp), jnp.asarray(eps, jnp.float64)))
    return h[:m]


def _tet_blocks(h, blk, n_blocks):
    """The (n_blocks, 3, 3) blocks of a :class:`~voldist_jax.optim.newton.NewtonSystem` from per-tet 12×12
    Hessians ``h`` (m, 12, 12): sub-block (a, b) of tet e is added to block ``blk[e, a, b]`` (the dump index
    ``n_blocks`` where a corner is held; dropped)."""
    m = h.shape[0]
    sub = h.reshape(m, 4, 3, 4, 3).transpose(0, 1, 3, 2, 4).reshape(-1, 9)
    idx = blk.reshape(-1)
    out = np.stack([np.bincount(idx, weights=sub[:, k], minlength=n_blocks + 1) for k in range(9)], axis=1)
    return out[:n_blocks].reshape(n_blocks, 3, 3)


def untangle_patch(
    tets,
    y,
    grads,
    volumes,
    patch,
    scale,
    eps0=None,
    max_outer=10,
    log=None,
    newton_steps=20,
    polish=False,
    restart=False,
):
    """Garanzha's ε loop over the vertices ``patch`` (the rest held), each ε solved by projected Newton.

    The first ε is Garanzha's rule on the patch's smallest det, at most ``eps0``; with ``restart``,
    ``eps0`` itself.

    ``polish``: the patch is untangled already; one Newton solve at ε = 10⁻¹² (a barrier) whose
    line search rejects any step that makes a det ≤ 0, to lift nearly flat tets.

    **Arguments:**

    - `tets`: shape `(t, 4)`, int; `y`: image points, shape `(n, 3)`, float (not modified).
    - `grads`, `volumes`: the rest barycentric gradients `(t, 4, 3)` and volumes `(t,)`, float64.
    - `patch`: the movable vertex ids, shape `(p,)`, int.
    - `scale`: the map's scale; ε and the dets are of `y / scale`.
    - `eps0`: the largest first ε (None: Garanzha's rule alone); `max_outer`: ε rounds at most.
    - `log`: a callable receiving one line per round, or None.
    - `newton_steps`: Newton iterations per ε at most.
    - `polish`, `restart`: as above.

    **Returns:** `(y, n_inverted)`: the points, shape `(n, 3)`, float64, and the int count of the patch's
    tets left inverted or flat.
    """
    y = np.array(y, dtype=np.float64)
    touch = np.flatnonzero(np.isin(tets, patch).any(axis=1))
    t = tets[touch]
    g = np.asarray(grads, dtype=np.float64)[touch]
    w = np.asarray(volumes, dtype=np.float64)[touch]
    local = np.full(y.shape[0], -1)
    local[patch] = np.arange(patch.size)
    lt = local[t]  # (m, 4): -1 where the corner is held
    mov = lt >= 0
    wn = w / w.sum()
    system = NewtonSystem(y.shape[0], np.asarray(patch), [Elements(t, g, wn, touch)])
    blk = system.block_ids(t)  # the system's block of each tet's corner pair (a held corner: the dump)

    q0 = y[t] / scale  # the held corners; the movable ones are set from the variables

    def corners(xm, base):
        q = base.copy()
        q[mov] = np.asarray(xm, np.float64)[lt[mov]]
        return q

    def state(xm):
        """(dets, inverted-or-flat count) from one evaluation of the patch's Jacobians."""
        j = np.swapaxes(corners(xm, q0), 1, 2) @ g
        return np.linalg.det(j), int(bad_jacobians(j).sum())

    def energy(xm, eps):
        return garanzha_energy_grad(corners(xm, q0), g, w, eps)[0]

    def value_and_grad(x, eps):
        q = corners(x["movable"], q0)
        if polish and np.linalg.det(np.swapaxes(q, 1, 2) @ g).min() <= 0:  # polish: a barrier, no tet may flip
            return np.inf, {"movable": np.zeros((patch.size, 3))}
        e, gq = garanzha_energy_grad(q, g, w, eps)
        gm = gq[mov]
        gx = np.stack([np.bincount(lt[mov], weights=gm[:, c], minlength=patch.size) for c in range(3)], axis=1)
        return e, {"movable": gx}

    def hess(x, eps):
        """The PSD blocks plus 10⁻¹⁰ mean|diag H| on the diagonal: on a steep barrier a shift by the mean
        damps the small diagonal entries more than μ diag(H) would, and keeps the rounds as they were tuned."""
        b = _tet_blocks(_psd_hessians(corners(x["movable"], q0), g, eps) * wn[:, None, None], blk, system.n_blocks)
        d = b[system.diag_blocks][:, [0, 1, 2], [0, 1, 2]]
        b[system.diag_blocks] += 1e-10 * max(float(np.abs(d).mean()), 1e-30) * np.eye(3)
        return b

    def unbounded(x, dx):  # the Garanzha energy is finite on inverted tets: no step bound
        return np.inf

    def newton(xm, eps, bound):
        """The shared projected Newton loop at ε; stops when a step gains less than 10⁻⁹ max(E, 1)."""
        solver = ProjectedNewton(
            system, functools.partial(hess, eps=eps), rtol=1e-9, atol=0.0, backend="scipy", floor=1.0, mu=0.0
        )
        problem = Problem(functools.partial(value_and_grad, eps=eps), bound)
        with jax.enable_x64(True), openblas_one_thread():
            x, steps, _, _ = minimise(solver, problem, {"movable": jnp.asarray(xm)}, newton_steps, lambda *a: None)
        return np.asarray(x["movable"], np.float64), steps

    x = y[patch] / scale
    if polish:
        x, _ = newton(x, 1e-12, unbounded)
        y[patch] = x * scale
        return y, int(bad_tets(y, t, g).sum())
    d, n_bad = state(x)
    dmin = float(d.min())
    eps = float(np.sqrt(1e-12 + 0.04 * min(dmin, 0.0) ** 2))  # Garanzha's first ε, at most eps0
    eps = eps if eps0 is None else (eps0 if restart else min(eps, eps0))
    best, stall = n_bad, 0
    for _ in range(max_outer):
        if n_bad == 0 or stall >= 4:  # done, or stuck: a larger patch has more room
            break
        e_prev = energy(x, eps)
        x, nit = newton(x, eps, unbounded)
        d, n_bad = state(x)
        dmin = float(d.min())
        e = energy(x, eps)
        best, stall = (n_bad, 0) if n_bad < best else (best, stall + 1)
        if log:
            log(f"  patch round: ε={eps:.3g} energy={e:.6g} inverted={n_bad} min det={dmin:.3g} ({nit} Newton steps)")
        sigma = max(1.0 - e / e_prev, 0.1) if np.isfinite(e_prev) and e_prev > 0 else 0.1
        mu = (1.0 - sigma) * float(chi(np.float64(dmin), eps, np))
        eps = max(2.0 * np.sqrt(mu * (mu - dmin)) if dmin < mu else 1e-12, 1e-12)
    y[patch] = x * scale
    return y, int(bad_tets(y, t, g).sum())


def patch_untangle(
    mesh: TetMesh,
    y,
    movable,
    grads,
    volumes,
    scale,
    rings=PATCH_RINGS,
    log=None,
    eps0=2e-3,
    max_outer=12,
    small_rings=(1, 2, 3),
    eps_small=1.0,
):
    """Untangle the tets that stay inverted by :func:`untangle_patch` on growing patches around them.

    ``grads``/``volumes``: the rest geometry's barycentric gradients and volumes. The patch's ε loop
    starts at Garanzha's rule, at most ``eps0`` (in units of det of the map divided by ``scale``).
    Keep it well below θ = 1/128 on large patches: a tet collapsed to a point costs about θ/ε, so for
    ε near θ or above, collapsing is cheaper than the identity's cost 1 (on the wrench, ε₀ = 0.1 on
    24 rings turned 4 inverted tets into 215).

    Where a ring size leaves tets inverted, the ``small_rings`` around them are tried with the ε loop
    restarted at ``eps_small``. A tet only slightly inverted inside a crumpled fan makes Garanzha's
    rule start at a tiny ε, whose steep barrier cannot unfold the fan: ABCD's wrench kept one such tet
    (det −3·10⁻¹⁰ of the rest volume 0.19, a boundary vertex's surface fan folded) through patches of
    2–24 rings started at 10⁻⁶–10⁻² and 40 global rounds; ε = 1 on its 1- or 2-ring patch untangled
    it in one round. On a small patch the damage a large ε can do stays small.
    A patch's result is kept only if the mesh then has fewer inverted tets; the restarts are not
    repeated on a map they already ran on (lion_volume: 1 tet left, the same three restarts after
    the 6-, 12- and 24-ring patches).

    **Arguments:**

    - `mesh`: the :class:`~voldist_jax.TetMesh` (`n` vertices, `t` tets).
    - `y`: image points, shape `(n, 3)`, float (not modified).
    - `movable`: shape `(n,)`, bool: the vertices a patch may move.
    - `grads`, `volumes`: the rest barycentric gradients `(t, 4, 3)` and volumes `(t,)`, float64.
    - `scale`: the map's scale.
    - `rings`: the patch sizes, in vertex rings, in order (:data:`PATCH_RINGS`).
    - `log`: a callable receiving one line per patch, or None.
    - `eps0`, `max_outer`: each patch's largest first ε and its ε rounds at most.
    - `small_rings`, `eps_small`: the small patches' sizes and their restarted ε.

    **Returns:** `(points, n_inverted)`: shape `(n, 3)`, float64, and the int count left inverted or flat.
    """
    tets = np.asarray(mesh.tets)
    y = np.array(y, dtype=np.float64)
    bad = np.flatnonzero(bad_tets(y, tets, grads))  # inverted or flat (the measure's rule)

    version = 0  # how often y changed: the small restarts are deterministic, so one try per version
    small_tried = -1

    def attempt(k, start, restart, label):
        nonlocal y, bad, version
        patch = _rings(tets, np.unique(tets[bad]), movable, k)
        if patch.size == 0:
            return False
        y_try, _ = untangle_patch(
            tets, y, grads, volumes, patch, scale, eps0=start, max_outer=max_outer, log=log, restart=restart
        )
        bad_try = np.flatnonzero(bad_tets(y_try, tets, grads))
        if log:
            log(f"patch untangle ({k} rings, {patch.size} vertices{label}): inverted {bad.size} → {bad_try.size}")
        if bad_try.size < bad.size:
            y, bad, version = y_try, bad_try, version + 1
        return True

    for k in rings:
        if bad.size == 0 or not attempt(k, eps0, False, ""):
            break
        if bad.size and small_tried == version:  # nothing changed since they last ran: the same result
            continue
        small_tried = version
        for ks in small_rings if bad.size else ():
            attempt(ks, eps_small, True, f", ε restarted at {eps_small:g}")
            if bad.size == 0:
                break
    return y, int(bad.size)


def polish_flat_tets(mesh: TetMesh, y, movable, grads, volumes, scale, threshold=1e-2, rings=1, log=None):
    """Lift nearly flat tets of an untangled map: :func:`untangle_patch` in ``polish`` mode on the
    ``rings`` around the tets whose det (of the map divided by ``scale``) is below ``threshold``.

    Single-vertex LP moves leave such tets (a det of 10⁻⁹ is still positive, with K near 10⁹); every
    det stays positive.

    **Arguments:**

    - `mesh`: the :class:`~voldist_jax.TetMesh` (`n` vertices, `t` tets); `y`: image points `(n, 3)`, float,
      with no tet inverted (else `y` comes back as it is).
    - `movable`: shape `(n,)`, bool.
    - `grads`, `volumes`: the rest barycentric gradients `(t, 4, 3)` and volumes `(t,)`, float64.
    - `scale`: the map's scale; `threshold`: the det (of `y / scale`) below which a tet is nearly flat.
    - `rings`: the patch around the flat tets, in vertex rings.
    - `log`: a callable receiving the line, or None.

    **Returns:** the points, shape `(n, 3)`, float64: the polished map, or `y` if the polish lifted nothing.
    """
    tets = np.asarray(mesh.tets)
    y = np.array(y, dtype=np.float64)
    g = np.asarray(grads, dtype=np.float64)
    j = np.einsum("mia,mib->mab", y[tets] / scale, g)
    det = np.linalg.det(j)
    flat = np.flatnonzero(det < threshold)
    if flat.size == 0 or (det <= 0).any():
        return y
    n_bad = int(bad_jacobians(j).sum())
    patch = _rings(tets, np.unique(tets[flat]), movable, rings)
    if patch.size == 0:
        return y
    y2, _ = untangle_patch(tets, y, grads, volumes, patch, scale, polish=True)
    j2 = np.einsum("mia,mib->mab", y2[tets] / scale, g)
    det2 = np.linalg.det(j2)
    if (det2 <= 0).any() or int(bad_jacobians(j2).sum()) > n_bad or det2.min() < det.min():
        return y  # kept only if it lifts the flattest tet and flattens no other
    if log:
        log(f"polish: {flat.size} nearly flat tets ({patch.size} vertices): min det {det.min():.3g} → {det2.min():.3g}")
    return y2
