"""Surface repair and a topology-keeping surface → tet mesh path.

* :func:`repair_surface` — merge vertices by position, drop degenerate and duplicate faces, then
  MeshFix (Attene 2010, "A lightweight approach to repairing digitized polygon meshes", via
  ``pymeshfix``) removes self-intersections, fills holes and keeps the largest component. The
  report gives counts before/after and the symmetric Hausdorff distance between input and output.
* :func:`tetrahedralize_keeping_topology` — pytetwild (fTetWild, Hu et al. 2020) first; its
  envelope may fuse parts of the surface that come closer than ε (the Sumner cat's touching
  paws), which changes the boundary's genus. If the tet mesh boundary is not one closed genus-0
  manifold, fall back to TetGen (Si 2015, constrained Delaunay, surface preserving) via ``tetgen``.
* :func:`simplify_surface` — quadric edge collapse (Garland & Heckbert 1997, via ``fast-simplification``)
  then :func:`repair_surface` again. TetGen keeps every surface triangle, so its tet count has a floor
  (about 1.8 tets per triangle on the Sumner poses); :func:`mesh_surface_keeping_topology` simplifies
  the surface when that floor is above a ``target_tets``.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .._errors import MeshError, SurfaceError
from ..core import TetMesh
from ._surfaces import NO_PYTETWILD, pytetwild_available, run_tetgen, tetrahedralize
from ._topology import SurfaceTopology, check_ball_topology, surface_topology


@dataclasses.dataclass
class RepairReport:
    """What :func:`repair_surface` changed.

    **Fields:**

    - `n_vertices_before`, `n_faces_before`: the input's counts.
    - `n_vertices_merged`: vertices removed by merging by position.
    - `n_faces_dropped`: degenerate and duplicate faces removed before MeshFix.
    - `n_vertices_after`, `n_faces_after`: the output's counts.
    - `topology_before`, `topology_after`: :meth:`SurfaceTopology.describe` of the input and the output.
    - `hausdorff`: the symmetric Hausdorff distance between input and output (:func:`hausdorff`), absolute.
    - `hausdorff_rel`: the same divided by the input's bounding-box diagonal.
    - `hausdorff_method`: how the distance was estimated, in words.
    - `seconds`: the wall time of the repair.
    """

    n_vertices_before: int
    n_faces_before: int
    n_vertices_merged: int  # vertices removed by merging by position
    n_faces_dropped: int  # degenerate + duplicate faces removed before MeshFix
    n_vertices_after: int
    n_faces_after: int
    topology_before: str
    topology_after: str
    hausdorff: float  # symmetric, absolute
    hausdorff_rel: float  # divided by the input's bounding-box diagonal
    hausdorff_method: str
    seconds: float

    def __str__(self) -> str:
        return (
            f"repair: {self.n_vertices_before} v / {self.n_faces_before} f → {self.n_vertices_after} v / "
            f"{self.n_faces_after} f ({self.n_vertices_merged} vertices merged, {self.n_faces_dropped} faces "
            f"dropped before MeshFix); Hausdorff {self.hausdorff_rel:.2e} of the bbox diagonal "
            f"({self.hausdorff_method}); {self.seconds:.1f} s"
        )


def merge_by_position(vertices, faces, tol: float = 1e-9):
    """Merge vertices closer than ``tol`` × bbox diagonal (grid snapping), drop degenerate and duplicate faces.

    Returns ``(vertices, faces, n_merged, n_dropped)``. Unreferenced vertices are removed.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int.
    - `tol`: the snapping grid's step, a fraction of the bounding-box diagonal.

    **Returns:** `(vertices, faces, n_merged, n_dropped)`: vertices of shape `(n', 3)`, float64, faces of
    shape `(f', 3)`, int64 (in input order), and the numbers of merged vertices and dropped faces, ints.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    diag = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0
    q = np.round((v - v.min(0)) / (tol * diag)).astype(np.int64)
    _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
    f2 = inv.ravel()[f]
    good = (f2[:, 0] != f2[:, 1]) & (f2[:, 1] != f2[:, 2]) & (f2[:, 0] != f2[:, 2])
    f2 = f2[good]
    _, keep = np.unique(np.sort(f2, axis=1), axis=0, return_index=True)
    f2 = f2[np.sort(keep)]
    used = np.unique(f2)
    remap = -np.ones(len(first), np.int64)
    remap[used] = np.arange(used.size)
    return v[first][used], remap[f2], len(v) - len(first), len(f) - len(f2)


