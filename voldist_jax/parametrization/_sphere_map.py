"""A bijective map of a closed genus-0 triangle surface onto the unit sphere.

Pipeline (:func:`sphere_map`):

1. **Conformalized mean curvature flow** (Kazhdan, Solomon, Ben-Chen 2012, "Can mean-curvature flow
   be modified to be non-singular?"): implicit steps ``(M_t − δ L₀) x_{t+1} = M_t x_t`` with the cotangent
   Laplacian ``L₀`` of the *input* surface kept fixed and the lumped mass matrix ``M_t`` of the current
   one; after each step the surface is re-centered and rescaled to area 4π. It converges to a round sphere
   without the pinches of plain mean curvature flow; the limit is (discretely) conformal to the input.
2. **Projection** of each vertex onto the unit sphere around the area centroid.
3. **Möbius centering** (Baden, Crane, Kazhdan 2018, "Möbius registration"): among the conformal
   automorphisms of the sphere, pick the one that puts the centroid of the *source* area measure (pushed
   to the sphere) at the origin. Iterated: with μ the current centroid, apply the ball automorphism
   ``φ_a(x) = ((1 − |a|²)(x − a) − |x − a|² a) / (1 − 2 a·x + |a|²|x|²)`` with ``a = ¾ μ`` (φ_a moves
   the centroid by about −(4/3) a, so ¾ μ is the Newton step for a near-uniform measure). This undoes the
   area clustering of cMCF (thin limbs shrink to tiny spherical patches), which is where folds appear.
4. **Fold repair**: a triangle (a, b, c) is unfolded on the sphere iff its cone tet (0, a, b, c) has
   positive volume ``det[a, b, c] > 0``. Vertices of folded triangles (and their rings, growing) are moved
   one at a time into the kernel of their star: in the gnomonic chart of the star (central projection
   onto the tangent plane, which maps great circles to lines, so the cone-tet signs become 2-D
   orientations) the kernel is a polygon given by one half-plane per incident triangle; a linear program
   finds the point of maximal margin (the Chebyshev center), then the vertex moves to the point of the
   segment from the ring's centroid toward it that keeps that margin positive (Gauss–Seidel passes).
   Where that stalls (many folds: long thin limbs shrink by up to 1e-30 in area under a conformal map, below
   round-off), a global untangler takes over
   (:func:`~voldist_jax.optim.untangle.unfold_surface_on_sphere`: the Garanzha et al. 2021 barrier over
   the cone tets, whose reference shapes are the source triangles, so it also evens out the area).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._errors import MapError, SurfaceError
from ..geometry import check_ball_topology
from ..optim.untangle import unfold_surface_on_sphere


@dataclasses.dataclass
class SphereMapReport:
    """What :func:`sphere_map` did.

    **Fields:**

    - `method`: ``"cmcf"`` or ``"tutte"``, with ``"+garanzha"`` where the global untangler ran.
    - `n_faces`: the surface's triangles.
    - `n_folded_flow`: folded after the flow and projection.
    - `n_folded_mobius`: folded after the Möbius centering (the "before repair" count).
    - `n_folded_after`: folded after the repair (0: bijective).
    - `flow_steps`, `mobius_steps`: the flow's steps, and the Möbius (plus spherical Tutte) steps.
    - `repair_passes`: the local repair's passes plus the global untangler's rounds.
    - `n_moved`: vertex moves made by the local repair.
    - `centroid_norm`: |area centroid| after the Möbius centering.
    - `min_cone_volume`: min det[a, b, c] over faces at the end (positive: bijective).
    - `seconds`: seconds per stage (``flow``, ``mobius``, ``repair_local``, ``repair_garanzha``).

    ``ok``: bijective (no triangle folded after the repair).
    """

    method: str
    n_faces: int
    n_folded_flow: int
    n_folded_mobius: int
    n_folded_after: int
    flow_steps: int
    mobius_steps: int
    repair_passes: int
    n_moved: int
    centroid_norm: float
    min_cone_volume: float
    seconds: dict

    @property
    def ok(self) -> bool:
        """No triangle folded after the repair: the map is bijective."""
        return self.n_folded_after == 0

    def __str__(self) -> str:
        return (
            f"sphere map ({self.method}): folded {self.n_folded_flow} after flow ({self.flow_steps} steps), "
            f"{self.n_folded_mobius} after Möbius ({self.mobius_steps} steps, |centroid| "
            f"{self.centroid_norm:.1e}), {self.n_folded_after} after repair ({self.repair_passes} passes, "
            f"{self.n_moved} moves) of {self.n_faces}; {sum(self.seconds.values()):.1f} s"
        )


def cone_dets(u: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``det[a, b, c]`` = 6 × volume of the cone tet (0, a, b, c) for each outward triangle.

    **Arguments:** `u`, points on the unit sphere, shape `(n, 3)`, float; `faces`, outward triangles,
    shape `(f, 3)`, int.

    **Returns:** shape `(f,)`, float64; positive where the triangle is unfolded.

    >>> float(cone_dets(np.eye(3), np.array([[0, 1, 2]]))[0])   # e1·(e2 × e3)
    1.0
    """
    a, b, c = u[faces[:, 0]], u[faces[:, 1]], u[faces[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c))


