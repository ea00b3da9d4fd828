"""Domains the paper maps and measures (Sections 2.2–2.3): cube meshes, wave domains, surfaces.

* :func:`cube_mesh` — the cube [-1, 1]³ as N³ hexahedra split into tets (the "hexahedral
  triangulation" of Fig. 1).
* :func:`wave_radius`, :func:`wave_surface`, :func:`wave_mesh` — the volumes D_{A,ω} bounded by
  Ω_{A,ω}(S²) (Eq. 25) and their compositions (Eq. 29).

Wave domains are tetrahedralized by :mod:`._surfaces` (pytetwild, cached).

NumPy in, NumPy out: nothing here is on the autodiff path.
"""

from __future__ import annotations

import numpy as np

from .._errors import MeshError, VoldistError
from ..core import TetMesh
from ._surfaces import orient_positive, tetrahedralize

#: The default half-angle (radians) of the polar caps where :func:`wave_radius` tapers the wave term.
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


def cube_mesh(n: int, split: int = 6) -> TetMesh:
    """The cube [-1, 1]³ as ``n``³ hexahedra, each split into 6 (Kuhn) or 5 tets, positively oriented.

    This is the hexahedral triangulation of Fig. 1 (the domain of Eq. 22). Vertex
    ``i + (n+1) j + (n+1)² k`` sits at ``(-1 + 2i/n, -1 + 2j/n, -1 + 2k/n)``. Both splits are
    conforming: every interior face belongs to exactly two tets (the 5-split alternates its
    parity from hex to hex for that).

    **Arguments:**

    - `n`: hexahedra per edge, a positive int.
    - `split`: tets per hexahedron, 5 or 6.

    **Returns:** a :class:`TetMesh` of ``(n+1)³`` vertices (float64) and ``split · n³`` tets (int64).

    **Raises:** :class:`MeshError` for a bad `n` or `split`.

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
            [
                corner_ids[even][:, _five_split(True)].reshape(-1, 4),
                corner_ids[~even][:, _five_split(False)].reshape(-1, 4),
            ]
        )
    return TetMesh(points, orient_positive(points, tets), name=f"cube{n}_split{split}")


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

    **Arguments:**

    - `phi`: azimuths φ, a float or an array, float.
    - `theta`: polar angles θ in [0, π], broadcastable with `phi`, float.
    - `waves`: ``(A, ω)`` pairs, floats with integer ω.
    - `r0`: the sphere's radius.
    - `pole_cap`: the taper's half-angle in radians; 0 for none.

    **Returns:** r, of the broadcast shape of `phi` and `theta`, float64.

    **Raises:** :class:`VoldistError` for malformed `waves`, non-finite ones or a non-integer ω.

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
    """(φ, θ) of directions: azimuth ``atan2(y, x)`` and polar angle from +z.

    **Arguments:**

    - `directions`: directions, shape `(n, 3)`, float (need not be unit).

    **Returns:** `(phi, theta)`: φ in [-π, π] and θ in [0, π], each shape `(n,)`, float64.
    """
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

    **Arguments:**

    - `waves`: ``(A, ω)`` pairs (as :func:`wave_radius`).
    - `resolution`: icosphere subdivisions, an int in [0, 8].
    - `r0`, `pole_cap`: as :func:`wave_radius`.

    **Returns:** a :class:`trimesh.Trimesh` of ``10·4^resolution + 2`` vertices (float64) and
    ``20·4^resolution`` faces (int64), enclosing positive volume.
    """
    import trimesh

    pairs = _normalize_waves(waves)
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or not 0 <= resolution <= 8:
        raise VoldistError(f"wave_surface: resolution must be an integer in [0, 8], got {resolution!r}")
    if r0 - sum(abs(a) for a, _ in pairs) <= 0:
        raise VoldistError(
            f"wave_surface: r0={r0} minus the amplitudes' sum {sum(abs(a) for a, _ in pairs)} must be > 0"
        )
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
    pytetwild is not deterministic; for the main job's parameters (:data:`BUILTIN_WAVE`: A=0.1,
    ω=10, resolution 4, edge length 0.08, r0=1, the default pole cap, no other pytetwild options)
    the mesh shipped with the package (``voldist_jax/data/default_wave.npz``) is returned instead,
    so that job is reproducible. ``builtin=False`` always runs pytetwild.

    **Arguments:**

    - `waves`: ``(A, ω)`` pairs (as :func:`wave_radius`).
    - `edge_length`: pytetwild's target edge length, a fraction of the bounding-box diagonal.
    - `resolution`, `r0`, `pole_cap`: as :func:`wave_surface`.
    - `**tetwild_kwargs`: `builtin` (see above) and keyword arguments of :func:`tetrahedralize` (`cache`,
      pytetwild's options).

    **Returns:** a :class:`TetMesh` (points float64, tets int64).

    **Raises:** :class:`VoldistError` as :func:`wave_surface`, and what :func:`tetrahedralize` raises.
    """
    pairs = _normalize_waves(waves)
    if tetwild_kwargs.pop("builtin", True) and not (set(tetwild_kwargs) - {"cache"}):
        shipped = builtin_wave(pairs, edge_length, resolution, r0, pole_cap)
        if shipped is not None:
            return shipped
    surf = wave_surface(pairs, resolution=resolution, r0=r0, pole_cap=pole_cap)
    label = "+".join(f"A{a:g}w{w:g}" for a, w in pairs) or "sphere"
    return tetrahedralize(surf, edge_length=edge_length, name=f"wave_{label}", **tetwild_kwargs)


BUILTIN_WAVE: dict = {
    "waves": [(0.1, 10.0)],
    "edge_length": 0.08,
    "resolution": 4,
    "r0": 1.0,
    "pole_cap": DEFAULT_POLE_CAP,
}


def builtin_wave(pairs, edge_length, resolution, r0, pole_cap) -> TetMesh | None:
    """The shipped tet mesh of the main job's wave domain if the parameters are exactly its own, else None.

    **Arguments:**

    - `pairs`: ``(A, ω)`` pairs.
    - `edge_length`, `resolution`, `r0`, `pole_cap`: as :func:`wave_mesh`.

    **Returns:** a :class:`TetMesh` (points float64, tets int64) if these equal :data:`BUILTIN_WAVE`
    (floats to 1e-12 relative), else `None`.
    """
    b = BUILTIN_WAVE
    given = (float(edge_length), float(r0), float(pole_cap))
    want = (b["edge_length"], b["r0"], b["pole_cap"])
    same = [tuple(map(float, p)) for p in pairs] == b["waves"] and resolution == b["resolution"]
    same = same and bool(np.allclose(given, want, rtol=1e-12, atol=0))
    if not same:
        return None
    from importlib.resources import files

    with files("voldist_jax").joinpath("data/default_wave.npz").open("rb") as fh, np.load(fh) as z:
        return TetMesh(z["points"], z["tets"].astype(np.int64), name="wave_A0.1w10 (shipped)")
