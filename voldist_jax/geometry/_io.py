"""Reading and writing tet meshes: every meshio tet format, qc_tool ``.t``, ABCD ``.mat`` pairs.

Readers return raw arrays (:class:`RawMesh`); :func:`read_mesh` validates them into a
:class:`TetMesh`, and :func:`read_pair` reads a source mesh and the image points of a map.
Writers are atomic (a temporary file in the target folder, then ``os.replace``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from .._errors import MapError, MeshFormatError, first_indices
from ..core import TetMesh

#: The extensions :func:`read_mesh` reads tets from through meshio (``.t`` and ``.mat`` have readers here).
MESHIO_TET_EXTS = (".vtu", ".vtk", ".msh", ".mesh", ".xdmf", ".med", ".inp", ".node", ".ele", ".ply")
#: The extensions :func:`write_mesh` writes tets to.
WRITE_EXTS = (".vtu", ".vtk", ".msh", ".mesh", ".xdmf", ".med", ".inp", ".t")  # formats write_mesh writes tets to
#: The extensions of triangle surface files (tetrahedralized by :mod:`voldist_jax.geometry._surfaces`).
SURFACE_EXTS = (".obj", ".off", ".stl", ".ply")


@dataclasses.dataclass
class RawMesh:
    """A mesh file as read, before validation: points `(n, 3)`, tets `(t, 4)` or None, and point data.

    **Fields:**

    - `points`: vertex positions, shape `(n, 3)`, float64.
    - `tets`: 0-based vertex ids, shape `(t, 4)`, int64; `None` when the file holds only image points
      (ABCD ``_t.mat``).
    - `point_data`: arrays by name with one row per vertex (shape `(n, ...)`), as the file stores them.
    - `path`: the file read, as a string.
    """

    points: np.ndarray
    tets: np.ndarray | None  # None: the file holds only image points (ABCD _t.mat)
    point_data: dict
    path: str


def _read_t(path: Path) -> RawMesh:
    ids, xyz, attrs, tet_rows = [], [], [], []
    with open(path) as fh:
        for ln, line in enumerate(fh, 1):
            s = line.split("#", 1)[0].split()
            if not s:
                continue
            kw = s[0].lower()
            try:
                if kw == "vertex":
                    ids.append(int(s[1]))
                    if abs(ids[-1]) >= 2**62:
                        raise ValueError("vertex id out of range")
                    xyz.append([float(v) for v in s[2:5]])
                    attrs.append([float(v.strip("{}")) for v in s[5:] if v.strip("{}")])
                    if len(xyz[-1]) != 3:
                        raise ValueError("needs 3 coordinates")
                elif kw == "tet":
                    row = [int(v) for v in s[2:6]]
                    if len(row) != 4:
                        raise ValueError("needs 4 vertex ids")
                    if any(abs(v) >= 2**62 for v in row):
                        raise ValueError("vertex id out of range")
                    tet_rows.append(row)
                else:
                    raise ValueError(f"unknown keyword {s[0]!r}")
            except (ValueError, IndexError) as e:
                raise MeshFormatError(f"{path}:{ln}: cannot parse {line.strip()!r} ({e})") from None
    if not ids or not tet_rows:
        raise MeshFormatError(f"{path}: found {len(ids)} Vertex and {len(tet_rows)} Tet lines; need both")
    id_arr = np.asarray(ids, dtype=np.int64)
    uid = np.unique(id_arr)
    if uid.size != id_arr.size:
        raise MeshFormatError(f"{path}: {id_arr.size - uid.size} repeated Vertex IDs")
    order = np.argsort(id_arr, kind="stable")
    points = np.asarray(xyz, dtype=np.float64)[order]
    t = np.asarray(tet_rows, dtype=np.int64)
    pos = np.searchsorted(uid, t)
    pos_c = np.clip(pos, 0, uid.size - 1)
    missing = uid[pos_c] != t
    if missing.any():
        bad = missing.any(axis=1)
        raise MeshFormatError(
            f"{path}: {int(bad.sum())} Tet lines name Vertex IDs that do not exist "
            f"(IDs run {uid[0]}..{uid[-1]}), first tets {first_indices(bad)}: {t[bad][0].tolist()}"
        )
    pdata = {}
    na = {len(a) for a in attrs}
    if len(na) == 1 and (n := na.pop()) > 0:
        arr = np.asarray(attrs, dtype=np.float64)[order]
        for i in range(n):
            pdata[f"attr{i}"] = arr[:, i]
    return RawMesh(points, pos, pdata, str(path))


def _read_mat(path: Path) -> RawMesh:
    import scipy.io

    d = scipy.io.loadmat(str(path))
    if "V" in d and "T" in d:
        t_raw = np.asarray(d["T"], dtype=np.float64)
        if not np.isfinite(t_raw).all() or (t_raw != np.round(t_raw)).any() or np.abs(t_raw).max(initial=0) > 2**62:
            raise MeshFormatError(f"{path}: ABCD 'T' must hold integer vertex ids")
        t = t_raw.astype(np.int64)
        if t.size and t.min() < 1:
            raise MeshFormatError(f"{path}: ABCD 'T' must be 1-based, found min index {t.min()}")
        return RawMesh(np.asarray(d["V"], dtype=np.float64), t - 1, {}, str(path))
    if "fV" in d:
        return RawMesh(np.asarray(d["fV"], dtype=np.float64), None, {}, str(path))
    keys = sorted(k for k in d if not k.startswith("__"))
    raise MeshFormatError(f"{path}: expected ABCD variables 'T' and 'V' (_s.mat) or 'fV' (_t.mat), found {keys}")


def _read_meshio(path: Path) -> RawMesh:
    import meshio

    said = io.StringIO()  # meshio prints its reasons (stdout) and an error (stderr), then calls sys.exit(1)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            warnings.simplefilter("ignore")
            m = meshio.read(str(path))
    except (Exception, SystemExit) as e:
        first = (said.getvalue().strip().splitlines() or ["not a readable mesh file"])[0]
        cause = first if isinstance(e, SystemExit) else f"{type(e).__name__}: {e}"
        raise MeshFormatError(f"{path}: meshio could not read it ({' '.join(cause.split())})") from None
    blocks = [c for c in m.cells if c.type == "tetra"]
    if not blocks:
        types = sorted({c.type for c in m.cells})
        if types and set(types) <= {"triangle"}:
            raise MeshFormatError(
                f"{path} is a triangle surface, not a tet mesh; tetrahedralize it with `voldist mesh surface`"
            )
        raise MeshFormatError(f"{path}: no 'tetra' cells (found {types})")
    tets = np.concatenate([c.data for c in blocks]).astype(np.int64)
    pdata = {k: np.asarray(v) for k, v in m.point_data.items() if np.asarray(v).shape[:1] == (len(m.points),)}
    pts = np.asarray(m.points, dtype=np.float64)
    if pts.shape[1] == 2:
        raise MeshFormatError(f"{path}: points are 2-D")
    return RawMesh(pts, tets, pdata, str(path))


def read_raw(path) -> RawMesh:
    """Read a mesh file into raw arrays (no validation). Formats by extension.

    **Arguments:**

    - `path`: the file, a ``str`` or ``os.PathLike``: qc_tool ``.t``, ABCD ``.mat``, or a meshio format.

    **Returns:** a :class:`RawMesh` (points `(n, 3)`, tets `(t, 4)` or `None`, checked for shape only).

    **Raises:** ``FileNotFoundError`` if `path` does not exist; :class:`MeshFormatError` if it cannot be read.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"mesh file not found: {p}")
    if p.is_dir():
        raise MeshFormatError(f"{p} is a directory, not a mesh file")
    ext = p.suffix.lower()
    reader = {".t": _read_t, ".mat": _read_mat}.get(ext, _read_meshio)
    try:
        raw = reader(p)
    except MeshFormatError:
        raise
    except (Exception, SystemExit) as e:  # scipy.io, numpy overflow, decoding errors, sys.exit in a reader
        raise MeshFormatError(f"{p}: cannot read it as a {ext or 'mesh'} file ({type(e).__name__}: {e})") from None
    return _checked_raw(raw)


