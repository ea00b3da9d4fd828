"""The sliding boundary's Newton blocks: boundary vertices on a sphere, y = c + r u/|u|.

:func:`sphere_tangent_blocks` turns the Hessian blocks in the image points into blocks in the
sliding variables u, each boundary vertex in its own tangent frame (:class:`FramedBlocks`), where
its radial unknown couples to nothing and :func:`~._linsolve.solve_spd` leaves it out of the factor.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from ._newton import NewtonSystem


#: Levenberg–Marquardt damping of the sliding boundary's tangent moves, relative to the mean diagonal.
#: With the boundary sliding, a rotation of the whole map about the sphere's center leaves the energy
#: unchanged: the Hessian is singular along the 3 rotations, and the Newton step got a large
#: rotation component. Taken along straight lines (interior vertices) and projected back on the
#: sphere (boundary ones), that component is no rigid motion: the flip-free bound cut every step to
#: 0.4-0.8% of it (spot, 9,253 tets, 40 sliding steps: energy 15.22 -> 13.47, K-bar 4.51). Damped
#: by 1e-2: full steps, energy 10.02, K-bar 2.58 (1e-3: 11.15; 1e-1: 10.46).
TANGENT_DAMPING = 1e-2


class FramedBlocks(NamedTuple):
    """Hessian blocks with the last ``len(frames)`` unknown vertices in local orthonormal frames.

    ``frames[k]`` has columns (t1, t2, û) of the k-th such vertex; its blocks are Rᵀ B R (rows) and
    B R (columns). :func:`~._linsolve.solve_spd` turns the right-hand side into the frames, solves, and
    turns the solution back. Where the third (radial) unknown couples to nothing, it leaves that
    unknown's off-diagonal entries out of the pattern: PARDISO's factor of spot's sliding system
    (18,918 unknowns, 2,930 of them radial) has 4.26 M nonzeros instead of 5.40 M.

    **Fields:**

    - `blocks`: the system's blocks, shape `(n_blocks, 3, 3)`, float64, the framed vertices' in their frames.
    - `frames`: shape `(k, 3, 3)`, float64, rotations: the frames of the system's last `k` unknown vertices.
    """

    blocks: np.ndarray
    frames: np.ndarray

    def to_local(self, v: np.ndarray) -> np.ndarray:
        """Rᵀ v for the framed vertices' 3-vectors of the flat ``v`` (shape `(3 n_free,)`); a new array."""
        return self._turn(v, "kab,ka->kb")

    def to_global(self, v: np.ndarray) -> np.ndarray:
        """R v for the framed vertices' 3-vectors of the flat ``v`` (shape `(3 n_free,)`); a new array."""
        return self._turn(v, "kab,kb->ka")

    def _turn(self, v: np.ndarray, spec: str) -> np.ndarray:
        out = np.array(v, np.float64).reshape(-1, 3)
        k = out.shape[0] - self.frames.shape[0]
        out[k:] = np.einsum(spec, self.frames, out[k:])
        return out.reshape(-1)

    def global_blocks(self, system: NewtonSystem) -> np.ndarray:
        """The same blocks in the global frame (R B Rᵀ), shape `(n_blocks, 3, 3)`, for the ``system`` they
        belong to."""
        r = np.broadcast_to(np.eye(3), (system.n_free, 3, 3)).copy()
        r[system.n_free - self.frames.shape[0] :] = self.frames
        rows, cols = system.block_rows, system.block_cols
        return r[rows] @ self.blocks @ np.swapaxes(r[cols], 1, 2)


def tangent_frames(uh: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations with columns (t1, t2, û) for unit vectors ``uh`` (n, 3).

    **Arguments:** `uh`, unit vectors, shape `(n, 3)`, float.

    **Returns:** shape `(n, 3, 3)`, float64: orthonormal, det 1, third column `uh`.

    >>> tangent_frames(np.array([[0.0, 0.0, 1.0]]))[0].tolist()   # t1 = û × e1, t2 = û × t1
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    axis = np.eye(3)[np.argmin(np.abs(uh), axis=1)]  # the axis least aligned with û
    t1 = np.cross(uh, axis)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([t1, np.cross(uh, t1), uh], axis=2)


def sphere_tangent_blocks(
    system: NewtonSystem,
    blocks: np.ndarray,
    u: np.ndarray,
    radius: float,
    damping: float = TANGENT_DAMPING,
    ignore: np.ndarray | None = None,
) -> FramedBlocks:
    """The Hessian blocks in the sliding variables: a boundary vertex is y = c + r u/|u| (``MapParam``), so
    with P = dy/du = (r/|u|)(I − ûûᵀ) the blocks become Pᵀ H P (the Gauss–Newton part; the sphere's
    curvature term is left out). The boundary unknowns are the system's last ``len(u)``; each gets α ûûᵀ
    on its diagonal block (α: the mean diagonal), so the radial direction, along which the energy does
    not change, is not singular, and the step stays tangent (∇_u E ⟂ û); and
    ``damping`` · α (I − ûûᵀ), which bounds the step along the rotations of the whole map.

    Returned in each boundary vertex's frame (t1, t2, û) (:class:`FramedBlocks`): there PR has a zero
    third column, so the radial unknown couples to nothing and the solver leaves it out of the pattern.

    **Arguments:**

    - `system`: the :class:`~._newton.NewtonSystem`, whose last `b` unknowns are the boundary vertices.
    - `blocks`: the Hessian blocks in the image points, shape `(n_blocks, 3, 3)`, float64 (not modified).
    - `u`: the sliding variables, shape `(b, 3)`, float, nonzero rows.
    - `radius`: the sphere's radius r.
    - `damping`: the tangent damping, relative to α (:data:`TANGENT_DAMPING`).
    - `ignore`: ids of diagonal blocks left out of α (a size bucket's spare unknowns, identity blocks), or None.

    **Returns:** the :class:`FramedBlocks`.
    """
    from ._blocks import congruence_blocks  # here: numba is slow to import (see _newton.hessian_blocks)

    u = np.asarray(u, np.float64)
    nb = u.shape[0]
    nf = system.n_free
    norm = np.linalg.norm(u, axis=1)
    uh = u / norm[:, None]
    frames = tangent_frames(uh)
    q = np.ascontiguousarray((radius / norm)[:, None, None] * frames * np.array([1.0, 1.0, 0.0]))  # P R
    out = np.array(blocks, np.float64)
    congruence_blocks(out, system.block_rows, system.block_cols, q, nf - nb)  # (P R)ᵀ B (P R); I elsewhere
    # α: the mean diagonal entry in the global frame (Pᵀ H P), as before the frames. The diagonal blocks are
    # PSD, so their diagonal entries are ≥ 0 and sum to the trace, which the frames' rotation keeps.
    diag = out[system.diag_blocks if ignore is None else np.setdiff1d(system.diag_blocks, ignore)]
    alpha = float(np.mean(np.abs(np.einsum("kii->k", diag)))) / 3.0 or 1.0
    on_bnd = system.block_rows[system.diag_blocks] >= nf - nb
    ids = system.diag_blocks[on_bnd]
    out[ids] += np.diag([damping * alpha, damping * alpha, alpha])
    return FramedBlocks(out, frames)
