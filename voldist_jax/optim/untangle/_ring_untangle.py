"""Untangling the Eq. 15 ring averages: every vertex Jacobian positive, not only every tet.

A ring average of positive tet Jacobians can be inverted. Its vertex energy is then +inf, so the
optimizer would have to leave the vertex out, and nothing would keep its K bounded once its average
turns positive. :func:`untangle_rings` runs Garanzha rounds (:func:`~._untangle.untangle`) on the tets
and the ring averages together before the optimization, and keeps the result only if it is better.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._objective import MapParam
from ._untangle import UntangleArgs, count_inverted, untangle


def untangle_rings(
    rest, param: MapParam, x, scale, counted: np.ndarray, log, max_outer: int = 4, eps0: float = 1e-3, keep_det=0.1
):
    """Make the Eq. 15 ring averages of the ``counted`` vertices positive too, every tet staying positive.

    ABCD's bent wrench has 5 such vertices after its tets are untangled; left out of the vertex energy,
    one ended nearly flat (K̄ 1.2·10⁴, max K 4·10⁸ after 50 steps). Here Garanzha rounds
    (:func:`~._untangle.untangle`, from ε₀ = ``eps0``) take the tets and the counted vertices' ring
    averages together, the boundary held (as in :func:`~._untangle.untangle_start`'s global rounds).
    ``counted``: the vertices whose ring average the movable vertices can change (not pinned).
    The result is kept if no tet ends inverted, fewer ring averages are inverted, and the smallest tet
    det is at least ``keep_det`` times what it was (ABCD's 30K bar: every ring average positive, but a
    tet at det 6·10⁻⁶ of the mean scale instead of 0.011); else ``x`` is returned as it was.

    **Arguments:**

    - `rest`: the mesh's :class:`~voldist_jax.core.RestGeometry` (`n` vertices).
    - `param`: the run's :class:`~voldist_jax.optim.MapParam` (its boundary is held here).
    - `x`: the variables (a dict of `(m, 3)` float64 arrays).
    - `scale`: the map's mean scale.
    - `counted`: shape `(n,)`, bool.
    - `log`: a callable receiving each progress line.
    - `max_outer`, `eps0`: the Garanzha ε rounds at most and the first ε.
    - `keep_det`: the smallest tet det may fall to this fraction of what it was.

    **Returns:** the variables, a dict like `x`: untangled, or `x` itself.
    """
    w = np.where(counted, np.asarray(rest.cell_volumes, np.float64), 0.0)
    if not (w > 0).any():
        log("ring untangling: no movable vertex changes an inverted ring average")
        return x
    held = param.held(x)
    xm = {"movable": x["movable"]}
    counts = UntangleArgs(rest, held, jnp.asarray(scale, jnp.float64), jnp.asarray(1.0, jnp.float64), jax.device_put(w))
    before, _, _, dmin0 = count_inverted(xm, counts)
    before, dmin0 = int(before), float(dmin0)
    # ε₀ well below θ (see untangle): Garanzha's rule on a ring average's det of −0.6 gives 0.12, where
    # collapsing the map is cheaper than keeping it (a 6-tet cube shrank to det 1e-28)
    xi, n_left, _ = untangle(rest, held, xm, scale, max_outer=max_outer, log=log, eps0=eps0, vertex_weights=w)
    _, _, n_tets, dmin = count_inverted(xi, counts)
    n_tets, dmin = int(n_tets), float(dmin)
    dets = f"smallest tet det {dmin0:.3g} → {dmin:.3g}"
    if n_tets == 0 and n_left < before and dmin >= keep_det * dmin0:
        log(f"ring untangling: inverted ring averages {before} → {n_left}, {dets}")
        return {**x, "movable": xi["movable"]}
    log(
        f"ring untangling kept the map as it was ({n_tets} tets would invert, {n_left - n_tets} ring averages "
        f"left, {dets})"
    )
    return x