def _checked_raw(raw: RawMesh) -> RawMesh:
    """Shapes and index ranges a reader must deliver (so that a corrupt file is a format error, not a crash)."""
    pts = np.asarray(raw.points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MeshFormatError(f"{raw.path}: points must be (n, 3), got shape {pts.shape}")
    if raw.tets is not None:
        t = np.asarray(raw.tets)
        if t.ndim != 2 or t.shape[1] != 4:
            raise MeshFormatError(f"{raw.path}: tets must be (m, 4), got shape {t.shape}")
    return raw


def read_mesh(path, name: str | None = None, **kwargs) -> TetMesh:
    """Read and validate a tet mesh (see :class:`TetMesh` for the checks and the re-orientation).

    An ABCD ``_t.mat`` file has no tets: read it with :func:`read_pair`.

    **Arguments:**

    - `path`: the file, a ``str`` or ``os.PathLike`` (formats as :func:`read_raw`).
    - `name`: what messages call the mesh; `None` for the file name.
    - `**kwargs`: keyword arguments of :class:`TetMesh` (`allow_unreferenced`, `volume_tol`).

    **Returns:** a :class:`TetMesh`: points `(n, 3)` float64, tets `(t, 4)` int64.

    **Raises:** :class:`MeshFormatError` (unreadable, or image points only), :class:`MeshError` (invalid mesh).
    """
    raw = read_raw(path)
    if raw.tets is None:
        raise MeshFormatError(f"{path}: holds only image points ('fV'); read it as the TARGET of its _s.mat")
    return TetMesh(raw.points, raw.tets, name=name or Path(path).name, **kwargs)


def read_pair(source, target) -> tuple[TetMesh, np.ndarray]:
    """Read a map: the source mesh and the image points of its vertices from ``target``.

    ``target`` must have the same tets as ``source`` (as written in the files, before any
    re-orientation), or none (ABCD ``_t.mat``). Returns the validated source mesh and the
    ``(n, 3)`` image points; an image may contain inverted or flat tets (they are measured).

    **Arguments:**

    - `source`: the source mesh file, a ``str`` or ``os.PathLike``.
    - `target`: the file of its image, with the same tets or none.

    **Returns:** `(mesh, image)`: the source :class:`TetMesh` and the image points, shape `(n, 3)`, float64.

    **Raises:** :class:`MeshFormatError` (unreadable files, or a `source` without tets), :class:`MapError`
    (tets or point counts that differ, non-finite image points), :class:`MeshError` (an invalid source).
    """
    rs = read_raw(source)
    if rs.tets is None:
        raise MeshFormatError(f"{source}: holds only image points; give the _s.mat file as SOURCE")
    rt = read_raw(target)
    if rt.tets is not None:
        if rt.tets.shape != rs.tets.shape or not np.array_equal(rt.tets, rs.tets):
            if rt.tets.shape != rs.tets.shape:
                detail = f"{len(rs.tets)} vs {len(rt.tets)} tets"
            else:
                diff = (rt.tets != rs.tets).any(axis=1)
                detail = f"{int(diff.sum())} tets differ, first {first_indices(diff)}"
            raise MapError(f"{target}: its tets are not those of {source} ({detail})")
    if rt.points.shape != rs.points.shape:
        raise MapError(f"{target}: has {rt.points.shape[0]} points, {source} has {rs.points.shape[0]}")
    mesh = TetMesh(rs.points, rs.tets, name=Path(source).name)
    return mesh, mesh.image(rt.points, name=Path(target).name)


# ---------------------------------------------------------------------------------- writing
def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


def temp_beside(path) -> str:
    """A new empty temporary file in ``path``'s folder with its suffix, mode ``0o666 & ~umask`` (not mkstemp's 0600).

    **Arguments:**

    - `path`: the file the temporary one stands in for, a ``str`` or ``os.PathLike``; its folder must exist.

    **Returns:** the temporary file's path, a ``str`` (the caller removes or renames it).
    """
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=p.suffix, dir=p.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())
    return tmp


