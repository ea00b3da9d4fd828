"""voldist_jax — volumetric distortion (qc/qi dilatations) of maps between tet meshes, in JAX.

The package is layered; imports point only downstream:

1. :mod:`voldist_jax.core` — mesh type and rest geometry, Jacobians (Eq. 14–15), σ (Eq. 16),
   dilatations (Eq. 7–9, 20–21), statistics (Eq. 11–12, 26–27), energies;
2. :mod:`voldist_jax.geometry` — mesh files, domains (Eq. 25/29), maps (Eq. 22–24);
3. :mod:`voldist_jax.optim` — flip-free minimization of an energy (default Eq. 28);
4. :mod:`voldist_jax.app` — the ``voldist`` CLI, configs, experiment runner, reports and plots
   (the only layer that prints).

Everything public is re-exported here. Library functions compute in the dtype of their inputs.
For float64 call ``jax.config.update("jax_enable_x64", True)`` before creating arrays (the CLI does).

Importing the package sets ``PJRT_NPROC`` (XLA's CPU thread-pool size) to at least 8 unless it
or ``NPROC`` is already set. jaxlib 0.10.2 runs each batched LAPACK call (SVD, LU, eigenvalues) on
that pool and blocks a pool thread until its batch chunks finish on the same pool; on a 2-core
machine two such calls running at once take both threads and wait for each other forever. A larger
pool leaves threads for the chunks. It only takes effect if JAX's CPU backend has not started yet.

It also sets ``MKL_CBWR=AUTO`` (MKL's conditional numerical reproducibility) unless set: without it
the Newton solver's PARDISO factorizations differ run to run in the last bits, and the untangling,
which branches on signs, then takes other paths. MKL reads it once, at its first call.

On jaxlib 0.10 it adds ``--xla_cpu_use_fusion_emitters=false`` to ``XLA_FLAGS`` (XLA's CPU backend then
compiles the package's programs about 35% faster, with the same speed once compiled), unless
``XLA_FLAGS`` already sets that flag or ``VOLDIST_XLA_FLAGS=0``; see :mod:`voldist_jax._xla_flags`.
"""

import os as _os

if "PJRT_NPROC" not in _os.environ and "NPROC" not in _os.environ:  # a user's own setting wins
    _os.environ["PJRT_NPROC"] = str(max(8, _os.cpu_count() or 1))
_os.environ.setdefault("MKL_CBWR", "AUTO")

from ._xla_flags import installed_jaxlib as _installed_jaxlib
from ._xla_flags import tuned_xla_flags as _tuned_xla_flags

if (_flags := _tuned_xla_flags(_os.environ, _installed_jaxlib())) is not None:
    _os.environ["XLA_FLAGS"] = _flags

from ._errors import ConfigError as ConfigError
from ._errors import MapError as MapError
from ._errors import MeshError as MeshError
from ._errors import MeshFormatError as MeshFormatError
from ._errors import SurfaceError as SurfaceError
from ._errors import VoldistError as VoldistError
from .core._dilatation import condition_number as condition_number
from .core._dilatation import k_bounded_qi_dilatation as k_bounded_qi_dilatation
from .core._dilatation import k_factor as k_factor
from .core._dilatation import qc_dilatation as qc_dilatation
from .core._dilatation import qi_dilatation as qi_dilatation
from .core._energies import ENERGIES as ENERGIES
from .core._energies import EnergyParams as EnergyParams
from .core._energies import element_energies as element_energies
from .core._energies import get_energy as get_energy
from .core._energies import lift as lift
from .core._energies import smooth_max as smooth_max
from .core._energies import tet_energy as tet_energy
from .core._energies import vertex_energy as vertex_energy
from .core._jacobian import RestGeometry as RestGeometry
from .core._jacobian import barycentric_gradients as barycentric_gradients
from .core._jacobian import face_area_normals as face_area_normals
from .core._jacobian import mapped_jacobians as mapped_jacobians
from .core._jacobian import rest_geometry as rest_geometry
from .core._jacobian import tet_jacobians as tet_jacobians
from .core._jacobian import tet_jacobians_dsdm as tet_jacobians_dsdm
from .core._jacobian import vertex_average as vertex_average
from .core._jacobian import vertex_jacobians as vertex_jacobians
from .core._jacobian import vertex_jacobians_from_points as vertex_jacobians_from_points
from .core._jacobian import volume_ratios as volume_ratios
from .core._mesh import OrientationNotice as OrientationNotice
from .core._mesh import TetMesh as TetMesh
from .core._mesh import one_tet as one_tet
from .core._mesh import signed_volumes as signed_volumes
from .core._scale import batched_energy as batched_energy
from .core._scale import batched_fields as batched_fields
from .core._scale import shard_rest_geometry as shard_rest_geometry
from .core._singular import SIGMA_METHODS as SIGMA_METHODS
from .core._singular import determinant as determinant
from .core._singular import sampled_singular_values as sampled_singular_values
from .core._singular import singular_values as singular_values
from .core._singular import sphere_directions as sphere_directions
from .core._stats import SUMMARY_KEYS as SUMMARY_KEYS
from .core._stats import Measurement as Measurement
from .core._stats import cell_average as cell_average
from .core._stats import distortion_fields as distortion_fields
from .core._stats import is_inverted as is_inverted
from .core._stats import measure as measure
from .core._stats import percentiles as percentiles
from .core._stats import smallest_enclosing_sphere as smallest_enclosing_sphere
from .core._stats import summarize as summarize
from .geometry._domains import cube_mesh as cube_mesh
from .geometry._domains import wave_mesh as wave_mesh
from .geometry._domains import wave_radius as wave_radius
from .geometry._domains import wave_surface as wave_surface
from .geometry._io import read_mesh as read_mesh
from .geometry._io import read_pair as read_pair
from .geometry._io import write_mesh as write_mesh
from .geometry._maps import RadialMapReport as RadialMapReport
from .geometry._maps import affine_map as affine_map
from .geometry._maps import ball_map as ball_map
from .geometry._maps import cube_ball_map as cube_ball_map
from .geometry._maps import cube_cylinder_map as cube_cylinder_map
from .geometry._maps import cylinder_map as cylinder_map
from .geometry._maps import mobius_map as mobius_map
from .geometry._surfaces import mesh_from_surface_file as mesh_from_surface_file
from .geometry._surfaces import tetrahedralize as tetrahedralize
from .optim._driver import optimize_map as optimize_map
from .optim._linesearch import FlipAvoidingBacktracking as FlipAvoidingBacktracking
from .optim._linesearch import max_feasible_step as max_feasible_step
from .optim._options import SOLVERS as SOLVERS
from .optim._options import OptimizeOptions as OptimizeOptions
from .optim._options import OptimizeResult as OptimizeResult
from .optim._parametrize import ParametrizeOptions as ParametrizeOptions
from .optim._parametrize import ParametrizeResult as ParametrizeResult
from .optim._parametrize import parametrize as parametrize
from .optim._parametrize import shape_descriptors as shape_descriptors
from .optim._refine import pinned_vertices as pinned_vertices
from .optim._refine import refine_all_boundary_tets as refine_all_boundary_tets
from .optim._sphere import SphereRepair as SphereRepair
from .optim._sphere import untangle_boundary_on_sphere as untangle_boundary_on_sphere

__version__ = "0.2.0"
