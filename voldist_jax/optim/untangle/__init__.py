"""Untangling: the regularized barrier of Garanzha et al. 2021 (one energy, :func:`garanzha_density`),
applied to the whole map, to growing patches around the inverted tets, to ring-averaged Jacobians, and to a
boundary image on the sphere.
"""

from typing import TYPE_CHECKING

from ..._lazy import lazy_exports

if TYPE_CHECKING:
    from ._garanzha import chi as chi
    from ._garanzha import garanzha_density as garanzha_density
    from ._patch import PATCH_RINGS as PATCH_RINGS
    from ._patch import THETA as THETA
    from ._patch import bad_jacobians as bad_jacobians
    from ._patch import bad_tets as bad_tets
    from ._patch import garanzha_energy_grad as garanzha_energy_grad
    from ._patch import patch_untangle as patch_untangle
    from ._patch import polish_flat_tets as polish_flat_tets
    from ._patch import untangle_patch as untangle_patch
    from ._ring_untangle import untangle_rings as untangle_rings
    from ._sphere import SphereRepair as SphereRepair
    from ._sphere import UnitSphereParam as UnitSphereParam
    from ._sphere import cone_rest_geometry as cone_rest_geometry
    from ._sphere import cone_volumes as cone_volumes
    from ._sphere import fit_boundary_sphere as fit_boundary_sphere
    from ._sphere import report_folded_boundary as report_folded_boundary
    from ._sphere import unfold_surface_on_sphere as unfold_surface_on_sphere
    from ._sphere import untangle_boundary_on_sphere as untangle_boundary_on_sphere
    from ._untangle import UntangleArgs as UntangleArgs
    from ._untangle import count_inverted as count_inverted
    from ._untangle import local_untangle as local_untangle
    from ._untangle import untangle as untangle
    from ._untangle import untangle_energy as untangle_energy
    from ._untangle import untangle_start as untangle_start

__getattr__, __dir__ = lazy_exports(__name__, __file__)
del TYPE_CHECKING, lazy_exports
