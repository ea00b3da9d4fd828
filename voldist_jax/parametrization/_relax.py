"""Relax an unfolded sphere image of a closed surface: lower its distortion without folding a triangle.

The parametrization pipeline's third stage (after the sphere map and its fold repair): projected Newton
over the cone tets of :func:`voldist_jax.optim.untangle.cone_rest_geometry`, the vertices sliding on the
unit sphere, with a flip-free line search on the cone tets.
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np

from ..core import BUCKET_ROWS_FLOOR, EnergyParams, RestGeometry, bucket_size, in_float64, tet_energy
from ..optim import max_feasible_step
from ..optim.newton import Elements, NewtonSystem, hessian_blocks, run_newton, sphere_tangent_blocks, tet_group
from ..optim.untangle import UnitSphereParam, cone_rest_geometry


class _ConeArgs(eqx.Module):
    rest: RestGeometry
    energy: str = eqx.field(static=True)


@eqx.filter_jit
def _cone_value_and_grad(x, a: _ConeArgs):
    return jax.value_and_grad(lambda xx: tet_energy(a.rest, UnitSphereParam()(xx), a.energy))(x)


@eqx.filter_jit
def _cone_max_step(x, dx, tets):
    p = UnitSphereParam()
    ya = p(x)
    yb = p({"boundary": x["boundary"] + dx["boundary"]})
    return max_feasible_step(tets, ya, yb - ya)


@in_float64
def relax_surface_on_sphere(
    vertices,
    faces,
    u,
    max_steps: int = 100,
    rtol: float = 1e-5,
    energy: str = "symmetric_dirichlet",
    linear_solver: str = "auto",
    log=None,
    pad_buckets: bool = True,
):
    """Lower the distortion of an *unfolded* sphere image ``u`` of a closed surface, keeping it unfolded.

    Conformal maps of shapes with long protrusions crowd them into tiny caps (on a Sumner cat, a quarter
    of the boundary triangles had under 10⁻⁹ of their share of the sphere's area after cMCF), and no
    interior then fits under them. This minimizes ``energy`` (default symmetric Dirichlet, which grows
    like 1/area as a triangle shrinks) over the cone tets of :func:`cone_rest_geometry` by projected
    Newton, the vertices sliding on the unit sphere (:func:`voldist_jax.optim.newton.sphere_tangent_blocks`) with a
    flip-free line search on the cone tets, so no triangle folds.

    **Arguments:**

    - `vertices`: the source surface's vertices, shape `(n, 3)`, float.
    - `faces`: its outward triangles, shape `(f, 3)`, int.
    - `u`: the unfolded sphere image, shape `(n, 3)`, float, on the unit sphere.
    - `max_steps`: Newton steps at most; `rtol`: the stopping test's relative energy decrease.
    - `energy`: a name from :data:`voldist_jax.ENERGIES` (of the cone tets).
    - `linear_solver`: one of :data:`~voldist_jax.optim.LINEAR_SOLVERS`.
    - `log`: a callable receiving a line every 10 steps, or None.
    - `pad_buckets`: pad the cone tets and the vertices up the size ladder
      (:func:`~voldist_jax.core.bucket_size`), so surfaces of one bucket share every compiled program: the
      padding tets weigh nothing, the spare vertices (at ``e₁``) belong to no tet and get identity blocks.

    **Returns:** `(u, steps)`: shape `(n, 3)`, float64, on the unit sphere with no triangle folded, and the
    Newton steps taken.
    """

    log = log or (lambda s: None)
    f = np.asarray(faces, np.int64)
    u = np.asarray(u, np.float64)
    nv = int(f.max()) + 2  # the center, then the surface's vertices
    n_pad, f_pad = (bucket_size(nv), bucket_size(f.shape[0], floor=BUCKET_ROWS_FLOOR)) if pad_buckets else (nv, None)
    rest = cone_rest_geometry(vertices, f, n_pad, f_pad)
    w = np.asarray(rest.volumes, np.float64)
    spare = np.arange(nv, n_pad)  # the bucket's spare vertices: in no tet, each an unknown of its own
    groups = [tet_group(rest, w / w.sum())]
    groups.append(Elements(spare[:, None], np.zeros((spare.size, 1, 3)), np.zeros(spare.size), spare))
    system = NewtonSystem(n_pad, np.arange(1, n_pad), groups)
    system.groups = system.groups[:1]  # the spare elements only made their diagonal blocks (traced shapes vary)
    spare_diag = np.flatnonzero((system.block_rows == system.block_cols) & (system.block_rows >= nv - 1))
    a = _ConeArgs(rest, energy)
    params = EnergyParams()
    p = UnitSphereParam()

    def vg(x):
        return _cone_value_and_grad(x, a)

    def hess(x):
        h = np.asarray(hessian_blocks(energy, system.groups, p(x), 1.0, params, system.n_blocks))
        h[spare_diag] = np.eye(3)
        # undamped: the surface-only relaxation converged in 15 steps on spot; damped 1e-2, the U-bend test took 60
        return sphere_tangent_blocks(system, h, np.asarray(x["boundary"]), 1.0, damping=0.0, ignore=spare_diag)

    def record(i, accepted, x, force):
        if force or i % 10 == 0:
            log(f"sphere relax step {i}: energy {float(vg(x)[0]):.6g}")

    x0 = {"boundary": jax.device_put(np.concatenate([u, np.broadcast_to(np.eye(3)[0], (spare.size, 3))]))}
    bound = lambda x, dx: _cone_max_step(x, dx, rest.tets)
    x, steps, _, _ = run_newton(system, vg, hess, bound, x0, max_steps, rtol, 0.0, record, linear_solver)
    return np.asarray(p(x))[1:nv], steps
