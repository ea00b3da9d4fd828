"""Untangling: make every tet of an inverted start map positive.

Two tools, used in turn by :func:`untangle_start` (and, for the Eq. 15 ring averages, by
:func:`~._ring_untangle.untangle_rings`):
- :func:`untangle`: the regularized barrier energy of Garanzha et al. 2021 ("Foldover-free maps in
  50 lines of code") with their decreasing-ε rule, minimized by optimistix L-BFGS;
- :func:`local_untangle`: single-vertex moves — a small LP that maximizes the smallest det of a
  vertex's ring (interior vertices), or random slides on a sphere (boundary vertices).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ...core import (
    RestGeometry,
    TetMesh,
    count_true,
    determinant,
    is_inverted,
    mapped_jacobians,
    signed_volumes,
    singular_values,
    vertex_jacobians_from_points,
)
from .._objective import MapParam
from ._garanzha import chi, garanzha_density
from ._patch import PATCH_RINGS, bad_tets, patch_untangle, polish_flat_tets


def untangle_energy(rest: RestGeometry, y, eps, theta: float = 1.0 / 128, vertex_weights=None):
    """Σ vol · :func:`garanzha_density` / Σ vol over the tets of the map ``y``; with ``vertex_weights``
    (n_vertices,), plus Σ w_v · density / Σ w_v over the vertices' Eq. 15 Jacobians (volume weights).

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry`.
    - `y`: image points, shape `(n, 3)`, float64 (already divided by the map's scale).
    - `eps`: the regularization ε of :func:`chi`, a scalar.
    - `theta`: the weight θ of the volume term.
    - `vertex_weights`: shape `(n,)`, float64, or None (tets only).

    **Returns:** the energy, a float64 scalar array (1 for the identity map on any mesh, as ε → 0).
    """
    f = garanzha_density(mapped_jacobians(rest, y), eps, theta)
    w = rest.volumes.astype(f.dtype)
    e = jnp.sum(w * f) / jnp.sum(w)
    if vertex_weights is not None:
        fv = garanzha_density(vertex_jacobians_from_points(rest, y), eps, theta)
        e = e + jnp.sum(vertex_weights * fv) / jnp.sum(vertex_weights)
    return e


class UntangleArgs(eqx.Module):
    """The data of the untangling objective ``fn(x, args)`` (all arrays: traced, so one compiled inner solve
    serves every ε and every call on a mesh of the same size).

    **Fields:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry` (`n` vertices).
    - `param`: an `eqx.Module`, variables → image points `(n, 3)` (a held :class:`~voldist_jax.optim.MapParam`,
      or :class:`UnitSphereParam`).
    - `scale`: the map's scale, a float64 scalar: the energy sees `param(x) / scale`.
    - `eps`: the current ε, a float64 scalar.
    - `vertex_weights`: the ring averages' terms, shape `(n,)`, float64, or None (tets only).
    """

    rest: RestGeometry
    param: Any
    scale: jax.Array
    eps: jax.Array
    vertex_weights: jax.Array | None = None


def _untangle_objective(x, args: UntangleArgs):
    """``fn(x, args)``: the Garanzha energy of the map ``args.param(x) / args.scale`` at ``args.eps``."""
    return untangle_energy(args.rest, args.param(x) / args.scale, args.eps, vertex_weights=args.vertex_weights)


_untangle_value = jax.jit(_untangle_objective)


@jax.jit
def count_inverted(x, args: UntangleArgs):
    """(n, smallest det, n over the tets, smallest tet det): n counts the inverted tets and the vertices of
    positive weight whose Eq. 15 Jacobian is inverted, the smallest det is over both.

    **Arguments:** `x`, the variables of `args.param`; `args`, the :class:`UntangleArgs` (`eps` unused).

    **Returns:** `(n, dmin, n_t, dmin_t)`: two int counts and two float64 dets (of the scaled map), scalar
    arrays. Inverted means the measure's rule (:func:`~voldist_jax.is_inverted`: det ≤ 0 or flat).
    """
    y = args.param(x) / args.scale
    jt = mapped_jacobians(args.rest, y)
    d = determinant(jt)
    n_t, dmin_t = count_true(is_inverted(singular_values(jt), d)), jnp.min(d)
    n, dmin = n_t, dmin_t
    if args.vertex_weights is not None:
        jv = vertex_jacobians_from_points(args.rest, y)
        dv = determinant(jv)
        counted = args.vertex_weights > 0
        n = n + count_true(is_inverted(singular_values(jv), dv) & counted)
        dmin = jnp.minimum(dmin, jnp.min(jnp.where(counted, dv, jnp.inf)))
    return n, dmin, n_t, dmin_t


def untangle(
    rest,
    param,
    x,
    scale,
    max_outer: int = 40,
    inner_steps: int = 300,
    log=None,
    eps0: float | None = None,
    vertex_weights=None,
):
    """Make every tet positive, if possible.

    ``vertex_weights`` (n_vertices,): also every vertex of positive weight's Eq. 15 Jacobian (its
    density, weighted, joins the energy; its inverted ones join the count and the ε rule).

    ``param`` maps the variables ``x`` to image points (an ``eqx.Module``, so the compiled inner
    solve is reused across calls). The first ε is Garanzha et al.'s rule ε₀ = √(10⁻¹² + 0.04 min(det, 0)²)
    (small when the start is nearly untangled, so the first round cannot undo it), at most ``eps0``.
    Keep ``eps0`` well below θ: a tet collapsed to a point costs θ/ε, less than the identity's 1 for
    ε > θ, so a large ε flattens thousands of tets (a Sumner cat, ε₀ = 0.01: 462 → 9,644 inverted).

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry` (`n` vertices).
    - `param`: variables → image points `(n, 3)`, an `eqx.Module`.
    - `x`: the start variables (a dict of `(m, 3)` float64 arrays).
    - `scale`: the map's scale; the energy and the dets are of `param(x) / scale`.
    - `max_outer`: the ε rounds at most; `inner_steps`: L-BFGS steps per round at most.
    - `log`: a callable receiving one line per round, or None.
    - `eps0`: the largest first ε; None: Garanzha's rule alone.
    - `vertex_weights`: shape `(n,)`, float, or None (tets only).

    **Returns:** `(x, n_inverted, rounds)`: the variables, the count left inverted (int; 0: untangled) and
    the ε rounds run.
    """
    vw = None if vertex_weights is None else jax.device_put(np.asarray(vertex_weights, np.float64))
    args = UntangleArgs(rest, param, jnp.asarray(scale, jnp.float64), jnp.asarray(1.0, jnp.float64), vw)

    def n_inv(x):
        n, dmin, _, _ = count_inverted(x, args)
        return int(n), float(dmin)

    solver: Any = optx.LBFGS(rtol=1e-8, atol=1e-10)
    n, dmin = n_inv(x)
    eps = float(np.sqrt(1e-12 + 0.04 * min(dmin, 0.0) ** 2))  # Garanzha's first ε, at most eps0
    eps = eps if eps0 is None else min(eps, eps0)
    it = 0
    for it in range(1, max_outer + 1):
        if n == 0:
            break
        args = eqx.tree_at(lambda a: a.eps, args, jnp.asarray(eps, jnp.float64))
        e_prev = float(_untangle_value(x, args))
        sol: Any = optx.minimise(_untangle_objective, solver, x, args=args, max_steps=inner_steps, throw=False)
        x = sol.value
        e = float(_untangle_value(x, args))
        n, dmin = n_inv(x)
        if log:
            status = "" if sol.result == optx.RESULTS.successful else ", not converged"
            log(
                f"untangle {it}: ε={eps:.3g} energy={e:.6g} inverted={n} min det={dmin:.3g} "
                f"({int(sol.stats['num_steps'])} steps{status})"
            )
        sigma = max(1.0 - e / e_prev, 0.1) if np.isfinite(e_prev) and e_prev > 0 else 0.1
        mu = (1.0 - sigma) * float(chi(dmin, eps))
        eps = 2.0 * np.sqrt(mu * (mu - dmin)) if dmin < mu else 1e-12
        eps = max(eps, 1e-12)
    return x, n, it


def _ring_lp(y, tets_ring, v, box):
    """Best position of vertex ``v`` with its ring's other vertices fixed: maximize the smallest
    normalized det over the ring (a 4-variable LP: det is affine in v's position)."""
    from scipy.optimize import linprog

    a_rows, b_rows = [], []

    def det_at(q, j, pos):
        q = q.copy()
        q[j] = pos
        return np.linalg.det(np.stack([q[1] - q[0], q[2] - q[0], q[3] - q[0]]))

    for t in tets_ring:
        j = int(np.flatnonzero(t == v)[0])
        q = y[t]
        h = det_at(q, j, np.zeros(3))  # det is affine in the vertex position: g·p + h, exactly
        g = np.array([det_at(q, j, e) - h for e in np.eye(3)])
        scale = np.linalg.norm(g)
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(h)):
            continue  # a degenerate ring tet gives no usable constraint
        a_rows.append(np.r_[-g / scale, 1.0])  # t <= (g·p + h)/|g|: signed distance to the face plane
        b_rows.append(h / scale)
    if not a_rows:
        return None, -np.inf
    lo, hi = box
    res = linprog(
        c=[0, 0, 0, -1.0],
        A_ub=np.array(a_rows),
        b_ub=np.array(b_rows),
        bounds=[(lo[0], hi[0]), (lo[1], hi[1]), (lo[2], hi[2]), (None, None)],
        method="highs",
    )
    return (res.x[:3], res.x[3]) if res.status == 0 else (None, -np.inf)


def _slide_on_sphere(y, ring, v, sphere, rng, n_cand=400):
    """Best of random positions of boundary vertex ``v`` on the sphere near its own (ring min det)."""
    c, r = sphere
    u = (y[v] - c) / np.linalg.norm(y[v] - c)
    spread = np.linalg.norm(y[np.unique(ring)] - y[v], axis=1).max() / r
    cand = u + spread * rng.uniform(-1, 1, size=(n_cand, 3)) * rng.uniform(0, 1, size=(n_cand, 1))
    cand = c + r * cand / np.linalg.norm(cand, axis=1, keepdims=True)
    best, best_val = y[v].copy(), signed_volumes(y, ring).min()
    for p in cand:
        y[v] = p
        val = signed_volumes(y, ring).min()
        if val > best_val:
            best, best_val = p.copy(), val
    y[v] = best
    return best_val


def local_untangle(
    mesh: TetMesh,
    y: np.ndarray,
    movable: np.ndarray,
    passes: int = 5,
    log=None,
    sphere=None,
    slidable=None,
    n_orig=None,
    grads=None,
):
    """Reposition single vertices of inverted tets, one at a time, a few passes.

    Free (interior) vertices: a small LP maximizes the smallest det of the vertex's ring with the
    other vertices fixed. With ``sphere=(center, radius)``, instead, the ``slidable`` boundary
    vertices of inverted tets that no interior move can fix (no movable vertex, or only vertices
    with index >= ``n_orig`` if that is given) move on that sphere (best of random nearby positions).
    With ``grads`` (the rest barycentric gradients), tets flat to working precision count as
    inverted too (:func:`~._patch.bad_tets`, the measure's rule); without, det ≤ 0 only.

    **Arguments:**

    - `mesh`: the :class:`~voldist_jax.TetMesh` (`n` vertices, `t` tets).
    - `y`: image points, shape `(n, 3)`, float (not modified).
    - `movable`: shape `(n,)`, bool: the vertices the LP may move.
    - `passes`: passes over the vertices of inverted tets at most.
    - `log`: a callable receiving one line per pass, or None.
    - `sphere`: `(center (3,), radius)`, or None (LP moves).
    - `slidable`: shape `(n,)`, bool: the vertices that may slide (default `~movable`).
    - `n_orig`: vertices with an id at least this are not counted as movable for the sliding test.
    - `grads`: the rest barycentric gradients, shape `(t, 4, 3)`, float64, or None.

    **Returns:** `(points, n_inverted)`: shape `(n, 3)`, float64, and the int count left inverted.
    """
    rng = np.random.default_rng(0)

    def bad(yy):
        return bad_tets(yy, mesh.tets, grads) if grads is not None else signed_volumes(yy, mesh.tets) <= 0

    y = np.array(y, dtype=np.float64)
    t2v: list[list[int]] = [[] for _ in range(mesh.n_vertices)]
    for i, t in enumerate(mesh.tets):
        for v in t:
            t2v[v].append(i)
    mask = bad(y)
    for p in range(passes):
        inv = np.flatnonzero(mask)
        if inv.size == 0:
            break
        if sphere is None:
            verts = [v for v in np.unique(mesh.tets[inv]) if movable[v]]
        else:  # slide boundary vertices of inverted tets that no interior move can fix
            # stuck: no movable vertex, or only the centroids of split all-boundary tets (index >= n_orig)
            t = mesh.tets[inv]
            stuck = inv[~(movable[t] & (t < (n_orig or mesh.n_vertices))).any(axis=1)]
            sl = slidable if slidable is not None else ~movable
            verts = [v for v in np.unique(mesh.tets[stuck]) if sl[v]]
        moved = 0
        for v in verts:
            ring = mesh.tets[t2v[v]]
            before = signed_volumes(y, ring).min()
            if sphere is not None:
                moved += int(_slide_on_sphere(y, ring, v, sphere, rng) > before)
                continue
            pts = y[np.unique(ring)]
            pad = 0.5 * np.ptp(pts, axis=0).max()
            pos, t = _ring_lp(y, ring, v, (pts.min(0) - pad, pts.max(0) + pad))
            if pos is None:
                continue
            old = y[v].copy()
            y[v] = pos
            if signed_volumes(y, ring).min() <= before:
                y[v] = old
            else:
                moved += 1
        mask = bad(y)
        if log:
            log(f"local untangle pass {p + 1}: moved {moved} vertices, inverted {int(mask.sum())}")
        if moved == 0:
            break
    return y, int(mask.sum())


def untangle_start(
    mesh,
    rest,
    param: MapParam,
    x,
    scale,
    boundary,
    untangle_steps,
    untangle_eps0,
    log,
    patch_rings: int = 24,
    bucket: tuple | None = None,
):
    """Make every tet of the start positive: LP moves, boundary slides (sphere mode), Garanzha on
    growing patches around what is inverted (:func:`~._patch.patch_untangle`), then, if tets are
    left, global Garanzha rounds (L-BFGS), LP moves and patches again.

    The global rounds hold the boundary fixed, also in sphere mode (sliding while tangled folds
    the boundary); there the boundary only moves by local slides. ``patch_rings``: the largest patch
    (rings 2, 6, 12, 24 up to it).

    **Arguments:**

    - `mesh`: the :class:`~voldist_jax.TetMesh`; `rest`: its :class:`~voldist_jax.core.RestGeometry`.
    - `param`: the :class:`~voldist_jax.optim.MapParam` of the run; `x`: its variables (a dict of `(m, 3)`
      float64 arrays).
    - `scale`: the map's mean scale (:func:`~voldist_jax.optim.mean_scale`).
    - `boundary`: ``"fixed"``, ``"sphere"`` or ``"free"`` (:data:`~voldist_jax.optim.BOUNDARIES`).
    - `untangle_steps`: the first global round's ε rounds (0: no global rounds); `untangle_eps0`: its
      largest first ε.
    - `log`: a callable receiving each progress line.
    - `patch_rings`: the largest patch, in vertex rings.
    - `bucket`: the run's size bucket for the global rounds, or None (unpadded): `(rest, param, pad, unpad)`,
      the padded :class:`~voldist_jax.core.RestGeometry` and :class:`~voldist_jax.optim.MapParam` and the
      maps from these variables to the padded ones and back (the spare variables belong to no tet: they
      do not move, and the rounds give the unpadded ones' results to round-off).

    **Returns:** `(x, untangled, rounds)`: the variables, whether every tet is positive (bool), and the
    global ε rounds run (int).
    """
    if param.free.size == 0:
        return x, False, 0
    free, bnd = np.asarray(param.free), np.asarray(param.bnd)
    slide = boundary == "sphere"
    movable = np.zeros(mesh.n_vertices, bool)  # the interior vertices, or every vertex but the fixed ones
    movable[free] = True
    slidable = np.zeros(mesh.n_vertices, bool)
    slidable[bnd] = slide
    sphere = (np.asarray(param.center), float(param.radius))

    def repair(xx):
        """Single-vertex LP moves (cheap, fix most start-map inversions); then boundary slides."""
        yl = np.array(param(xx))
        g = np.asarray(rest.grads)
        yl, n = local_untangle(mesh, yl, movable, log=log, grads=g)
        if n and slide:
            yl, n = local_untangle(mesh, yl, movable, log=log, sphere=sphere, passes=10, slidable=slidable, grads=g)
            yl, n = local_untangle(mesh, yl, movable, log=log, grads=g)
        out = {"movable": jnp.asarray(yl[free])}
        if slide:
            out["boundary"] = jnp.asarray(yl[bnd]) - param.center
        return out, n

    def patches(xx):
        """Garanzha by projected Newton on growing patches around what is inverted (stable, local)."""
        rings = tuple(k for k in PATCH_RINGS if k <= patch_rings) or (patch_rings,)
        yp, n = patch_untangle(
            mesh,
            np.array(param(xx)),
            movable,
            rest.grads,
            rest.volumes,
            float(scale),
            rings=rings,
            log=log,
        )
        return {**xx, "movable": jnp.asarray(yp[free])}, n

    x, n_left = repair(x)
    it = 0
    if n_left:  # first the patches: L-BFGS over the whole mesh can scatter a few hundred inverted
        x, n_left = patches(x)  # tets into thousands (a Sumner cat: 462 → 4,544 in its first round)
    g_rest, g_param, pad, unpad = bucket or (rest, param, lambda xx: xx, lambda xx: xx)
    for rnd in range(3 if n_left and untangle_steps > 0 else 0):  # untangle_steps = 0: no global rounds
        xp = pad(x)
        xi, n_left, k = untangle(
            g_rest,
            g_param.held(xp),
            {"movable": xp["movable"]},
            scale,
            max_outer=untangle_steps if rnd == 0 else 10,
            log=log,
            # later rounds start from Garanzha's rule on the current min det (small when nearly
            # untangled), not from untangle_eps0 again, which would undo the previous round's progress
            eps0=untangle_eps0 if rnd == 0 else None,
        )
        it += k
        x = unpad({**xp, "movable": xi["movable"]})
        if n_left == 0:
            break
        x, n_left = repair(x)
        if n_left == 0:
            break
        x, n_left = patches(x)
        if n_left == 0:
            break
    if n_left:
        log(f"could not untangle: {n_left} tets still inverted after {it} rounds")
    else:  # lift what the single-vertex moves left nearly flat
        yp = polish_flat_tets(mesh, np.array(param(x)), movable, rest.grads, rest.volumes, float(scale), log=log)
        x = {**x, "movable": jnp.asarray(yp[free])}
    return x, n_left == 0, it
