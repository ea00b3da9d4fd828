"""Projected Newton: per-element Hessians projected to PSD from the singular-value eigensystem, assembled
into 3×3 blocks (:func:`hessian_blocks`), a sliding boundary through tangent frames on the sphere, and
sparse SPD solves (PARDISO or CHOLMOD). :class:`ProjectedNewton`, driven by :func:`~voldist_jax.optim.minimise`,
is the one Newton loop of the package: :func:`run_newton` runs it for ``optimize_map`` and the relaxations,
and the patch untangling (:func:`~voldist_jax.optim.untangle.untangle_patch`) runs it on its own blocks.
"""

from typing import TYPE_CHECKING

from ..._lazy import lazy_exports

if TYPE_CHECKING:
    from ._linsolve import REFINE_STEPS as REFINE_STEPS
    from ._linsolve import REFINE_TOL as REFINE_TOL
    from ._linsolve import linear_solver_name as linear_solver_name
    from ._linsolve import openblas_one_thread as openblas_one_thread
    from ._linsolve import solve_spd as solve_spd
    from ._newton import TIE as TIE
    from ._newton import ElementGroup as ElementGroup
    from ._newton import Elements as Elements
    from ._newton import NewtonSystem as NewtonSystem
    from ._newton import ProjectedNewton as ProjectedNewton
    from ._newton import element_parts as element_parts
    from ._newton import group_jacobians as group_jacobians
    from ._newton import hessian_blocks as hessian_blocks
    from ._newton import newton_parts as newton_parts
    from ._newton import projected_hessian_j as projected_hessian_j
    from ._newton import run_newton as run_newton
    from ._newton import tet_group as tet_group
    from ._newton import vertex_groups as vertex_groups
    from ._sliding import TANGENT_DAMPING as TANGENT_DAMPING
    from ._sliding import FramedBlocks as FramedBlocks
    from ._sliding import sphere_tangent_blocks as sphere_tangent_blocks
    from ._sliding import tangent_frames as tangent_frames

__getattr__, __dir__ = lazy_exports(__name__, __file__)
del TYPE_CHECKING, lazy_exports
