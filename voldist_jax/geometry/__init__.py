"""Layer 2, geometry: mesh files (io), domains (cube, wave Eq. 25/29, tetrahedralization of surfaces),
maps (radial ball/cylinder Eq. 22–24, cube, affine, Möbius), ray casting, surface topology and repair, and
mesh surgery (refinement), random genus-0 test shapes.

Imports only from :mod:`voldist_jax.core`.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from ._domains import DEFAULT_POLE_CAP as DEFAULT_POLE_CAP
    from ._domains import builtin_wave as builtin_wave
    from ._domains import cube_mesh as cube_mesh
    from ._domains import spherical_angles as spherical_angles
    from ._domains import wave_mesh as wave_mesh
    from ._domains import wave_radius as wave_radius
    from ._domains import wave_surface as wave_surface
    from ._io import MESHIO_TET_EXTS as MESHIO_TET_EXTS
    from ._io import SURFACE_EXTS as SURFACE_EXTS
    from ._io import WRITE_EXTS as WRITE_EXTS
    from ._io import RawMesh as RawMesh
    from ._io import atomic_path as atomic_path
    from ._io import fields_for_vtu as fields_for_vtu
    from ._io import read_mesh as read_mesh
    from ._io import read_pair as read_pair
    from ._io import read_raw as read_raw
    from ._io import read_vertex_ids as read_vertex_ids
    from ._io import temp_beside as temp_beside
    from ._io import write_mesh as write_mesh
    from ._io import write_text as write_text
    from ._maps import CENTER_TOL as CENTER_TOL
    from ._maps import RadialMapReport as RadialMapReport
    from ._maps import affine_map as affine_map
    from ._maps import ball_map as ball_map
    from ._maps import check_center_inside as check_center_inside
    from ._maps import cube_ball_map as cube_ball_map
    from ._maps import cube_cylinder_map as cube_cylinder_map
    from ._maps import cylinder_map as cylinder_map
    from ._maps import mobius_map as mobius_map
    from ._maps import resolve_center as resolve_center
    from ._random_shapes import SHAPE_FAMILIES as SHAPE_FAMILIES
    from ._random_shapes import RandomShape as RandomShape
    from ._random_shapes import random_limb_shape as random_limb_shape
    from ._raycast import ExactIntersector as ExactIntersector
    from ._raycast import boundary_radius as boundary_radius
    from ._refine import boundary_chords as boundary_chords
    from ._refine import pinned_vertices as pinned_vertices
    from ._refine import refine_all_boundary_tets as refine_all_boundary_tets
    from ._refine import refine_around as refine_around
    from ._refine import split_boundary_chords as split_boundary_chords
    from ._refine import split_edges as split_edges
    from ._surface_repair import RepairReport as RepairReport
    from ._surface_repair import TetReport as TetReport
    from ._surface_repair import hausdorff as hausdorff
    from ._surface_repair import merge_by_position as merge_by_position
    from ._surface_repair import mesh_surface_keeping_topology as mesh_surface_keeping_topology
    from ._surface_repair import repair_surface as repair_surface
    from ._surface_repair import run_pytetwild as run_pytetwild
    from ._surface_repair import simplify_surface as simplify_surface
    from ._surface_repair import tetrahedralize_keeping_topology as tetrahedralize_keeping_topology
    from ._surfaces import CACHE_FORMAT as CACHE_FORMAT
    from ._surfaces import NO_PYTETWILD as NO_PYTETWILD
    from ._surfaces import cache_dir as cache_dir
    from ._surfaces import cache_key as cache_key
    from ._surfaces import check_surface as check_surface
    from ._surfaces import mesh_from_surface_file as mesh_from_surface_file
    from ._surfaces import pytetwild_available as pytetwild_available
    from ._surfaces import read_surface as read_surface
    from ._surfaces import run_tetgen as run_tetgen
    from ._surfaces import surface_defects as surface_defects
    from ._surfaces import tetrahedralize as tetrahedralize
    from ._topology import EdgeTable as EdgeTable
    from ._topology import FaceOrientation as FaceOrientation
    from ._topology import SurfaceTopology as SurfaceTopology
    from ._topology import check_ball_topology as check_ball_topology
    from ._topology import edge_table as edge_table
    from ._topology import face_orientation as face_orientation
    from ._topology import surface_topology as surface_topology

__getattr__, __dir__ = lazy_exports(__name__, __file__)
del TYPE_CHECKING, lazy_exports