def n_folded(u: np.ndarray, faces: np.ndarray) -> int:
    """Number of triangles whose cone tet is not positive (folded or degenerate on the sphere).

    **Arguments:** as for :func:`cone_dets`. **Returns:** an int.

    >>> n_folded(np.eye(3), np.array([[0, 1, 2], [0, 2, 1]]))
    1
    """
    return int(np.sum(cone_dets(u, faces) <= 0))


def _areas(x, faces):
    p = x[faces]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def area_share(vertices, faces, u) -> np.ndarray:
    """Per triangle: its share of the image's area over its share of the source's (1 everywhere for an
    area-preserving map; a conformal map of a protrusion gives 10⁻⁹ and less).

    **Arguments:** `vertices`, the source surface's vertices `(n, 3)`; `faces`, its triangles `(f, 3)`,
    int; `u`, the image points `(n, 3)`.

    **Returns:** shape `(f,)`, float64.
    """
    a, s = _areas(np.asarray(u), faces), _areas(np.asarray(vertices), faces)
    return (a / a.sum()) / (s / s.sum())


def _lumped_mass(x, faces):
    a = _areas(x, faces) / 3.0
    return np.bincount(faces.ravel(), weights=np.repeat(a, 3), minlength=len(x))


def _normalize(x, faces):
    """Translate the area centroid to 0 and scale to total area 4π (the unit sphere's)."""
    a = _areas(x, faces)
    c = (a[:, None] * x[faces].mean(1)).sum(0) / a.sum()
    return (x - c) * np.sqrt(4 * np.pi / a.sum())


