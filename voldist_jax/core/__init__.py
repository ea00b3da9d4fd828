"""Layer 1, core (pure JAX): the mesh type and its rest geometry, Jacobians (Eq. 14–15), singular values
(Eq. 16–17), dilatations H, K, C (Eq. 7–9, 20–21), statistics (Eq. 11–12, 26–27) and energies.

Every function after "mapped points ``y``" is a pure JAX function of ``y``: ``jax.jit``, ``jax.grad`` and
``jax.vmap`` apply. Imports nothing else of the package but its errors.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from ._buckets import BUCKET_FLOOR as BUCKET_FLOOR
    from ._buckets import BUCKET_RATIO as BUCKET_RATIO
    from ._buckets import BUCKET_ROWS_FLOOR as BUCKET_ROWS_FLOOR
    from ._buckets import bucket_size as bucket_size
    from ._buckets import dummy_points as dummy_points
    from ._buckets import ladder as ladder
    from ._buckets import pad_rest_geometry as pad_rest_geometry
    from ._buckets import width_class as width_class
    from ._buckets import width_classes as width_classes
    from ._dilatation import condition_number as condition_number
    from ._dilatation import condition_terms as condition_terms
    from ._dilatation import k_bounded_qi_dilatation as k_bounded_qi_dilatation
    from ._dilatation import k_factor as k_factor
    from ._dilatation import qc_dilatation as qc_dilatation
    from ._dilatation import qc_terms as qc_terms
    from ._dilatation import qi_dilatation as qi_dilatation
    from ._dilatation import qi_terms as qi_terms
    from ._dilatation import safe_inputs as safe_inputs
    from ._energies import ENERGIES as ENERGIES
    from ._energies import EnergyParams as EnergyParams
    from ._energies import amips as amips
    from ._energies import arap as arap
    from ._energies import condition as condition
    from ._energies import conformal_amips as conformal_amips
    from ._energies import element_energies as element_energies
    from ._energies import exp_symmetric_dirichlet as exp_symmetric_dirichlet
    from ._energies import get_energy as get_energy
    from ._energies import lift as lift
    from ._energies import qc as qc
    from ._energies import qc_plus_qi as qc_plus_qi
    from ._energies import qc_plus_qi_smooth as qc_plus_qi_smooth
    from ._energies import qc_smooth as qc_smooth
    from ._energies import qi as qi
    from ._energies import qi_smooth as qi_smooth
    from ._energies import smooth_max as smooth_max
    from ._energies import symmetric_dirichlet as symmetric_dirichlet
    from ._energies import tet_energy as tet_energy
    from ._energies import vertex_energy as vertex_energy
    from ._energies import weighted_mean as weighted_mean
    from ._jacobian import RestGeometry as RestGeometry
    from ._jacobian import barycentric_gradients as barycentric_gradients
    from ._jacobian import face_area_normals as face_area_normals
    from ._jacobian import mapped_jacobians as mapped_jacobians
    from ._jacobian import rest_geometry as rest_geometry
    from ._jacobian import ring_weights as ring_weights
    from ._jacobian import tet_jacobians as tet_jacobians
    from ._jacobian import tet_jacobians_dsdm as tet_jacobians_dsdm
    from ._jacobian import tet_jacobians_from_gradients as tet_jacobians_from_gradients
    from ._jacobian import vertex_average as vertex_average
    from ._jacobian import vertex_jacobians as vertex_jacobians
    from ._jacobian import vertex_jacobians_from_points as vertex_jacobians_from_points
    from ._jacobian import volume_ratios as volume_ratios
    from ._mesh import TET_FACES as TET_FACES
    from ._mesh import OrientationNotice as OrientationNotice
    from ._mesh import TetMesh as TetMesh
    from ._mesh import one_tet as one_tet
    from ._mesh import signed_volumes as signed_volumes
    from ._names import ENERGY_NAMES as ENERGY_NAMES
    from ._names import SIGMA_METHODS as SIGMA_METHODS
    from ._precision import in_float64 as in_float64
    from ._rings import VertexRings as VertexRings
    from ._rings import build_rings as build_rings
    from ._rings import make_rings as make_rings
    from ._rings import ring_jacobians as ring_jacobians
    from ._scale import batched_energy as batched_energy
    from ._scale import batched_fields as batched_fields
    from ._scale import shard_rest_geometry as shard_rest_geometry
    from ._singular import determinant as determinant
    from ._singular import sampled_singular_values as sampled_singular_values
    from ._singular import singular_values as singular_values
    from ._singular import sphere_directions as sphere_directions
    from ._stats import SUMMARY_KEYS as SUMMARY_KEYS
    from ._stats import Measurement as Measurement
    from ._stats import cell_average as cell_average
    from ._stats import compiled_fields as compiled_fields
    from ._stats import count_true as count_true
    from ._stats import distortion_fields as distortion_fields
    from ._stats import flat_tolerance as flat_tolerance
    from ._stats import is_inverted as is_inverted
    from ._stats import least_squares_sphere as least_squares_sphere
    from ._stats import measure as measure
    from ._stats import percentiles as percentiles
    from ._stats import smallest_enclosing_sphere as smallest_enclosing_sphere
    from ._stats import summarize as summarize
    from ._svd3 import BLOCK as BLOCK
    from ._svd3 import BLOCKED_ABOVE as BLOCKED_ABOVE
    from ._svd3 import blocked as blocked
    from ._svd3 import sigma_and_det as sigma_and_det
    from ._svd3 import signed_det_3x3 as signed_det_3x3
    from ._svd3 import singular_values_3x3 as singular_values_3x3
    from ._svd3 import svd_parts as svd_parts

__getattr__, __dir__ = lazy_exports(__name__, __file__)
del TYPE_CHECKING, lazy_exports
