"""Domains the paper maps and measures (Sections 2.2–2.3): cube meshes, wave domains, surfaces.

* :func:`cube_mesh` — the cube [-1, 1]³ as N³ hexahedra split into tets (the "hexahedral
  triangulation" of Fig. 1).
* :func:`wave_radius`, :func:`wave_surface`, :func:`wave_mesh` — the volumes D_{A,ω} bounded by
  Ω_{A,ω}(S²) (Eq. 25) and their compositions (Eq. 29).
* :func:`check_surface`, :func:`tetrahedralize`, :func:`mesh_from_surface_file` — closed
  triangle surfaces made into tet meshes with pytetwild (fTetWild), checked first and cached
  on disk (pytetwild is slow and not deterministic; the cache makes experiments repeat exactly).

NumPy in, NumPy out: nothing here is on the autodiff path.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ._errors import MeshError, SurfaceError, VoldistError, first_indices
from ._mesh import TetMesh, signed_volumes

CACHE_FORMAT = "voldist-tetwild-cache-v1"
DEFAULT_POLE_CAP = np.pi / 10  # 18°: the polar caps where Eq. 25's φ-term is tapered (see wave_radius)


# ============================================================================ cube
# Corners of the unit hex, numbered by bits: corner c = dx + 2 dy + 4 dz.
_CORNERS = np.array([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)


def _six_split() -> np.ndarray:
    """Kuhn (Freudenthal) split: 6 tets around the diagonal 0 → 7, one per axis permutation.

    Every hex face is cut along the diagonal through its lowest corner, the same in every hex,
    so neighbouring hexes share their face triangles (conforming for any N).
    """
    import itertools

    tets = []
    for perm in itertools.permutations(range(3)):
        c, path = 0, [0]
        for ax in perm:
            c |= 1 << ax
            path.append(c)
        tets.append(path)
    return np.array(tets, dtype=np.int64)


def _five_split(even_parity: bool) -> np.ndarray:
    """5-split: a central tet on the four corners of one parity and four corner tets.

    Faces are cut along the diagonal that joins the two corners of the central tet's parity;
    alternating the parity from hex to hex ((i+j+k) mod 2) makes neighbours agree.
    """
    par = _CORNERS.sum(axis=1) % 2
    central = np.flatnonzero(par == (0 if even_parity else 1))
    tips = np.flatnonzero(par == (1 if even_parity else 0))
    tets = [central]
    for t in tips:
        nbrs = [c for c in range(8) if np.abs(_CORNERS[c] - _CORNERS[t]).sum() == 1]
        tets.append(np.array([t, *nbrs]))
    return np.array(tets, dtype=np.int64)


def _orient_positive(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Swap the last two vertices of every negatively oriented tet."""
    neg = signed_volumes(points, tets) < 0
    tets = tets.copy()
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    return tets


