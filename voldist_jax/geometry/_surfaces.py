"""Closed triangle surfaces → tet meshes: checks, reading, pytetwild (fTetWild) and its disk cache.

* :func:`surface_defects`, :func:`check_surface` — what keeps a surface from bounding a volume;
* :func:`read_surface` — .obj .off .stl .ply through trimesh, vertices merged by position;
* :func:`tetrahedralize`, :func:`mesh_from_surface_file` — pytetwild, checked first and cached on
  disk (pytetwild is slow and not deterministic; the cache makes experiments repeat exactly).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from .._errors import MeshError, SurfaceError, VoldistError, first_indices
from ..core import TetMesh, signed_volumes
from ._topology import edge_table, face_orientation

logger = logging.getLogger("voldist_jax")

#: The version tag of the tet-mesh cache, hashed into every :func:`cache_key` (a new tag: a fresh cache).
CACHE_FORMAT = "voldist-tetwild-cache-v1"


def surface_defects(vertices, faces) -> dict:
    """Counts (and first examples) of what keeps a triangle surface from bounding a volume.

    Keys: ``degenerate_faces`` (a repeated vertex), ``boundary_edges`` (one face: not
    watertight), ``nonmanifold_edges`` (more than two faces), ``inconsistent_edges`` (two faces
    that traverse the edge in the same direction: orientation flips), ``flipped_faces`` (the faces
    oriented against their neighbours, :func:`~voldist_jax.geometry.face_orientation`), each a ``(count,
    first_edges_or_faces)`` pair, and ``signed_volume`` (``Σ p0 · (p1 × p2) / 6`` over the faces). The
    edge facts come from the same :func:`~voldist_jax.geometry.edge_table` as
    :func:`~voldist_jax.geometry.surface_topology`'s.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int.

    **Returns:** a dict of the keys above; edges as ``[a, b]`` vertex pairs, faces as indices into `faces`.

    >>> d = surface_defects([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    >>> d["boundary_edges"], d["flipped_faces"], round(d["signed_volume"], 6)
    ((0, []), (0, []), 0.166667)
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    kept = np.flatnonzero(~degenerate)
    table = edge_table(f[kept])
    uniq, counts = table.edges, table.counts
    orient = face_orientation(f[kept], table)
    out: dict = {"degenerate_faces": (int(degenerate.sum()), np.flatnonzero(degenerate)[:5].tolist())}
    out["boundary_edges"] = (int((counts == 1).sum()), uniq[counts == 1][:5].tolist())
    out["nonmanifold_edges"] = (int((counts > 2).sum()), uniq[counts > 2][:5].tolist())
    out["inconsistent_edges"] = (orient.inconsistent_edges.size, uniq[orient.inconsistent_edges][:5].tolist())
    out["flipped_faces"] = (orient.flipped_faces.size, kept[orient.flipped_faces][:5].tolist())
    p = v[f[~degenerate]]
    out["signed_volume"] = float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)
    return out


def check_surface(vertices, faces, name: str = "surface") -> None:
    """Raise :class:`SurfaceError` unless the triangles form a closed, manifold, consistently oriented surface.

    The message names every defect with its count and first examples (vertex pairs of edges), e.g.
    ``camel-gallop-02.off: not a closed 2-manifold: 1 non-manifold edges (in > 2 faces), first [[..]]``.
    An inward (consistently negative) orientation is accepted: pytetwild does not need it outward.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int, f ≥ 1.
    - `name`: what the message calls the surface.

    **Returns:** `None`.

    **Raises:** :class:`SurfaceError` for bad shapes, non-finite vertices, out-of-range ids, any defect of
    :func:`surface_defects`, or zero enclosed volume.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise SurfaceError(f"{name}: need (n, 3) vertices and (f, 3) triangles, got {v.shape} and {f.shape}")
    if not np.isfinite(v).all():
        bad = ~np.isfinite(v).all(axis=1)
        raise SurfaceError(f"{name}: {int(bad.sum())} vertices have NaN/inf coordinates, first {first_indices(bad)}")
    if f.min() < 0 or f.max() >= len(v):
        raise SurfaceError(f"{name}: face indices run {f.min()}..{f.max()}, but there are {len(v)} vertices")
    d = surface_defects(v, f)
    problems = []
    labels = {
        "degenerate_faces": "degenerate faces (repeated vertex), first faces",
        "boundary_edges": "boundary edges (in 1 face: not watertight), first",
        "nonmanifold_edges": "non-manifold edges (in > 2 faces), first",
        "inconsistent_edges": "edges whose two faces disagree in orientation, first",
        "flipped_faces": "faces oriented against their neighbours, first faces",
    }
    for key, label in labels.items():
        count, first = d[key]
        if count:
            problems.append(f"{count} {label} {first}")
    if problems:
        raise SurfaceError(f"{name}: not a closed, consistently oriented 2-manifold: " + "; ".join(problems))
    if d["signed_volume"] == 0.0:
        raise SurfaceError(f"{name}: encloses zero volume")


def read_surface(path):
    """Read a triangle surface (.obj .off .stl .ply ...) with trimesh; coincident vertices merged.

    Returns a :class:`trimesh.Trimesh`. Faces are kept exactly as in the file (no repair), so
    :func:`check_surface` sees the file's real defects.

    **Arguments:**

    - `path`: the file, a ``str`` or ``os.PathLike``, in a format trimesh reads.

    **Returns:** a :class:`trimesh.Trimesh` (vertices float64, unique; faces int64), unprocessed.

    **Raises:** ``FileNotFoundError`` if `path` does not exist; :class:`SurfaceError` if trimesh cannot read
    it or it holds no triangles.
    """
    import trimesh

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"surface file not found: {p}")
    try:
        m = trimesh.load(str(p), process=False, force="mesh")
    except Exception as e:  # trimesh raises many types; report the file and the cause
        raise SurfaceError(f"{p}: trimesh could not read it ({type(e).__name__}: {e})") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise SurfaceError(f"{p}: no triangles found (got {type(m).__name__})")
    # Merge exactly coincident vertices only (texture seams in .obj); never drop faces.
    v, inv = np.unique(np.asarray(m.vertices, dtype=np.float64), axis=0, return_inverse=True)
    return trimesh.Trimesh(v, inv.ravel()[np.asarray(m.faces)], process=False)


# ---------------------------------------------------------------------------- cache
def cache_dir() -> Path:
    """The tet-mesh cache folder: ``$VOLDIST_CACHE`` or ``~/.cache/voldist_jax``.

    **Returns:** the folder, a ``pathlib.Path`` (not created here).
    """
    return Path(os.environ.get("VOLDIST_CACHE") or Path.home() / ".cache" / "voldist_jax")


def _pytetwild_version() -> str:
    try:
        from importlib.metadata import version

        return version("pytetwild")
    except Exception:
        return "unknown"


def cache_key(vertices, faces, params: dict) -> str:
    """SHA-256 of the surface (float64 vertices, int64 faces), the parameters and the pytetwild version.

    **Arguments:**

    - `vertices`: vertex positions, shape `(n, 3)`, float (hashed as float64).
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int (hashed as int64).
    - `params`: the meshing parameters, JSON-serializable (hashed with sorted keys).

    **Returns:** the hex digest, a 64-character ``str``.
    """
    h = hashlib.sha256()
    h.update(CACHE_FORMAT.encode())
    h.update(_pytetwild_version().encode())
    h.update(json.dumps(params, sort_keys=True).encode())
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    h.update(str(v.shape).encode() + v.tobytes())
    h.update(str(f.shape).encode() + f.tobytes())
    return h.hexdigest()


def _cache_load(path: Path):
    try:
        with np.load(path) as z:
            return np.array(z["points"]), np.array(z["tets"])
    except Exception:
        return None


def _cache_store(path: Path, points, tets) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez(tmp, points=points, tets=tets)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def orient_positive(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Swap the last two vertices of every negatively oriented tet."""
    neg = signed_volumes(points, tets) < 0
    tets = tets.copy()
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    return tets


# ---------------------------------------------------------------------------- tetrahedralize
#: Why pytetwild may be missing: its 0.2.x wheels exist for x86_64 Linux and Windows only (pyproject's marker).
NO_PYTETWILD = "pytetwild is not installed (its wheels are for x86_64 Linux and Windows only)"


def pytetwild_available() -> bool:
    """Whether pytetwild (fTetWild) imports; without it meshing falls back to TetGen.

    **Returns:** True if ``import pytetwild`` works.
    """
    try:
        import pytetwild  # noqa: F401
    except ImportError:
        return False
    return True


def _compact(points, tets):
    used = np.unique(tets)
    remap = -np.ones(len(points), np.int64)
    remap[used] = np.arange(used.size)
    return points[used], remap[tets]


def run_tetgen(vertices, faces, edge_length_abs: float | None, minratio: float = 2.0):
    """TetGen (switches ``pYq{minratio}a{vol}``): constrained Delaunay of the surface with the surface kept
    exactly (``Y``, no Steiner points on it: its topology cannot change), quality refinement inside, tet
    volume bounded by that of a regular tet with edge ``edge_length_abs`` (``None``: no bound, the fewest
    tets TetGen makes of this surface). Returns positive ``(points, tets)``.

    Measured on the repaired Sumner cat-02 (6862 v), when the volume bound was not yet applied (tetgen
    ignores ``maxvolume`` without ``fixedvolume``): ``q1.5`` without ``Y`` refines the fine surface to 260k
    tets with 113 zero-volume slivers; ``pY q2.0`` gives 32.7k tets, 1871 interior vertices, none
    degenerate; plain ``p`` gives 22.7k tets but no interior vertex at all.

    **Arguments:**

    - `vertices`: surface vertex positions, shape `(n, 3)`, float.
    - `faces`: vertex ids of the triangles, shape `(f, 3)`, int; a closed surface free of self-intersections.
    - `edge_length_abs`: the edge of the regular tet whose volume bounds every tet, > 0; `None` for no bound.
    - `minratio`: TetGen's radius-edge ratio bound ``q``.

    **Returns:** `(points, tets)`: points of shape `(m, 3)`, float64, all referenced, and tets of shape
    `(t, 4)`, int64, positively oriented.

    **Raises:** :class:`MeshError` if TetGen fails or makes no tets.
    """
    import tetgen

    tg = tetgen.TetGen(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32))
    maxvol = -1.0 if edge_length_abs is None else edge_length_abs**3 / (6.0 * np.sqrt(2.0))
    try:
        res = tg.tetrahedralize(
            plc=True,
            nobisect=True,
            quality=True,
            minratio=minratio,
            fixedvolume=edge_length_abs is not None,  # without it tetgen ignores maxvolume
            maxvolume=maxvol,
            quiet=True,
            nowarning=True,
        )
    except RuntimeError as e:  # tetgen's own failures
        raise MeshError(f"tetgen failed: {e}") from e
    pts = np.asarray(res[0], dtype=np.float64)
    tets = np.asarray(res[1], dtype=np.int64)[:, :4]
    if tets.size == 0:
        raise MeshError(f"tetgen produced no tets (maxvolume {maxvol:.3g}, minratio {minratio})")
    pts, tets = _compact(pts, tets)
    return pts, orient_positive(pts, tets)


