"""voldist_jax — volumetric distortion (qc/qi dilatations) of maps between tet meshes, in JAX.

The package is layered; imports point only downstream:

1. :mod:`voldist_jax.core` — mesh type and rest geometry, Jacobians (Eq. 14–15), σ (Eq. 16),
   dilatations (Eq. 7–9, 20–21), statistics (Eq. 11–12, 26–27), energies;
2. :mod:`voldist_jax.geometry` — mesh files, domains (Eq. 25/29), maps (Eq. 22–24);
3. :mod:`voldist_jax.optim` — flip-free minimization of an energy (default Eq. 28), with the
   projected-Newton backend :mod:`voldist_jax.optim.newton` and untangling :mod:`voldist_jax.optim.untangle`;
4. :mod:`voldist_jax.parametrization` — the injective ball map of a genus-0 volume and its stages;
5. :mod:`voldist_jax.app` — the ``voldist`` CLI, configs, experiment runner, reports and plots
   (the only layer that prints).

Everything public is re-exported here, lazily: a name's subpackage (and JAX) loads on first use, so that
``voldist --help`` answers without loading JAX. Library functions compute in the dtype of their inputs.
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
from importlib.metadata import PackageNotFoundError as _PackageNotFoundError
from importlib.metadata import version as _version
from typing import TYPE_CHECKING

if "PJRT_NPROC" not in _os.environ and "NPROC" not in _os.environ:  # a user's own setting wins
    _os.environ["PJRT_NPROC"] = str(max(8, _os.cpu_count() or 1))
_os.environ.setdefault("MKL_CBWR", "AUTO")

from ._lazy import lazy_exports as _lazy_exports
from ._xla_flags import installed_jaxlib as _installed_jaxlib
from ._xla_flags import tuned_xla_flags as _tuned_xla_flags

if (_flags := _tuned_xla_flags(_os.environ, _installed_jaxlib())) is not None:
    _os.environ["XLA_FLAGS"] = _flags

try:
    __version__ = _version("voldist_jax")
except _PackageNotFoundError:  # run from a source tree that is not installed
    __version__ = "0+unknown"

_SUBPACKAGES = ("core", "geometry", "optim", "parametrization", "app", "experiments")

if TYPE_CHECKING:  # the public API, for type checkers and documentation tools; at run time see __getattr__
    from ._errors import ConfigError as ConfigError
    from ._errors import MapError as MapError
    from ._errors import MeshError as MeshError
    from ._errors import MeshFormatError as MeshFormatError
    from ._errors import SurfaceError as SurfaceError
    from ._errors import VoldistError as VoldistError
    from .core import ENERGIES as ENERGIES
    from .core import SIGMA_METHODS as SIGMA_METHODS
    from .core import SUMMARY_KEYS as SUMMARY_KEYS
    from .core import EnergyParams as EnergyParams
    from .core import Measurement as Measurement
    from .core import OrientationNotice as OrientationNotice
    from .core import RestGeometry as RestGeometry
    from .core import TetMesh as TetMesh
    from .core import barycentric_gradients as barycentric_gradients
    from .core import batched_energy as batched_energy
    from .core import batched_fields as batched_fields
    from .core import cell_average as cell_average
    from .core import condition_number as condition_number
    from .core import determinant as determinant
    from .core import distortion_fields as distortion_fields
    from .core import element_energies as element_energies
    from .core import face_area_normals as face_area_normals
    from .core import get_energy as get_energy
    from .core import is_inverted as is_inverted
    from .core import k_bounded_qi_dilatation as k_bounded_qi_dilatation
    from .core import k_factor as k_factor
    from .core import lift as lift
    from .core import mapped_jacobians as mapped_jacobians
    from .core import measure as measure
    from .core import one_tet as one_tet
    from .core import percentiles as percentiles
    from .core import qc_dilatation as qc_dilatation
    from .core import qi_dilatation as qi_dilatation
    from .core import rest_geometry as rest_geometry
    from .core import sampled_singular_values as sampled_singular_values
    from .core import shard_rest_geometry as shard_rest_geometry
    from .core import signed_volumes as signed_volumes
    from .core import singular_values as singular_values
    from .core import smallest_enclosing_sphere as smallest_enclosing_sphere
    from .core import smooth_max as smooth_max
    from .core import sphere_directions as sphere_directions
    from .core import summarize as summarize
    from .core import tet_energy as tet_energy
    from .core import tet_jacobians as tet_jacobians
    from .core import tet_jacobians_dsdm as tet_jacobians_dsdm
    from .core import vertex_average as vertex_average
    from .core import vertex_energy as vertex_energy
    from .core import vertex_jacobians as vertex_jacobians
    from .core import vertex_jacobians_from_points as vertex_jacobians_from_points
    from .core import volume_ratios as volume_ratios
    from .geometry import RadialMapReport as RadialMapReport
    from .geometry import affine_map as affine_map
    from .geometry import ball_map as ball_map
    from .geometry import cube_ball_map as cube_ball_map
    from .geometry import cube_cylinder_map as cube_cylinder_map
    from .geometry import cube_mesh as cube_mesh
    from .geometry import cylinder_map as cylinder_map
    from .geometry import mesh_from_surface_file as mesh_from_surface_file
    from .geometry import mobius_map as mobius_map
    from .geometry import pinned_vertices as pinned_vertices
    from .geometry import read_mesh as read_mesh
    from .geometry import read_pair as read_pair
    from .geometry import refine_all_boundary_tets as refine_all_boundary_tets
    from .geometry import tetrahedralize as tetrahedralize
    from .geometry import wave_mesh as wave_mesh
    from .geometry import wave_radius as wave_radius
    from .geometry import wave_surface as wave_surface
    from .geometry import write_mesh as write_mesh
    from .optim import SOLVERS as SOLVERS
    from .optim import FlipAvoidingBacktracking as FlipAvoidingBacktracking
    from .optim import OptimizeOptions as OptimizeOptions
    from .optim import OptimizeResult as OptimizeResult
    from .optim import max_feasible_step as max_feasible_step
    from .optim import optimize_map as optimize_map
    from .optim import untangle_map as untangle_map
    from .optim.untangle import SphereRepair as SphereRepair
    from .optim.untangle import untangle_boundary_on_sphere as untangle_boundary_on_sphere
    from .parametrization import BallMap as BallMap
    from .parametrization import BetweenOptions as BetweenOptions
    from .parametrization import BetweenResult as BetweenResult
    from .parametrization import ParametrizeOptions as ParametrizeOptions
    from .parametrization import ParametrizeResult as ParametrizeResult
    from .parametrization import map_between as map_between
    from .parametrization import parametrize as parametrize
    from .parametrization import shape_descriptors as shape_descriptors
__getattr__, __dir__ = _lazy_exports(__name__, __file__, submodules=_SUBPACKAGES)
del TYPE_CHECKING