def atomic_path(path, write_fn):
    """Call ``write_fn(tmp_path)`` then move the result onto ``path`` (same folder, same suffix).

    The file's mode follows the umask, as ``open`` would give it.

    **Arguments:**

    - `path`: the file to write, a ``str`` or ``os.PathLike``; missing folders are made.
    - `write_fn`: a function of the temporary path (a ``str``) that writes the file there.

    **Returns:** `path`, as a ``pathlib.Path``. If `write_fn` raises, the temporary file is removed and
    `path` is left as it was.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_beside(p)
    try:
        write_fn(tmp)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


def write_text(path, text: str):
    """Write a text file atomically.

    **Arguments:**

    - `path`: the file, a ``str`` or ``os.PathLike``.
    - `text`: its contents.

    **Returns:** `path`, as a ``pathlib.Path``.
    """

    def w(tmp):
        with open(tmp, "w") as fh:
            fh.write(text)

    return atomic_path(path, w)


def _write_t(path, points, tets, point_data):
    cols = [np.asarray(v, dtype=np.float64).reshape(len(points), -1) for v in point_data.values()]
    extra = np.concatenate(cols, axis=1) if cols else np.zeros((len(points), 0))
    with open(path, "w") as fh:
        for i, (p, a) in enumerate(zip(points, extra)):
            fh.write(f"Vertex {i} {p[0]:.17g} {p[1]:.17g} {p[2]:.17g}" + "".join(f" {v:.17g}" for v in a) + "\n")
        for i, t in enumerate(tets):
            fh.write(f"Tet {i} {t[0]} {t[1]} {t[2]} {t[3]}\n")


def write_mesh(path, points, tets, point_data: dict | None = None, cell_data: dict | None = None):
    """Write a tet mesh atomically: meshio formats by extension, or qc_tool ``.t``.

    ``point_data`` / ``cell_data`` map names to arrays with one row per vertex / tet; they become
    ParaView fields in ``.vtu``. Non-finite values are written as NaN.

    **Arguments:**

    - `path`: the file, a ``str`` or ``os.PathLike``, its extension one of :data:`WRITE_EXTS`.
    - `points`: vertex positions, shape `(n, 3)`, float (written as float64).
    - `tets`: vertex ids, shape `(t, 4)`, int.
    - `point_data`: arrays by name, shape `(n, ...)`, float; `None` for none.
    - `cell_data`: arrays by name, shape `(t, ...)`, float; `None` for none.

    **Returns:** `path`, as a ``pathlib.Path``.

    **Raises:** :class:`MapError` (a field of the wrong length), :class:`MeshFormatError` (an unknown extension).
    """
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    pdata = {k: np.asarray(v, dtype=np.float64) for k, v in (point_data or {}).items()}
    cdata = {k: np.asarray(v, dtype=np.float64) for k, v in (cell_data or {}).items()}
    for k, v in pdata.items():
        if v.shape[0] != len(points):
            raise MapError(f"point field {k!r} has {v.shape[0]} rows, mesh has {len(points)} vertices")
    for k, v in cdata.items():
        if v.shape[0] != len(tets):
            raise MapError(f"cell field {k!r} has {v.shape[0]} rows, mesh has {len(tets)} tets")
    ext = Path(path).suffix.lower()
    if ext not in WRITE_EXTS:
        known = ", ".join(WRITE_EXTS)
        raise MeshFormatError(f"{path}: no tet-mesh writer for {ext or 'no extension'!r}; known: {known}")
    if ext == ".t":
        return atomic_path(path, lambda tmp: _write_t(tmp, points, tets, pdata))
    import meshio

    clean = lambda a: np.where(np.isfinite(a), a, np.nan)
    m = meshio.Mesh(
        points,
        [("tetra", tets)],
        point_data={k: clean(v) for k, v in pdata.items()},
        cell_data={k: [clean(v)] for k, v in cdata.items()},
    )

    def w(tmp):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            meshio.write(tmp, m)

    return atomic_path(path, w)


def fields_for_vtu(fields: dict) -> tuple[dict, dict]:
    """Split a ``distortion_fields`` result into vertex and tet fields named for ParaView.

    **Arguments:**

    - `fields`: the dict of :func:`~voldist_jax.core.distortion_fields` (arrays, keys ending ``_v`` or ``_t``).

    **Returns:** `(point_data, cell_data)`: dicts of NumPy arrays for :func:`write_mesh`, keys without the
    suffix (``K``, ``det``, ...; ``sigma`` split into ``sigma1``–``sigma3``), shapes `(n,)` and `(t,)`,
    float64 (``sigma*`` in the fields' dtype).
    """
    pdata: dict[str, np.ndarray] = {}
    cdata: dict[str, np.ndarray] = {}
    for k, v in fields.items():
        v = np.asarray(v)
        tgt = pdata if k.endswith("_v") else cdata
        base = k[:-2]
        if base == "sigma":
            for i in range(3):
                tgt[f"sigma{i + 1}"] = v[:, i]
        else:
            tgt[base] = v.astype(np.float64)
    return pdata, cdata


def read_vertex_ids(path, base: int | None = None, n_vertices: int | None = None) -> np.ndarray:
    """Vertex ids from an ABCD ``_anchors.mat`` (its one variable), a ``.npy`` or a text list.

    ``base``: the number of the first vertex, 0 or 1 (default: 1 for ``.mat``, as in ABCD; 0
    otherwise). Returns sorted unique 0-based ids; out of range ids are an error naming them.

    **Arguments:**

    - `path`: the file, a ``str`` or ``os.PathLike``.
    - `base`: 0 or 1, as above; `None` for the default of the extension.
    - `n_vertices`: the mesh's vertex count, for the range check; `None` checks only ids ≥ 0.

    **Returns:** the ids, shape `(k,)`, int64, sorted and unique.

    **Raises:** ``FileNotFoundError`` if `path` is no file; :class:`MeshFormatError` for an unreadable file,
    non-integer or out-of-range ids, or a bad `base`.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"vertex id file not found: {p}")
    ext = p.suffix.lower()
    if base is None:
        base = 1 if ext == ".mat" else 0
    if base not in (0, 1):
        raise MeshFormatError(f"vertex id base must be 0 or 1, got {base!r}")
    try:
        if ext == ".mat":
            import scipy.io

            d = {k: v for k, v in scipy.io.loadmat(str(p)).items() if not k.startswith("__")}
            if len(d) != 1:
                raise MeshFormatError(f"{p}: expected one variable of vertex ids, found {sorted(d)}")
            a = np.asarray(next(iter(d.values())))
        elif ext == ".npy":
            a = np.load(p, allow_pickle=False)
        else:
            words = " ".join(ln.split("#", 1)[0] for ln in p.read_text().splitlines()).replace(",", " ").split()
            a = np.array([float(w) for w in words])
        a = np.asarray(a, dtype=np.float64).ravel()
    except MeshFormatError:
        raise
    except (Exception, SystemExit) as e:
        raise MeshFormatError(f"{p}: cannot read vertex ids ({type(e).__name__}: {e})") from None
    if a.size == 0:
        raise MeshFormatError(f"{p}: holds no vertex ids")
    if not np.isfinite(a).all() or (a != np.round(a)).any():
        raise MeshFormatError(f"{p}: vertex ids must be integers")
    ids = a.astype(np.int64) - base
    hi = n_vertices if n_vertices is not None else np.iinfo(np.int64).max
    bad = (ids < 0) | (ids >= hi)
    if bad.any():
        raise MeshFormatError(
            f"{p}: {int(bad.sum())} vertex ids out of range for base {base} and {n_vertices} vertices, "
            f"first {(a[bad][:5]).astype(np.int64).tolist()}"
        )
    return np.unique(ids)