def cotan_laplacian(vertices, faces) -> sp.csr_matrix:
    """Cotangent Laplacian (negative semi-definite), clamping cotangents at ±1e3 against slivers (libigl if present).

    **Arguments:** `vertices`, shape `(n, 3)`, float; `faces`, triangles `(f, 3)`, int.

    **Returns:** the `(n, n)` sparse matrix, float64, rows summing to 0.
    """
    try:
        import igl

        return sp.csr_matrix(igl.cotmatrix(np.asarray(vertices, np.float64), np.asarray(faces, np.int64)))
    except ImportError:  # pragma: no cover - numpy fallback
        v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
        rows, cols, vals = [], [], []
        for k in range(3):
            i, j, o = f[:, (k + 1) % 3], f[:, (k + 2) % 3], f[:, k]
            e1, e2 = v[i] - v[o], v[j] - v[o]
            cot = np.einsum("ij,ij->i", e1, e2) / np.maximum(np.linalg.norm(np.cross(e1, e2), axis=1), 1e-300)
            w = 0.5 * np.clip(cot, -1e3, 1e3)
            rows += [i, j, i, j]
            cols += [j, i, i, j]
            vals += [w, w, -w, -w]
        n = len(v)
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def cmcf(vertices, faces, steps: int = 60, dt: float = 0.05, tol: float = 1e-7):
    """Conformalized mean curvature flow (Kazhdan et al. 2012), area normalized to 4π; returns ``(x, steps)``.

    ``dt`` is the implicit time step in units of the unit sphere's radius²; stops when the largest vertex
    move of a step falls below ``tol``.

    **Arguments:**

    - `vertices`: shape `(n, 3)`, float; `faces`: outward triangles `(f, 3)`, int.
    - `steps`: the flow's steps at most; `dt`: the time step; `tol`: the stopping move.

    **Returns:** `(x, steps)`: the flowed surface, shape `(n, 3)`, float64, area centroid at 0 and area 4π
    (not yet projected onto the sphere), and the steps taken.
    """
    f = np.asarray(faces, np.int64)
    x = _normalize(np.asarray(vertices, np.float64), f)
    L = cotan_laplacian(x, f)  # fixed: the cMCF modification
    it = 0
    for it in range(1, steps + 1):
        M = sp.diags(_lumped_mass(x, f))
        xn = spla.splu(sp.csc_matrix(M - dt * L)).solve(M @ x)
        xn = _normalize(xn, f)
        move = float(np.abs(xn - x).max())
        x = xn
        if move < tol:
            break
    return x, it


def project_to_sphere(x):
    """Central projection of the points onto the unit sphere around the origin.

    **Arguments:** `x`, shape `(n, 3)`, float, no row zero. **Returns:** shape `(n, 3)`.
    **Raises:** :class:`~voldist_jax.MapError` if a point is at the origin.

    >>> project_to_sphere(np.array([[2.0, 0.0, 0.0]])).tolist()
    [[1.0, 0.0, 0.0]]
    """
    r = np.linalg.norm(x, axis=1, keepdims=True)
    if np.any(r == 0):
        raise MapError(f"{int(np.sum(r == 0))} vertices sit at the sphere's center: no direction to project along")
    return x / r


def ball_automorphism(x, a):
    """The Möbius automorphism of the unit ball sending ``a`` to 0 (Ahlfors), applied to points ``x``.

    **Arguments:** `x`, points, shape `(n, 3)`, float; `a`, a point of the open ball, shape `(3,)`.

    **Returns:** φ_a(x), shape `(n, 3)`: the unit sphere onto itself, and `a` onto 0.

    >>> ball_automorphism(np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]]), [0.5, 0.0, 0.0]).tolist()
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    """
    a = np.asarray(a, np.float64)
    xa = x - a
    num = (1 - a @ a) * xa - np.sum(xa * xa, axis=1, keepdims=True) * a
    den = 1 - 2 * x @ a + (a @ a) * np.sum(x * x, axis=1)
    return num / den[:, None]


def area_centroid(u, faces, weights):
    """Centroid of the measure ``weights`` (one per face) placed at the face centroids of ``u``.

    **Arguments:** `u`, points `(n, 3)`; `faces`, triangles `(f, 3)`, int; `weights`, shape `(f,)`, positive
    sum.

    **Returns:** shape `(3,)`, float64.
    """
    return (weights[:, None] * u[faces].mean(1)).sum(0) / weights.sum()


def mobius_center(u, faces, weights, tol: float = 1e-6, max_steps: int = 100, max_norm: float = 0.9):
    """Iterate ball automorphisms until the ``weights``-centroid of the image is within ``tol`` of 0.

    ``weights`` are the source triangle areas (Baden et al. 2018).

    **Arguments:**

    - `u`: points on the unit sphere, shape `(n, 3)`, float; `faces`: triangles `(f, 3)`, int.
    - `weights`: shape `(f,)`, float, positive sum.
    - `tol`: the centroid's target norm; `max_steps`: automorphisms at most.
    - `max_norm`: |a| of one automorphism at most (a larger step can overshoot).

    **Returns:** `(u, steps, |centroid|)`: shape `(n, 3)`, float64, on the unit sphere; an int; a float.
    """
    mu = area_centroid(u, faces, weights)
    k = 0
    while np.linalg.norm(mu) > tol and k < max_steps:
        a = 0.75 * mu
        na = np.linalg.norm(a)
        if na > max_norm:
            a *= max_norm / na
        u = project_to_sphere(ball_automorphism(u, a))
        mu = area_centroid(u, faces, weights)
        k += 1
    return u, k, float(np.linalg.norm(mu))


