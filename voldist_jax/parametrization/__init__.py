"""Layer 4, parametrization: the injective ball map of a genus-0 volume (:func:`parametrize`) and its
stages: a bijective sphere map of the boundary (:func:`sphere_map`), its relaxation on the sphere
(:func:`relax_surface_on_sphere`), a harmonic interior (:func:`harmonic_extension`), then untangling and
Eq. 28 with the boundary held, then sliding.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from ._between import BallMap as BallMap
    from ._between import BetweenResult as BetweenResult
    from ._between import ball_map_of as ball_map_of
    from ._between import candidate_rotations as candidate_rotations
    from ._between import map_between as map_between
    from ._between_options import ALIGNMENTS as ALIGNMENTS
    from ._between_options import BetweenOptions as BetweenOptions
    from ._harmonic import LAPLACIANS as LAPLACIANS
    from ._harmonic import harmonic_extension as harmonic_extension
    from ._harmonic import tet_laplacian as tet_laplacian
    from ._options import HELD_RTOL as HELD_RTOL
    from ._options import PARAMETRIZE_OPTIMIZE as PARAMETRIZE_OPTIMIZE
    from ._options import QUICK_PATCH_RINGS as QUICK_PATCH_RINGS
    from ._options import ParametrizeOptions as ParametrizeOptions
    from ._pipeline import ParametrizeResult as ParametrizeResult
    from ._pipeline import folded_boundary as folded_boundary
    from ._pipeline import parametrize as parametrize
    from ._pipeline import shape_descriptors as shape_descriptors
    from ._relax import relax_surface_on_sphere as relax_surface_on_sphere
    from ._sphere_map import REPAIRS as REPAIRS
    from ._sphere_map import SphereMapReport as SphereMapReport
    from ._sphere_map import area_centroid as area_centroid
    from ._sphere_map import area_share as area_share
    from ._sphere_map import ball_automorphism as ball_automorphism
    from ._sphere_map import cmcf as cmcf
    from ._sphere_map import cone_dets as cone_dets
    from ._sphere_map import cotan_laplacian as cotan_laplacian
    from ._sphere_map import mobius_center as mobius_center
    from ._sphere_map import n_folded as n_folded
    from ._sphere_map import project_to_sphere as project_to_sphere
    from ._sphere_map import repair_folds as repair_folds
    from ._sphere_map import sphere_map as sphere_map
    from ._sphere_map import spherical_tutte as spherical_tutte

__getattr__, __dir__ = lazy_exports(__name__, __file__)
del TYPE_CHECKING, lazy_exports