def cube_mesh(n: int, split: int = 6) -> TetMesh:
    """The cube [-1, 1]³ as ``n``³ hexahedra, each split into 6 (Kuhn) or 5 tets, positively oriented.

    This is the hexahedral triangulation of Fig. 1 (the domain of Eq. 22). Vertex
    ``i + (n+1) j + (n+1)² k`` sits at ``(-1 + 2i/n, -1 + 2j/n, -1 + 2k/n)``. Both splits are
    conforming: every interior face belongs to exactly two tets (the 5-split alternates its
    parity from hex to hex for that).

    >>> m = cube_mesh(2); (m.n_vertices, m.n_tets, round(float(m.volumes.sum()), 12))
    (27, 48, 8.0)
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise MeshError(f"cube_mesh: n must be a positive integer, got {n!r}")
    if split not in (5, 6):
        raise MeshError(f"cube_mesh: split must be 5 or 6, got {split!r}")
    n = int(n)
    g = np.linspace(-1.0, 1.0, n + 1)
    z, y, x = np.meshgrid(g, g, g, indexing="ij")
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij"))
    base = i + (n + 1) * j + (n + 1) ** 2 * k  # lowest corner of each hex
    offs = _CORNERS @ np.array([1, n + 1, (n + 1) ** 2])  # corner offsets
    corner_ids = base[:, None] + offs[None, :]  # (hexes, 8)
    if split == 6:
        tets = corner_ids[:, _six_split()].reshape(-1, 4)
    else:
        even = (i + j + k) % 2 == 0
        tets = np.concatenate(
            [corner_ids[even][:, _five_split(True)].reshape(-1, 4), corner_ids[~even][:, _five_split(False)].reshape(-1, 4)]
        )
    return TetMesh(points, _orient_positive(points, tets), name=f"cube{n}_split{split}")


# ============================================================================ waves (Eq. 25, 29)
def _normalize_waves(waves) -> list[tuple[float, float]]:
    try:
        pairs = [(float(a), float(w)) for a, w in waves]
    except (TypeError, ValueError):
        raise VoldistError(f"waves must be a list of (amplitude, frequency) pairs, got {waves!r}") from None
    for a, w in pairs:
        if not (np.isfinite(a) and np.isfinite(w)):
            raise VoldistError(f"wave (A={a}, ω={w}): amplitude and frequency must be finite")
        if w != round(w):
            raise VoldistError(
                f"wave (A={a}, ω={w}): the frequency must be an integer, or cos(ωφ) jumps at φ = ±π "
                "and Ω_{A,ω}(S²) is not a closed surface"
            )
    return pairs


def _pole_taper(theta: np.ndarray, pole_cap: float) -> np.ndarray:
    """τ(θ): 0 at the poles, 1 outside the polar caps of half-angle ``pole_cap`` (C² quintic)."""
    if pole_cap <= 0:
        return np.ones_like(theta)
    d = np.minimum(theta, np.pi - theta)
    t = np.clip(d / pole_cap, 0.0, 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


def wave_radius(phi, theta, waves, r0: float = 1.0, pole_cap: float = DEFAULT_POLE_CAP) -> np.ndarray:
    """The radius of Ω_{A,ω}(S²) in the direction (φ, θ): Eq. 25, and its compositions (Eq. 29).

    ``φ`` is the azimuth (``atan2(y, x)``), ``θ`` the polar angle from +z in [0, π], ``waves`` a
    list of ``(A, ω)`` pairs (integer ω). Eq. 25 moves a point of the sphere of radius ``r0``
    radially by ``A cos(ωφ) cos(ωθ)``; every Ω keeps (φ, θ), so the composition
    Ω_{A1,ω1} ∘ Ω_{A2,ω2} ∘ … (Eq. 29) adds the shifts:

        r(φ, θ) = r0 + Σ_i τ(θ) · A_i cos(ω_i φ) cos(ω_i θ).

    **Poles.** At θ = 0 and θ = π the azimuth φ is undefined, so Eq. 25 as written gives the
    pole every value r0 + A cos(ωφ) cos(ωθ_pole) at once (the surface is multivalued there).
    We taper the wave term by τ(θ), a C² quintic smoothstep of the angular distance to the
    nearer pole: τ = 0 at the poles, rising to τ = 1 at ``pole_cap`` (default π/10 = 18°).
    So r = r0 exactly at both poles (single-valued, continuous, tangent plane horizontal), and
    r follows Eq. 25 exactly for θ in [pole_cap, π − pole_cap]. ``pole_cap=0`` disables the taper
    (and gives back the multivalued pole).

    >>> float(wave_radius(0.3, 0.0, [(0.5, 10)])) == float(wave_radius(2.1, 0.0, [(0.5, 10)])) == 1.0
    True
    """
    pairs = _normalize_waves(waves)
    phi = np.asarray(phi, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    tau = _pole_taper(theta, float(pole_cap))
    r = np.full(np.broadcast(phi, theta).shape, float(r0))
    for a, w in pairs:
        r = r + tau * a * np.cos(w * phi) * np.cos(w * theta)
    return r


def spherical_angles(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(φ, θ) of directions: azimuth ``atan2(y, x)`` and polar angle from +z."""
    d = np.asarray(directions, dtype=np.float64)
    phi = np.arctan2(d[:, 1], d[:, 0])
    theta = np.arctan2(np.hypot(d[:, 0], d[:, 1]), d[:, 2])
    return phi, theta