# ---------------------------------------------------------------------------- fold repair
def _vertex_faces(faces, n):
    """CSR list of the faces around each vertex."""
    order = np.argsort(faces.ravel(), kind="stable")
    ptr = np.r_[0, np.cumsum(np.bincount(faces.ravel(), minlength=n))]
    return ptr, order // 3, order % 3


def _tangent_basis(nrm):
    t = np.array([1.0, 0, 0]) if abs(nrm[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(nrm, t)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(nrm, e1)


def _kernel_point(u, v, fids, corner, faces):
    """Move vertex ``v`` into the kernel of its star (gnomonic chart + LP); returns a new unit vector or None."""
    from scipy.optimize import linprog

    fv = faces[fids]
    b = fv[np.arange(len(fids)), (corner + 1) % 3]
    c = fv[np.arange(len(fids)), (corner + 2) % 3]
    ring = np.unique(np.r_[b, c])
    nrm = u[ring].sum(0)
    if np.linalg.norm(nrm) < 1e-12:
        return None
    nrm /= np.linalg.norm(nrm)
    e1, e2 = _tangent_basis(nrm)

    def chart(p):
        d = p @ nrm
        return np.c_[p @ e1, p @ e2] / d[:, None], d

    pb, db = chart(u[b])
    pc, dc = chart(u[c])
    if np.any(db <= 0.05) or np.any(dc <= 0.05):  # ring not in a hemisphere: gnomonic chart invalid
        return None
    # v must lie left of each directed edge b → c: cross(c − b, p − b) ≥ t |c − b|
    ed = pc - pb
    ln = np.linalg.norm(ed, axis=1)
    ln[ln == 0] = 1e-300
    # variables (px, py, t); maximize t
    A = np.c_[ed[:, 1], -ed[:, 0], ln]  # −cross(ed, p) + t|ed| ≤ −cross(ed, b)
    rhs = -(ed[:, 0] * pb[:, 1] - ed[:, 1] * pb[:, 0])
    span = float(np.ptp(np.r_[pb, pc], axis=0).max()) + 1e-12
    ctr = np.r_[pb, pc].mean(0)
    bounds = [(ctr[0] - 2 * span, ctr[0] + 2 * span), (ctr[1] - 2 * span, ctr[1] + 2 * span), (None, span)]
    res = linprog([0, 0, -1.0], A_ub=A, b_ub=rhs, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    p, t = res.x[:2], res.x[2]
    if t > 0:  # pull toward the ring centroid while keeping half the margin (smoother than the Chebyshev center)
        for s in (0.0, 0.5, 0.8, 0.95):
            q = s * p + (1 - s) * ctr if s > 0 else ctr
            marg = (ed[:, 0] * (q[1] - pb[:, 1]) - ed[:, 1] * (q[0] - pb[:, 0])) / ln
            if marg.min() >= 0.5 * t:
                p = q
                break
    w = nrm + p[0] * e1 + p[1] * e2
    return w / np.linalg.norm(w)


def repair_folds(u, faces, max_passes: int = 50, grow: int = 1):
    """Local untangling on the sphere: Gauss–Seidel kernel moves over the vertices of folded triangles.

    Each pass visits the vertices of folded triangles plus ``grow`` rings around them, in order of
    decreasing number of folded incident faces; a move is kept only if it does not increase the number of
    folded faces in the star.

    **Arguments:**

    - `u`: points on the unit sphere, shape `(n, 3)`, float (not modified).
    - `faces`: outward triangles, shape `(f, 3)`, int.
    - `max_passes`: passes at most; `grow`: rings around the folded triangles' vertices (more as passes
      stall).

    **Returns:** `(u, passes, n_moves)`: shape `(n, 3)`, float64, and two ints.
    """
    u = np.array(u, np.float64)
    n = len(u)
    ptr, vf, vc = _vertex_faces(faces, n)
    adj = sp.csr_matrix(
        (np.ones(3 * len(faces) * 2), (faces[:, [0, 1, 2, 1, 2, 0]].ravel(), faces[:, [1, 2, 0, 0, 1, 2]].ravel())),
        shape=(n, n),
    )
    moves = 0
    for it in range(1, max_passes + 1):
        bad = cone_dets(u, faces) <= 0
        if not bad.any():
            return u, it - 1, moves
        mark = np.zeros(n, bool)
        mark[faces[bad].ravel()] = True
        for _ in range(grow + min(it // 10, 3)):  # widen the region when passes stall
            mark |= (adj @ mark.astype(float)) > 0
        cand = np.flatnonzero(mark)
        nbad = np.bincount(faces[bad].ravel(), minlength=n)
        for v in cand[np.argsort(-nbad[cand], kind="stable")]:
            fids = vf[ptr[v] : ptr[v + 1]]
            before = int(np.sum(cone_dets(u, faces[fids]) <= 0))
            w = _kernel_point(u, v, fids, vc[ptr[v] : ptr[v + 1]], faces)
            if w is None:
                continue
            old = u[v].copy()
            u[v] = w
            if int(np.sum(cone_dets(u, faces[fids]) <= 0)) > before:
                u[v] = old
            else:
                moves += 1
    return u, max_passes, moves


# ---------------------------------------------------------------------------- driver
#: The choices of :func:`sphere_map`'s ``repair``.
REPAIRS = ("auto", "local", "garanzha", "none")


def sphere_map(
    vertices,
    faces,
    method: str = "cmcf",
    *,
    flow_steps: int = 30,
    dt: float = 0.2,
    flow_tol: float = 1e-3,
    mobius: bool = True,
    repair: str = "auto",
    max_passes: int = 10,
    local_limit: int = 50,
    check: bool = True,
    name: str = "surface",
):
    """Map a closed genus-0 outward-oriented triangle surface bijectively onto the unit sphere.

    ``method``: ``"cmcf"`` (conformalized mean curvature flow, then Möbius centering) or ``"tutte"``
    (spherical Tutte: projected uniform-Laplacian relaxation, re-centered each step, started from the cMCF
    image; Gotsman, Gu, Sheffer 2003 / Alexa 2003; measured much worse: 3233 of 13720 triangles folded on
    the repaired Sumner cat-02 against 7 for cMCF + Möbius).

    ``repair`` when folds remain: ``"local"`` (:func:`repair_folds`, NumPy/SciPy, ``max_passes``),
    ``"garanzha"`` (the Garanzha barrier over cone tets,
    :func:`voldist_jax.optim.untangle.unfold_surface_on_sphere`), ``"auto"`` (local if at most
    ``local_limit`` triangles are folded, then the Garanzha barrier if any remain) or ``"none"``.
    Returns ``(U, SphereMapReport)``; ``U[i]`` is the image of vertex ``i`` (unreferenced vertices map to
    NaN). Bijective ⇔ ``report.n_folded_after == 0`` (every cone tet positive).

    **Arguments:**

    - `vertices`: the surface's vertices, shape `(n, 3)`, float.
    - `faces`: its outward triangles, shape `(f, 3)`, int.
    - `method`: ``"cmcf"`` or ``"tutte"``.
    - `flow_steps`, `dt`, `flow_tol`: the flow's steps, time step and stopping move (:func:`cmcf`; a flow
      that turns inside out is retried with twice the steps at a quarter of the time step, twice).
    - `mobius`: run the Möbius centering.
    - `repair`: one of :data:`REPAIRS`; `max_passes`: the local repair's passes; `local_limit`: see above.
    - `check`: check the topology first (:func:`~voldist_jax.geometry.check_ball_topology`).
    - `name`: the surface's name in error messages.

    **Returns:** `(U, report)`: shape `(n, 3)`, float64, and the :class:`SphereMapReport`.
    **Raises:** :class:`~voldist_jax.SurfaceError` for a surface that is not a closed genus-0 manifold, or
    whose flow stays inside out.
    """
    t = {}
    t0 = time.perf_counter()
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if check:
        check_ball_topology(f, name)
    if method not in ("cmcf", "tutte"):
        raise SurfaceError(f"sphere_map: method must be 'cmcf' or 'tutte', got {method!r}")
    used = np.unique(f)
    remap = -np.ones(len(v), np.int64)
    remap[used] = np.arange(used.size)
    fl = remap[f]
    vl = v[used]
    src = _areas(vl, fl)
    if src.sum() <= 0:
        raise SurfaceError(f"{name}: total area is {src.sum()}")
    for attempt in range(3):  # a too large step can turn the flow inside out: retry with smaller steps
        x, fsteps = cmcf(vl, fl, flow_steps * 2**attempt, dt / 4**attempt, flow_tol)
        u = project_to_sphere(x)
        if cone_dets(u, fl).sum() > 0:
            break
    else:
        raise SurfaceError(
            f"{name}: the flow's sphere image is inside out even with time step {dt / 16:g} (are the faces inward "
            "oriented?)"
        )
    t["flow"] = time.perf_counter() - t0
    fold_flow = n_folded(u, fl)
    t1 = time.perf_counter()
    msteps, cn = 0, float(np.linalg.norm(area_centroid(u, fl, src)))
    if mobius:
        u, msteps, cn = mobius_center(u, fl, src)
    if method == "tutte":
        u, ts = spherical_tutte(u, fl)
        msteps += ts
    t["mobius"] = time.perf_counter() - t1
    fold_m = n_folded(u, fl)
    t2 = time.perf_counter()
    passes = moves = 0
    if repair not in REPAIRS:
        raise SurfaceError(f"sphere_map: repair must be one of {REPAIRS}, got {repair!r}")
    if fold_m and (repair == "local" or (repair == "auto" and fold_m <= local_limit)):
        u, passes, moves = repair_folds(u, fl, max_passes)
    t["repair_local"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    if repair in ("garanzha", "auto") and n_folded(u, fl):
        u, rounds = unfold_surface_on_sphere(vl, fl, u)
        passes += rounds
        method += "+garanzha"
    t["repair_garanzha"] = time.perf_counter() - t3
    d = cone_dets(u, fl)
    out = np.full_like(v, np.nan)
    out[used] = u
    rep = SphereMapReport(
        method, len(f), fold_flow, fold_m, int(np.sum(d <= 0)), fsteps, msteps, passes, moves, cn, float(d.min()), t
    )
    return out, rep


def spherical_tutte(u, faces, steps: int = 200, tol: float = 1e-9):
    """Projected Gauss–Jacobi relaxation ``u_i ← normalize(mean of neighbours)`` re-centered each step.

    The spherical analogue of Tutte's barycentric embedding (Gotsman, Gu, Sheffer 2003; Alexa 2003's
    re-centering keeps it from collapsing to a point).

    **Arguments:** `u`, points on the unit sphere `(n, 3)`, float; `faces`, triangles `(f, 3)`, int; `steps`,
    the relaxation's steps at most; `tol`, the largest move that stops it.

    **Returns:** `(u, steps)`: shape `(n, 3)`, float64, on the unit sphere, and the steps taken.
    """
    n = len(u)
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    A = sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    A.data[:] = 1.0
    deg = np.asarray(A.sum(1)).ravel()
    k = 0
    for k in range(1, steps + 1):
        un = project_to_sphere((A @ u) / deg[:, None])
        un = project_to_sphere(un - un.mean(0))
        move = float(np.abs(un - u).max())
        u = un
        if move < tol:
            break
    return u, k