def _sample_surface(v, f, n, seed=0):
    import trimesh

    m = trimesh.Trimesh(v, f, process=False)
    pts, _ = trimesh.sample.sample_surface(m, n, seed=seed)
    return np.vstack([pts, v]), m


def hausdorff(v1, f1, v2, f2, n_samples: int = 20000) -> tuple[float, str]:
    """Symmetric Hausdorff distance estimate: max over sampled points (area samples + vertices) of each
    surface of the exact point-to-triangle distance to the other (libigl ``point_mesh_squared_distance``, AABB).

    **Arguments:**

    - `v1`, `f1`: the first surface: vertices of shape `(n1, 3)`, float, triangles of shape `(f1, 3)`, int.
    - `v2`, `f2`: the second surface, likewise.
    - `n_samples`: area samples per surface (seeded: the estimate is repeatable).

    **Returns:** `(distance, method)`: the estimate, a Python float (in the surfaces' units), and how it
    was made, in words.
    """
    import igl

    def one_way(va, fa, vb, fb):
        p, _ = _sample_surface(va, fa, n_samples)
        d2 = igl.point_mesh_squared_distance(p, np.asarray(vb, np.float64), np.asarray(fb, np.int64))[0]
        return float(np.sqrt(np.max(d2)))

    h = max(one_way(v1, f1, v2, f2), one_way(v2, f2, v1, f1))
    return h, f"{n_samples} area samples + vertices each way, exact distance to the other surface (igl AABB)"


def repair_surface(vertices, faces, *, tol: float = 1e-9, n_samples: int = 20000, name: str = "surface"):
    """Merge by position, drop degenerate/duplicate faces, MeshFix (self-intersections, holes, small parts).

    Returns ``(vertices, faces, RepairReport)``; faces are outward oriented (positive volume).
    Raises :class:`SurfaceError` if MeshFix leaves no surface.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int.
    - `tol`: as :func:`merge_by_position`.
    - `n_samples`: as :func:`hausdorff`.
    - `name`: what the message calls the surface.

    **Returns:** `(vertices, faces, report)`: vertices of shape `(n', 3)`, float64, faces of shape `(f', 3)`,
    int64, and a :class:`RepairReport`.
    """
    import pymeshfix

    t0 = time.perf_counter()
    v0 = np.asarray(vertices, dtype=np.float64)
    f0 = np.asarray(faces, dtype=np.int64)
    topo0 = surface_topology(f0, len(v0)).describe()
    v1, f1, n_merged, n_dropped = merge_by_position(v0, f0, tol)
    mf = pymeshfix.MeshFix(v1, f1.astype(np.int32))
    mf.repair()
    v2 = np.asarray(mf.points, dtype=np.float64)
    f2 = np.asarray(mf.faces, dtype=np.int64).reshape(-1, 3)
    if len(f2) == 0:
        raise SurfaceError(f"{name}: MeshFix removed every face (input {len(v0)} v / {len(f0)} f: {topo0})")
    p = v2[f2]
    if np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() < 0:
        f2 = f2[:, [0, 2, 1]]
    h, how = hausdorff(v0, f0, v2, f2, n_samples)
    diag = float(np.linalg.norm(np.ptp(v0, axis=0)))
    rep = RepairReport(
        len(v0),
        len(f0),
        n_merged,
        n_dropped,
        len(v2),
        len(f2),
        topo0,
        surface_topology(f2, len(v2)).describe(),
        h,
        h / diag,
        how,
        time.perf_counter() - t0,
    )
    return v2, f2, rep


