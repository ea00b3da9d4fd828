"""voldist_jax — volumetric distortion (qc/qi dilatations) of maps between tet meshes, in JAX.

Data flow: mesh (:mod:`_mesh`, :mod:`_io`) → map (:mod:`_maps`) → Jacobians (:mod:`_jacobian`,
Eq. 14–15) → σ (:mod:`_singular`, Eq. 16) → dilatations (:mod:`_dilatation`, Eq. 7–9, 20–21)
→ statistics (:mod:`_stats`, Eq. 11–12, 26–27) → energies (:mod:`_energies`) → optimizer
(:mod:`_optimize`) → files and plots.

Library functions compute in the dtype of their inputs. For float64 call
``jax.config.update("jax_enable_x64", True)`` before creating arrays (the CLI does).

Importing the package sets ``PJRT_NPROC`` (XLA's CPU thread-pool size) to at least 8 unless it
or ``NPROC`` is already set. jaxlib 0.10.2 runs each batched LAPACK call (SVD, LU, eigenvalues) on that pool
and blocks a pool thread until its batch chunks finish on the same pool; on a 2-core machine two
such calls running at once (the +inf guard's and the energy's SVD, say) take both threads and
wait for each other forever. A larger pool leaves threads for the chunks. It only takes effect
if JAX's CPU backend has not started yet.
"""

import os as _os

if "PJRT_NPROC" not in _os.environ and "NPROC" not in _os.environ:  # a user's own setting wins
    _os.environ["PJRT_NPROC"] = str(max(8, _os.cpu_count() or 1))

from ._errors import ConfigError, MapError, MeshError, MeshFormatError, SurfaceError, VoldistError
from ._mesh import OrientationNotice, TetMesh, one_tet, signed_volumes
from ._io import read_mesh, read_pair, read_raw, write_mesh
from ._jacobian import (
    RestGeometry,
    barycentric_gradients,
    face_area_normals,
    mapped_jacobians,
    rest_geometry,
    tet_jacobians,
    tet_jacobians_dsdm,
    vertex_average,
    vertex_jacobians,
    volume_ratios,
)
from ._singular import sampled_singular_values, singular_values, sphere_directions
from ._dilatation import condition_number, k_bounded_qi_dilatation, k_factor, qc_dilatation, qi_dilatation
from ._stats import (
    SUMMARY_KEYS,
    Measurement,
    bounding_sphere,
    cell_average,
    distortion_fields,
    is_inverted,
    measure,
    summarize,
)
from ._energies import ENERGIES, EnergyParams, element_energies, get_energy, lift, smooth_max, tet_energy, vertex_energy
from ._flips import max_feasible_step
from ._optimize import (
    SOLVERS,
    FlipAvoidingBacktracking,
    OptimizeResult,
    optimize_map,
    pinned_vertices,
    refine_all_boundary_tets,
    split_all_boundary_tets,
    untangle,
)
from ._sphere import SphereRepair, untangle_boundary_on_sphere
from ._domains import cube_mesh, mesh_from_surface_file, tetrahedralize, wave_mesh, wave_radius, wave_surface
from ._maps import (
    RadialMapReport,
    affine_map,
    ball_map,
    cube_ball_map,
    cube_cylinder_map,
    cylinder_map,
    mobius_map,
)

__all__ = [name for name in dir() if not name.startswith("_")]
__version__ = "0.1.0"