def _run_pytetwild(vertices, faces, params: dict):
    import pytetwild

    # pytetwild writes __tracked_surface.stl into the working directory: run it in a scratch one.
    with tempfile.TemporaryDirectory(prefix="voldist_tetwild_") as tmp, contextlib.chdir(tmp):
        raw_pts, raw_tets = pytetwild.tetrahedralize(
            np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32), **params
        )
    pts = np.asarray(raw_pts, dtype=np.float64)
    tets = np.asarray(raw_tets, dtype=np.int64)
    if tets.size == 0:
        raise MeshError(f"pytetwild produced no tets (parameters {params})")
    used = np.unique(tets)
    if used.size != len(pts):  # drop unreferenced vertices
        remap = -np.ones(len(pts), np.int64)
        remap[used] = np.arange(used.size)
        pts, tets = pts[used], remap[tets]
    return pts, orient_positive(pts, tets)


def tetrahedralize(
    surface,
    edge_length: float = 0.05,
    *,
    edge_length_abs: float | None = None,
    epsilon: float = 1e-3,
    optimize: bool = True,
    stop_energy: float = 10.0,
    name: str = "tetwild",
    cache: bool = True,
    check: bool = True,
) -> TetMesh:
    """A tet mesh of the volume inside a closed triangle surface, by pytetwild (fTetWild); cached.

    ``surface`` is a :class:`trimesh.Trimesh` or a ``(vertices, faces)`` pair. It is checked
    first (:func:`check_surface`; ``check=False`` skips that). ``edge_length`` is the target edge
    length as a fraction of the bounding-box diagonal (pytetwild's ``edge_length_fac``);
    ``edge_length_abs`` overrides it with an absolute length. pytetwild's tets come negatively
    oriented and are flipped to positive here.

    pytetwild is slow and not deterministic, so results are cached in :func:`cache_dir` under
    :func:`cache_key` (surface bytes, parameters, pytetwild version), written atomically; a
    second call with the same inputs returns the identical mesh. ``cache=False`` neither reads
    nor writes the cache.

    **Arguments:**

    - `surface`: a :class:`trimesh.Trimesh` or a ``(vertices (n, 3) float, faces (f, 3) int)`` pair.
    - `edge_length`: the target edge length as a fraction of the bounding-box diagonal, > 0.
    - `edge_length_abs`: an absolute target edge length, > 0, overriding `edge_length`; `None` for none.
    - `epsilon`, `optimize`, `stop_energy`: pytetwild's envelope size (a fraction of the diagonal), whether
      it optimizes quality, and the energy at which it stops.
    - `name`: the mesh's name (and the messages').
    - `cache`: read and write the cache.
    - `check`: run :func:`check_surface` first.

    **Returns:** a :class:`TetMesh` (points float64, tets int64). Without pytetwild
    (:func:`pytetwild_available`) it is TetGen's mesh (:func:`run_tetgen`), uncached, with a logged warning.

    **Raises:** :class:`SurfaceError` from the check, :class:`VoldistError` for a bad edge length,
    :class:`MeshError` if the mesher makes no tets.
    """
    if isinstance(surface, tuple) and len(surface) == 2:
        vertices, faces = surface
    else:
        vertices, faces = surface.vertices, surface.faces
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if check:
        check_surface(vertices, faces, name=name)
    if not (np.isfinite(edge_length) and edge_length > 0):
        raise VoldistError(f"tetrahedralize: edge_length must be > 0, got {edge_length!r}")
    if edge_length_abs is not None and not (np.isfinite(edge_length_abs) and edge_length_abs > 0):
        raise VoldistError(f"tetrahedralize: edge_length_abs must be > 0, got {edge_length_abs!r}")
    params = dict(
        edge_length_fac=float(edge_length),
        edge_length_abs=None if edge_length_abs is None else float(edge_length_abs),
        epsilon=float(epsilon),
        optimize=bool(optimize),
        stop_energy=float(stop_energy),
        quiet=True,
    )
    if not pytetwild_available():
        diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
        logger.warning(
            f"{name}: {NO_PYTETWILD}: meshing with TetGen instead, which keeps the surface exactly "
            "(it must be free of self-intersections)"
        )
        pts, tets = run_tetgen(vertices, faces, edge_length_abs or edge_length * diag)
        return TetMesh(pts, tets, name=name)
    path = cache_dir() / f"tets-{cache_key(vertices, faces, params)}.npz"
    hit = _cache_load(path) if cache and path.exists() else None
    if hit is None:
        pts, tets = _run_pytetwild(vertices, faces, params)
        if cache:
            _cache_store(path, pts, tets)
    else:
        pts, tets = hit
    return TetMesh(pts, tets, name=name)


def mesh_from_surface_file(path, edge_length: float = 0.05, **kwargs) -> TetMesh:
    """Read a closed surface file, check it and tetrahedralize it (:func:`tetrahedralize`, cached).

    **Arguments:**

    - `path`: the surface file, a ``str`` or ``os.PathLike`` (:func:`read_surface`).
    - `edge_length`: as :func:`tetrahedralize`.
    - `**kwargs`: keyword arguments of :func:`tetrahedralize`; `name` defaults to the file name.

    **Returns:** a :class:`TetMesh` (points float64, tets int64).

    **Raises:** what :func:`read_surface` and :func:`tetrahedralize` raise.
    """
    surf = read_surface(path)
    kwargs.setdefault("name", Path(path).name)
    return tetrahedralize(surf, edge_length=edge_length, **kwargs)