def simplify_surface(vertices, faces, n_faces: int, *, n_samples: int = 20000, name: str = "surface"):
    """Quadric edge-collapse decimation to about ``n_faces`` triangles, then :func:`repair_surface` (edge
    collapses can make a thin part intersect itself). Returns ``(vertices, faces, note)``, ``note`` saying
    the face counts and the symmetric Hausdorff distance to the input, relative to its bbox diagonal.
    Raises :class:`SurfaceError` if the result is not one closed genus-0 manifold.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int.
    - `n_faces`: about how many triangles to keep; at least `f` returns the input unchanged (`note` "").
    - `n_samples`: as :func:`hausdorff`.
    - `name`: what messages call the surface.

    **Returns:** `(vertices, faces, note)`: vertices of shape `(n', 3)`, float64, faces of shape `(f', 3)`,
    int64, and the note, a ``str``.

    >>> import trimesh
    >>> s = trimesh.creation.icosphere(4)
    >>> v, f, note = simplify_surface(s.vertices, s.faces, 1000)
    >>> 900 <= len(f) <= 1000
    True
    """
    import fast_simplification

    v0 = np.asarray(vertices, np.float64)
    f0 = np.asarray(faces, np.int64)
    if n_faces >= len(f0):
        return v0, f0, ""
    # agg 3, not the default 7: on the Sumner lion-01 (7,928 faces → 2,000–3,000), agg 7 made non-manifold
    # edges that MeshFix then cut away with a leg (Hausdorff 6.7% of the diagonal); agg 3 kept it (0.8–0.9%)
    v1, f1 = fast_simplification.simplify(v0, f0.astype(np.int32), target_count=int(n_faces), agg=3)
    v2, f2, _ = repair_surface(v1, f1, n_samples=n_samples, name=name)
    check_ball_topology(f2, f"{name} (simplified to {len(f2)} faces)")
    h, _ = hausdorff(v0, f0, v2, f2, n_samples)
    diag = float(np.linalg.norm(np.ptp(v0, axis=0)))
    return v2, f2, f"simplified {len(f0)} → {len(f2)} faces (quadric), Hausdorff {h / diag:.2e} of the bbox diagonal"


# ============================================================================ tetrahedralization
@dataclasses.dataclass
class TetReport:
    """What :func:`tetrahedralize_keeping_topology` did.

    **Fields:**

    - `mesher`: the mesher whose result was taken, ``"pytetwild"`` or ``"tetgen"``.
    - `reason`: why that result was taken, in words.
    - `surface_topology`: :meth:`SurfaceTopology.describe` of the input surface.
    - `boundary_topology`: the same of the returned tet mesh's boundary.
    - `attempts`: ``(mesher, outcome)`` pairs of strings, one per try, in order.
    - `n_tets`: tets of the returned mesh.
    - `seconds`: the wall time of the meshing.
    - `simplified`: what :func:`simplify_surface` did before meshing (``""`` if nothing).
    """

    mesher: str  # "pytetwild" or "tetgen"
    reason: str  # why that mesher's result was taken
    surface_topology: str
    boundary_topology: str  # of the returned tet mesh
    attempts: list  # (mesher, outcome) per try
    n_tets: int
    seconds: float
    simplified: str = ""  # what simplify_surface did before meshing ("" if nothing)

    def __str__(self) -> str:
        extra = f"; surface {self.simplified}" if self.simplified else ""
        return f"{self.mesher}: {self.n_tets} tets ({self.reason}){extra}; {self.seconds:.1f} s"


def run_pytetwild(vertices, faces, edge_length: float, epsilon: float = 1e-3):
    """pytetwild (fTetWild, through the project's cached :func:`~._surfaces.tetrahedralize`); positive tets.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int (not checked here).
    - `edge_length`: the target edge length, a fraction of the bounding-box diagonal.
    - `epsilon`: pytetwild's envelope size, a fraction of the diagonal.

    **Returns:** `(points, tets)`: points of shape `(m, 3)`, float64, tets of shape `(t, 4)`, int64,
    positively oriented.
    """
    m = tetrahedralize((vertices, faces), edge_length=edge_length, epsilon=epsilon, check=False)
    return m.points, m.tets


def _boundary_ok(points, tets, name) -> tuple[TetMesh | None, SurfaceTopology | None, str]:
    try:
        mesh = TetMesh(points, tets, name=name)
    except MeshError as e:
        return None, None, f"not a valid tet mesh ({e})"
    topo = surface_topology(mesh.boundary_faces, mesh.n_vertices)
    if not topo.is_sphere:
        return mesh, topo, f"boundary not a sphere: {topo.describe()}"
    return mesh, topo, "boundary is one closed genus-0 manifold"