def _polar_icosphere(subdivisions: int):
    """An icosphere rotated so that two antipodal vertices sit exactly on the poles ±z."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(s.vertices, dtype=np.float64)
    rot = trimesh.geometry.align_vectors(v[0], [0.0, 0.0, 1.0])[:3, :3]
    v = v @ rot.T
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    top, bottom = int(np.argmax(v[:, 2])), int(np.argmin(v[:, 2]))
    v[top], v[bottom] = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
    return v, np.asarray(s.faces, dtype=np.int64)


def wave_surface(waves, resolution: int = 5, r0: float = 1.0, pole_cap: float = DEFAULT_POLE_CAP):
    """The closed surface Ω(S²) of Eq. 25/29 as an outward-oriented :class:`trimesh.Trimesh`.

    An icosphere of ``resolution`` subdivisions (20·4^resolution triangles; 5 gives 20480) with
    vertices on both poles, each vertex pushed to radius :func:`wave_radius` along its direction.
    Raises :class:`VoldistError` if the radius is not positive everywhere (r0 ≤ Σ|A_i|).
    """
    import trimesh

    pairs = _normalize_waves(waves)
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or not 0 <= resolution <= 8:
        raise VoldistError(f"wave_surface: resolution must be an integer in [0, 8], got {resolution!r}")
    if r0 - sum(abs(a) for a, _ in pairs) <= 0:
        raise VoldistError(f"wave_surface: r0={r0} minus the amplitudes' sum {sum(abs(a) for a, _ in pairs)} must be > 0")
    dirs, faces = _polar_icosphere(int(resolution))
    phi, theta = spherical_angles(dirs)
    r = wave_radius(phi, theta, pairs, r0=r0, pole_cap=pole_cap)
    surf = trimesh.Trimesh(dirs * r[:, None], faces, process=False)
    if surf.volume < 0:
        surf.invert()
    return surf


def wave_mesh(
    waves,
    edge_length: float = 0.05,
    resolution: int = 5,
    r0: float = 1.0,
    pole_cap: float = DEFAULT_POLE_CAP,
    **tetwild_kwargs,
) -> TetMesh:
    """The volume D_{A,ω} enclosed by :func:`wave_surface` (Eq. 25/29), tetrahedralized and cached.

    ``edge_length`` is pytetwild's target edge length as a fraction of the bounding-box diagonal.
    """
    pairs = _normalize_waves(waves)
    surf = wave_surface(pairs, resolution=resolution, r0=r0, pole_cap=pole_cap)
    label = "+".join(f"A{a:g}w{w:g}" for a, w in pairs) or "sphere"
    return tetrahedralize(surf, edge_length=edge_length, name=f"wave_{label}", **tetwild_kwargs)


# ============================================================================ surfaces
def _edge_table(faces: np.ndarray):
    """Directed edges of the faces, their undirected keys and per-key counts."""
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(directed, axis=1)
    uniq, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return directed, uniq, inv.ravel(), counts


def surface_defects(vertices, faces) -> dict:
    """Counts (and first examples) of what keeps a triangle surface from bounding a volume.

    Keys: ``degenerate_faces`` (a repeated vertex), ``boundary_edges`` (one face: not
    watertight), ``nonmanifold_edges`` (more than two faces), ``inconsistent_edges`` (two faces
    that traverse the edge in the same direction: orientation flips), each a ``(count,
    first_edges_or_faces)`` pair, and ``signed_volume``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    directed, uniq, inv, counts = _edge_table(f[~degenerate])
    out = {"degenerate_faces": (int(degenerate.sum()), np.flatnonzero(degenerate)[:5].tolist())}
    out["boundary_edges"] = (int((counts == 1).sum()), uniq[counts == 1][:5].tolist())
    out["nonmanifold_edges"] = (int((counts > 2).sum()), uniq[counts > 2][:5].tolist())
    # For a manifold edge shared by two faces, consistent orientation means opposite directions:
    # the sum over its two directed copies of (a < b ? +1 : -1) is 0.
    sign = np.where(directed[:, 0] < directed[:, 1], 1, -1)
    net = np.bincount(inv, weights=sign, minlength=len(uniq))
    bad = (counts == 2) & (net != 0)
    out["inconsistent_edges"] = (int(bad.sum()), uniq[bad][:5].tolist())
    p = v[f[~degenerate]]
    out["signed_volume"] = float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)
    return out


def check_surface(vertices, faces, name: str = "surface") -> None:
    """Raise :class:`SurfaceError` unless the triangles form a closed, manifold, consistently oriented surface.

    The message names every defect with its count and first examples (vertex pairs of edges), e.g.
    ``camel-gallop-02.off: not a closed 2-manifold: 1 non-manifold edges (in > 2 faces), first [[..]]``.
    An inward (consistently negative) orientation is accepted: pytetwild does not need it outward.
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
    """The tet-mesh cache folder: ``$VOLDIST_CACHE`` or ``~/.cache/voldist_jax``."""
    return Path(os.environ.get("VOLDIST_CACHE") or Path.home() / ".cache" / "voldist_jax")


def _pytetwild_version() -> str:
    try:
        from importlib.metadata import version

        return version("pytetwild")
    except Exception:  # noqa: BLE001 - metadata missing: key on "unknown"
        return "unknown"


def cache_key(vertices, faces, params: dict) -> str:
    """SHA-256 of the surface (float64 vertices, int64 faces), the parameters and the pytetwild version."""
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
    except Exception:  # noqa: BLE001 - a corrupt entry is regenerated, not fatal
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


# ---------------------------------------------------------------------------- tetrahedralize
def _run_pytetwild(vertices, faces, params: dict):
    import pytetwild

    # pytetwild writes __tracked_surface.stl into the working directory: run it in a scratch one.
    with tempfile.TemporaryDirectory(prefix="voldist_tetwild_") as tmp, contextlib.chdir(tmp):
        pts, tets = pytetwild.tetrahedralize(
            np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32), **params
        )
    pts = np.asarray(pts, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    if tets.size == 0:
        raise MeshError(f"pytetwild produced no tets (parameters {params})")
    used = np.unique(tets)
    if used.size != len(pts):  # drop unreferenced vertices
        remap = -np.ones(len(pts), np.int64)
        remap[used] = np.arange(used.size)
        pts, tets = pts[used], remap[tets]
    return pts, _orient_positive(pts, tets)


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
    """Read a closed surface file, check it and tetrahedralize it (:func:`tetrahedralize`, cached)."""
    surf = read_surface(path)
    kwargs.setdefault("name", Path(path).name)
    return tetrahedralize(surf, edge_length=edge_length, **kwargs)