def tetrahedralize_keeping_topology(
    vertices,
    faces,
    edge_length: float = 0.04,
    *,
    epsilon: float = 1e-3,
    meshers=("pytetwild", "tetgen"),
    name: str = "surface",
):
    """A tet mesh of a closed genus-0 surface whose boundary is again one closed genus-0 manifold.

    ``edge_length`` is the target edge length as a fraction of the bounding-box diagonal. Tries the
    ``meshers`` in order (pytetwild, then TetGen with a tet volume bound for a similar tet count)
    and returns ``(TetMesh, TetReport)`` from the first whose boundary topology matches. Raises
    :class:`SurfaceError` if the input surface is not genus 0, and :class:`MeshError` naming every
    attempt's outcome if none matches.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int; one closed genus-0 manifold.
    - `edge_length`: as above.
    - `epsilon`: pytetwild's envelope size, a fraction of the diagonal.
    - `meshers`: the meshers to try, in order, from ``"pytetwild"`` and ``"tetgen"``.
    - `name`: the mesh's name (and the messages').

    **Returns:** `(mesh, report)`: a :class:`TetMesh` (points float64, tets int64) and a :class:`TetReport`.
    """
    t0 = time.perf_counter()
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    stopo = check_ball_topology(f, name)
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    attempts = []
    for mesher in meshers:
        if mesher == "pytetwild" and not pytetwild_available():
            attempts.append((mesher, f"skipped: {NO_PYTETWILD}"))  # the report names the fallback
            continue
        try:
            if mesher == "pytetwild":
                pts, tets = run_pytetwild(v, f, edge_length, epsilon)
            elif mesher == "tetgen":
                pts, tets = run_tetgen(v, f, edge_length * diag)
            else:
                raise MeshError(f"unknown mesher {mesher!r} (use 'pytetwild' or 'tetgen')")
            mesh, topo, outcome = _boundary_ok(pts, tets, name)
        except (MeshError, RuntimeError) as e:
            attempts.append((mesher, f"failed: {e}"))
            continue
        attempts.append((mesher, f"{len(tets)} tets, {outcome}"))
        if mesh is not None and topo is not None and topo.is_sphere:
            reason = outcome if len(attempts) == 1 else "; ".join(f"{m}: {o}" for m, o in attempts)
            return mesh, TetReport(
                mesher, reason, stopo.describe(), topo.describe(), attempts, mesh.n_tets, time.perf_counter() - t0
            )
    raise MeshError(
        f"{name}: no mesher kept the surface's genus-0 topology: " + "; ".join(f"{m}: {o}" for m, o in attempts)
    )


def _tetgen_to_target(
    v, f, target: int, edge_length: float, tolerance: float, max_tries: int, name: str, floor_share: float = 0.8
):
    """TetGen to ``target`` tets (± ``tolerance``): ``(mesh, report, note)``, the first try within the
    tolerance, else the closest one (its report's ``reason`` says so).

    TetGen keeps every surface triangle, so the surface sets a floor: the tets it makes with no volume
    bound. While that floor is above ``floor_share`` of the target, the surface is simplified toward
    ``floor_share − 0.1`` of it (:func:`simplify_surface`, at most 4 times; a target that would need
    fewer than 100 faces is refused with :class:`MeshError`). The count then follows
    the volume bound's edge h as n(h) ≈ floor + c h⁻³, and h is set from that model after each try.
    """
    vs, fs, note = v, f, ""
    for i in range(5):
        floor = len(run_tetgen(vs, fs, None)[1])
        if floor <= floor_share * target or i == 4:
            break
        n_faces = int(len(fs) * (floor_share - 0.1) * target / floor)
        if n_faces < 100:
            raise MeshError(
                f"{name}: {target} tets is too few for TetGen on this surface (it keeps every triangle: "
                f"{floor} tets from {len(fs)} faces, and fewer than 100 faces would be needed)"
            )
        vs, fs, note = simplify_surface(v, f, n_faces, name=name)
    best, failed = None, []
    for _ in range(max_tries + 4):  # TetGen is fast, and its count jumps by ±10% with the bound
        try:
            mesh, trep = tetrahedralize_keeping_topology(
                vs, fs, edge_length=edge_length, meshers=("tetgen",), name=name
            )
        except MeshError as e:
            failed.append(str(e))
            edge_length *= 1.1
            continue
        if abs(mesh.n_tets / target - 1.0) <= tolerance:
            return mesh, trep, note
        if best is None or abs(mesh.n_tets / target - 1.0) < abs(best[0].n_tets / target - 1.0):
            best = (mesh, trep, note)
        extra = mesh.n_tets - floor
        if extra <= 0 or target <= floor:
            edge_length *= 0.7 if mesh.n_tets < target else 1.5
        else:
            edge_length *= (extra / (target - floor)) ** (1.0 / 3.0)
    if best is None:
        raise MeshError(f"{name}: TetGen failed on every try: {'; '.join(failed[:3])}")
    mesh, trep, note = best
    trep.reason += f"; {mesh.n_tets} tets is the closest try to the target {target}"
    return mesh, trep, note


def mesh_surface_keeping_topology(
    path,
    edge_length: float = 0.05,
    repair: bool = True,
    target_tets: int | None = None,
    tolerance: float = 0.05,
    max_tries: int = 8,
    meshers=("pytetwild", "tetgen"),
):
    """The topology-keeping path from a surface file to a tet mesh of its volume.

    1. read the surface; 2. repair it (:func:`repair_surface`: merge by position, drop degenerate
    and duplicate faces, MeshFix) unless ``repair=False``; 3. check that it is one closed genus-0
    manifold; 4. tetrahedralize it and check that the volume's boundary has the same topology,
    falling back from pytetwild to TetGen (:func:`tetrahedralize_keeping_topology`).
    With ``target_tets``, the volume is meshed again until the count is within ``tolerance`` of the
    target, so that shapes compared with each other share a resolution: the edge length is rescaled
    by (tets / target)^(1/3) (at most ``max_tries`` meshings); once TetGen meshes it,
    :func:`_tetgen_to_target` takes over (it simplifies the surface where TetGen, which keeps every
    surface triangle, cannot go as coarse as the target, the report saying so with the Hausdorff
    distance; then at most ``max_tries + 4`` TetGen runs, fast). If no try is within the tolerance,
    the report's ``reason`` says which count was reached. A simplified surface is repaired again
    even with ``repair=False``. Returns ``(TetMesh, RepairReport | None, TetReport)``.

    **Arguments:**

    - `path`: the surface file, a ``str`` or ``os.PathLike`` (read by :func:`read_surface`).
    - `edge_length`: the (first) target edge length, a fraction of the bounding-box diagonal.
    - `repair`: run :func:`repair_surface` first.
    - `target_tets`: the tet count to aim at, an int ≥ 1; `None` to mesh once.
    - `tolerance`: the accepted relative deviation from `target_tets`.
    - `max_tries`: the most meshings while aiming at `target_tets`.
    - `meshers`: as :func:`tetrahedralize_keeping_topology`.

    **Returns:** `(mesh, repair_report, report)`: a :class:`TetMesh` (points float64, tets int64), the
    :class:`RepairReport` (`None` with ``repair=False``) and the :class:`TetReport`.

    **Raises:** :class:`MeshError` for a bad `target_tets` or when no mesher keeps the topology;
    :class:`SurfaceError` for an unreadable surface or one that is not genus 0.
    """
    if target_tets is not None and not (isinstance(target_tets, (int, np.integer)) and target_tets >= 1):
        raise MeshError(f"target_tets must be an integer >= 1 or None, got {target_tets!r}")
    from pathlib import Path

    from ._surfaces import read_surface

    s = read_surface(path)
    name = Path(path).name
    v, f = np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64)
    rep = None
    if repair:
        v, f, rep = repair_surface(v, f, name=name)
    mesh, trep = tetrahedralize_keeping_topology(v, f, edge_length=edge_length, meshers=meshers, name=name)
    note = ""
    for _ in range(max_tries - 1):
        if target_tets is None or abs(mesh.n_tets / target_tets - 1.0) <= tolerance:
            break
        if trep.mesher == "tetgen":
            mesh, trep, note = _tetgen_to_target(v, f, target_tets, edge_length, tolerance, max_tries, name)
            break
        edge_length *= (mesh.n_tets / target_tets) ** (1.0 / 3.0)
        mesh, trep = tetrahedralize_keeping_topology(v, f, edge_length=edge_length, meshers=meshers, name=name)
    if target_tets is not None and trep.mesher != "tetgen" and abs(mesh.n_tets / target_tets - 1.0) > tolerance:
        trep.reason += f"; {mesh.n_tets} tets after {max_tries} tries, target {target_tets}"
    trep.simplified = note
    return mesh, rep, trep
