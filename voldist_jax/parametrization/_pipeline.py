"""Injective parametrization of a genus-0 volume onto a ball, and the shape descriptors of Eq. 18–19.

:func:`parametrize` runs the whole job on a tet mesh:

1. **Topology first.** The boundary must be one closed 2-manifold of genus 0
   (:func:`~voldist_jax.geometry._topology.check_ball_topology`); otherwise no map onto the ball is
   injective, and the error names the components, non-manifold edges and genus.
2. **Boundary onto the sphere, bijective by construction.** Conformalized mean-curvature flow,
   Möbius centering and fold repair (:func:`~._sphere_map.sphere_map`), with the
   Garanzha barrier over cone tets (:func:`~voldist_jax.optim.untangle.unfold_surface_on_sphere`) where local repair
   does not suffice. The sphere has the radius of the source's smallest enclosing sphere, so k = 1
   (Eq. 21) and C compares across shapes, and its center at the source's centroid.
   Then the conformal crowding of protrusions is evened out (:func:`~._relax.relax_surface_on_sphere`:
   Newton on the cone tets' symmetric Dirichlet energy, the vertices sliding, no triangle folding).
3. **Interior start.** Every interior edge between two boundary vertices is split first
   (:func:`~._refine.split_boundary_chords`: with the boundary on the sphere such a chord is fixed,
   and the tets around it may have no untangled position). Then the harmonic extension of that
   boundary map (Dirichlet data), or the radial map of Eq. 24 (``start='radial'``) for comparison.
4. **Untangle and minimize ΣK + λC** (Eq. 28) with :func:`~._driver.optimize_map`. With
   ``solver='newton'`` (the default) and a sliding boundary: untangle with the boundary held, and
   where that stalls split the interior edges of the tets left inverted
   (:func:`~._refine.refine_around`) and untangle again; then Newton with the boundary held, then
   sliding on the sphere. Otherwise one call with the boundary sliding (or held bitwise with
   ``boundary='fixed'``).

The map is *injective* when no tet has det ≤ 0 (the relative rule of
:func:`~voldist_jax.is_inverted`) and no boundary triangle faces the sphere's center.
:func:`shape_descriptors` turns it into upper estimates of the qc and qi coefficients
K(D, B³) and C(D, B³) (Eq. 18–19): the maximum and the cell average of K and C.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .._errors import MapError
from ..core import TetMesh, compiled_fields, in_float64, measure, smallest_enclosing_sphere
from ..geometry import ball_map, check_ball_topology, refine_around, resolve_center, split_boundary_chords
from ..optim import OptimizeOptions, optimize_map, untangle_map
from ..optim.untangle import cone_volumes
from ._harmonic import harmonic_extension
from ._options import HELD_RTOL, PARAMETRIZE_OPTIMIZE, QUICK_PATCH_RINGS, ParametrizeOptions
from ._relax import relax_surface_on_sphere
from ._sphere_map import area_share, sphere_map

logger = logging.getLogger("voldist_jax")


@dataclasses.dataclass
class ParametrizeResult:
    """What :func:`parametrize` returns; :meth:`as_dict` is the JSON report.

    **Fields:**

    - `mesh`: the source :class:`~voldist_jax.TetMesh` the map is defined on (refined if chords or
      all-boundary tets were split), `n'` vertices.
    - `points`: the image points, shape `(n', 3)`, float64: an injective map onto the ball if `injective`.
    - `start_points`: the start map on `mesh`, shape `(n', 3)`, float64.
    - `center`: the ball's center (the source's centroid), shape `(3,)`, float64; `radius`: its radius (the
      source's smallest enclosing sphere's), a float.
    - `injective`: no tet inverted (the relative rule) and no boundary triangle folded.
    - `n_inverted_after`: tets inverted in the result.
    - `folded_boundary_before`, `folded_boundary_after`: boundary triangles facing the center in the start
      map and in the result.
    - `genus`: the boundary's genus (0).
    - `boundary_method`: how the boundary reached the sphere (:attr:`SphereMapReport.method`, or the
      radial map).
    - `stages`: steps and seconds of each stage, by name.
    - `summary_start`, `summary`: :func:`~voldist_jax.measure` summaries of the start map and of the result.
    - `optimize`: the last stage's :class:`~voldist_jax.OptimizeResult`.
    - `sphere_report`: the :class:`SphereMapReport` of the boundary map.
    - `seconds`: the wall time of the whole call.
    """

    mesh: TetMesh
    points: np.ndarray
    start_points: np.ndarray
    center: np.ndarray
    radius: float
    injective: bool
    n_inverted_after: int
    folded_boundary_before: int
    folded_boundary_after: int
    genus: int
    boundary_method: str
    stages: dict
    summary_start: dict
    summary: dict
    optimize: Any
    sphere_report: Any
    seconds: float

    def as_dict(self) -> dict:
        """The JSON report: the result's summary figures, the verdict, the stages, the ball (`center`,
        `radius`), the descriptors (if injective), both summaries and the optimizer's own report."""
        s = self.summary
        out = {k: s.get(k) for k in ("n_tets", "K_mean", "K_max", "C_mean", "C_max", "K_p50", "C_p50")}
        out.update(
            n_inverted_after=self.n_inverted_after,
            injective=self.injective,
            seconds=self.seconds,
            genus=self.genus,
            boundary_method=self.boundary_method,
            folded_boundary_before=self.folded_boundary_before,
            folded_boundary_after=self.folded_boundary_after,
            stages=self.stages,
            center=self.center.tolist(),
            radius=self.radius,
            descriptors=shape_descriptors(s) if self.injective else None,
            start=self.summary_start,
            after=self.summary,
            optimize=self.optimize.as_dict(),
        )
        return out


def shape_descriptors(summary: dict) -> dict:
    """Upper estimates of the qc and qi coefficients of Eq. 18–19 from an *injective* map onto the ball.

    K(D, B³) = inf K(f) ≤ K(f) = max_v K(f, v), and likewise C(D, B³) ≤ max_v C(f, v); the cell
    averages K̄, C̄ (Eq. 26–27) are the paper's descriptors of the same map.

    **Arguments:** `summary`, a :func:`~voldist_jax.measure` summary (at least `K_max`, `K_mean`, `C_max`,
    `C_mean`).

    **Returns:** a dict of four floats:

    >>> shape_descriptors({"K_max": 3.0, "K_mean": 1.5, "C_max": 2.0, "C_mean": 1.2})
    {'K_D_B3_upper': 3.0, 'C_D_B3_upper': 2.0, 'K_mean': 1.5, 'C_mean': 1.2}
    """
    return {
        "K_D_B3_upper": summary["K_max"],
        "C_D_B3_upper": summary["C_max"],
        "K_mean": summary["K_mean"],
        "C_mean": summary["C_mean"],
    }


def _verdict(res, center) -> tuple[dict, int, bool]:
    """An optimize result's measure summary, folded boundary triangles, and whether it is injective (no
    inverted tet by its own count nor by the relative rule, no folded boundary triangle)."""
    summary = measure(res.mesh, res.points, rest=res.rest).summary  # the optimizer's rest geometry of res.mesh
    fold = folded_boundary(res.mesh, res.points, center)
    return summary, fold, res.n_inverted_after == 0 and summary["n_inverted"] == 0 and fold == 0


def folded_boundary(mesh: TetMesh, y, center) -> int:
    """Boundary triangles whose image faces the sphere's center (cone tet volume ≤ 0).

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.TetMesh` (`n` vertices).
    - `y`: image points, shape `(n, 3)`, float.
    - `center`: the sphere's center, shape `(3,)`, float.

    **Returns:** the count, an int.
    """
    return int(np.sum(cone_volumes(np.asarray(y) - center, mesh.boundary_faces) <= 0))


class Stages:
    """The one helper that times and records a pipeline's stages (the ``stages`` of a result's JSON).

    >>> st = Stages()
    >>> with st.time("start") as entry:
    ...     entry["kind"] = "harmonic"
    >>> sorted(st.record["start"])
    ['kind', 'seconds']
    """

    def __init__(self) -> None:
        self.record: dict[str, Any] = {}

    @contextlib.contextmanager
    def time(self, name: str):
        """Time the block as stage ``name``; the block may add figures to the dict it receives."""
        t = time.perf_counter()
        entry: dict[str, Any] = {}
        yield entry
        self.record[name] = {"seconds": time.perf_counter() - t, **entry}

    def result(self, name: str, res) -> None:
        """Record an :class:`~voldist_jax.optim.OptimizeResult` as stage ``name``: its seconds, steps, rounds."""
        self.record[name] = {"seconds": res.seconds, "steps": res.steps, "untangle_rounds": res.untangle_iterations}


@in_float64  # the injectivity verdict (the relative flatness rule) must not depend on the caller's x64 setting
def parametrize(
    mesh: TetMesh,
    options: ParametrizeOptions | None = None,
    optimize: OptimizeOptions | None = None,
    *,
    progress: Callable[[str], Any] | None = None,
) -> ParametrizeResult:
    """Map the volume of ``mesh`` injectively onto a ball and minimize ΣK + λC (see the module docstring).

    The stages: sphere boundary → start map → (Newton, sliding boundary:) untangle with the boundary held →
    held Newton → sliding Newton → verdict. Never raises because the result is not injective: ``injective``
    says so.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.TetMesh`; its boundary must be one closed genus-0 surface.
    - `options`: a :class:`ParametrizeOptions` (the start map); default `ParametrizeOptions()`.
    - `optimize`: the optimizer's :class:`~voldist_jax.OptimizeOptions`; default :data:`PARAMETRIZE_OPTIMIZE`.
    - `progress`: a callable receiving each progress line; default the `voldist_jax` logger.

    **Returns:** a :class:`ParametrizeResult`: the map `points` `(n', 3)` on its (refined) `mesh`, the verdict
    and the stages.

    **Raises:** :class:`~voldist_jax.SurfaceError` if the boundary is not one closed genus-0 manifold.
    """
    opt, oopt = options or ParametrizeOptions(), optimize or PARAMETRIZE_OPTIMIZE
    log = progress if progress is not None else logger.info
    t0, st = time.perf_counter(), Stages()
    topo = check_ball_topology(mesh.boundary_faces, mesh.name)
    radius = smallest_enclosing_sphere(mesh.points)[1]  # the ball as large as the source: k = 1 (Eq. 21)
    center = resolve_center(mesh, "centroid")  # the radial start casts its rays from the centroid
    mesh = _split_chords(mesh, opt, st, log)
    u, srep = _sphere_boundary(mesh, opt, st, log, oopt.pad_buckets)
    y0, method = _start_map(mesh, u, srep, opt, center, radius, st)
    start, fold0 = measure(mesh, y0).summary, folded_boundary(mesh, y0, center)
    log(f"start ({opt.start}): {start['n_inverted']} of {mesh.n_tets} tets inverted, {fold0} boundary triangles folded")
    if fold0 and oopt.boundary == "fixed":  # a held boundary keeps its folds: on the sphere the cone tets unfold it
        log(f"{fold0} folded boundary triangles: the boundary slides on the sphere instead")
        oopt = dataclasses.replace(oopt, boundary="sphere")
    if oopt.solver == "newton" and oopt.boundary == "sphere" and not fold0:
        # untangling against a fixed convex boundary is the robust part; then the boundary slides from there
        mesh, y_unt, init = _untangle_held(mesh, y0, oopt, opt, st, log)
        held = _held_newton(mesh, y_unt, init, oopt, st, log)
        res, (after, fold1, injective) = _sliding_newton(held, oopt, center, st, log)
    else:
        res = optimize_map(mesh, y0, oopt, progress=log)
        after, fold1, injective = _verdict(res, center)
    st.result("optimize", res)
    return ParametrizeResult(
        mesh=res.mesh, points=res.points, start_points=res.init, center=np.asarray(center), radius=float(radius),
        injective=bool(injective), n_inverted_after=max(res.n_inverted_after, int(after["n_inverted"])),
        folded_boundary_before=fold0, folded_boundary_after=fold1, genus=int(topo.genus or 0),
        boundary_method=method, stages=st.record, summary_start=start, summary=after, optimize=res,
        sphere_report=srep, seconds=time.perf_counter() - t0,
    )  # fmt: skip


def _split_chords(mesh: TetMesh, opt: ParametrizeOptions, st: Stages, log) -> TetMesh:
    """Split every interior edge between two boundary vertices (a fixed chord once the boundary is on the sphere)."""
    if not opt.split_chords:
        return mesh
    n_tets0 = mesh.n_tets
    with st.time("refine") as entry:
        mesh, _, n_new = split_boundary_chords(mesh, mesh.points)
        entry.update(new_vertices=n_new, tets=[n_tets0, mesh.n_tets])
    if n_new:
        log(f"split {n_new} interior edges between boundary vertices: {n_tets0} → {mesh.n_tets} tets")
    return mesh


def _sphere_boundary(mesh: TetMesh, opt: ParametrizeOptions, st: Stages, log, pad_buckets: bool = True):
    """The boundary onto the unit sphere (bijective), then relaxed there; returns (u per boundary vertex, report)."""
    bnd, faces = _boundary_faces(mesh)
    with st.time("sphere_map") as entry:
        u, srep = sphere_map(mesh.points[bnd], faces, flow_steps=opt.flow_steps, dt=opt.flow_dt, check=False,
                             name=mesh.name)  # fmt: skip
        entry.update(
            flow_steps=srep.flow_steps, mobius_steps=srep.mobius_steps, repair_passes=srep.repair_passes,
            folded_after_flow=srep.n_folded_flow, folded_after_mobius=srep.n_folded_mobius,
            folded_after_repair=srep.n_folded_after,
        )  # fmt: skip
    log(str(srep))
    if opt.relax_steps and srep.n_folded_after == 0:
        with st.time("sphere_relax") as entry:
            share0 = area_share(mesh.points[bnd], faces, u)
            u, steps = relax_surface_on_sphere(mesh.points[bnd], faces, u, max_steps=opt.relax_steps, log=log,
                                               pad_buckets=pad_buckets)  # fmt: skip
            share1 = area_share(mesh.points[bnd], faces, u)
            entry.update(
                steps=steps,
                area_share_min=[float(share0.min()), float(share1.min())],
                area_share_p50=[float(np.median(share0)), float(np.median(share1))],
            )
        log(
            f"sphere map relaxed in {steps} Newton steps: smallest triangle area share {share0.min():.3g} → "
            f"{share1.min():.3g}, median {np.median(share0):.3g} → {np.median(share1):.3g}"
        )
    return u, srep


def _boundary_faces(mesh: TetMesh) -> tuple[np.ndarray, np.ndarray]:
    """The boundary vertices and the boundary faces in their local numbering."""
    bnd = mesh.boundary_vertices
    local = np.full(mesh.n_vertices, -1)
    local[bnd] = np.arange(bnd.size)
    return bnd, local[mesh.boundary_faces]


def _start_map(mesh: TetMesh, u, srep, opt: ParametrizeOptions, center, radius, st: Stages):
    """The interior start: the harmonic extension of the sphere map, or the radial map (Eq. 24)."""
    with st.time("start") as entry:
        if opt.start == "harmonic":
            y0, method = harmonic_extension(mesh, center + radius * u, laplacian=opt.laplacian), srep.method
        else:
            y0, method = ball_map(mesh, center="centroid", radius=radius), "radial (Eq. 24)"
        if not np.isfinite(y0).all():
            raise MapError(f"{mesh.name}: the {opt.start} start map has non-finite points")
        entry["kind"] = opt.start
    return y0, method


def _untangle_held(mesh: TetMesh, y0, oopt: OptimizeOptions, opt: ParametrizeOptions, st: Stages, log):
    """Untangle with the sphere map's boundary held: local moves and patches first; where they stall, split the
    edges of the tets left inverted (new interior vertices there) and try again; the global rounds only in the
    last try, or at once when more than 1000 tets stay inverted. Returns (mesh, map, start map on that mesh)."""
    y, init = y0, None
    tries, full = 0, opt.refine_rounds == 0
    with st.time("untangle_held") as entry:
        while True:
            rings = oopt.untangle_patch_rings if full else min(QUICK_PATCH_RINGS, oopt.untangle_patch_rings)
            held = dataclasses.replace(oopt, boundary="fixed", untangle_steps=oopt.untangle_steps if full else 0,
                                       untangle_patch_rings=rings)  # fmt: skip
            unt = untangle_map(mesh, y, held, progress=log)
            init = unt.init if init is None else init  # the start map on the (all-boundary split) mesh
            mesh, y = unt.mesh, unt.points
            bad = np.flatnonzero(np.asarray(compiled_fields(unt.rest, y)["inverted_t"]))  # fields only
            if bad.size == 0 or full:
                break
            full = bad.size > 1000  # too many to refine: one more try, with the global rounds
            if not full:
                mesh, ry, n_new = refine_around(mesh, np.hstack([y, init]), bad)  # the start map alongside
                log(f"{bad.size} tets still inverted: split their {n_new} interior edges and untangle again")
                st.record.setdefault("refine_inverted", []).append({"inverted": int(bad.size), "new_vertices": n_new})
                y, init = ry[:, :3], ry[:, 3:]
                tries += 1
                full = tries == opt.refine_rounds  # the last try also runs the global rounds
        entry["tries"] = tries + 1
    return mesh, y, init


def _held_newton(mesh: TetMesh, y, init, oopt: OptimizeOptions, st: Stages, log):
    """ΣK + λC with the boundary held: a start for the sliding stage, so a looser stopping test."""
    held_opt = dataclasses.replace(
        oopt,
        boundary="fixed",
        rtol=max(oopt.rtol, HELD_RTOL),
        split_boundary_tets=False,
        untangle_steps=0,
        target="mean",  # a start for the sliding stage, which targets the max if asked
    )
    held = dataclasses.replace(optimize_map(mesh, y, held_opt, progress=log), init=init)
    st.result("optimize_held", held)
    return held


def _sliding_newton(held, oopt: OptimizeOptions, center, st: Stages, log):
    """From the held map the boundary slides on the sphere (its untangling can move boundary vertices too);
    the held map is kept if only it is injective. Returns (result, its verdict)."""
    log(f"the boundary slides on the sphere now ({held.n_inverted_after} tets inverted)")
    slide = dataclasses.replace(oopt, split_boundary_tets=False)  # the held stage split them
    res = optimize_map(held.mesh, held.points, slide, progress=log)
    res = dataclasses.replace(res, init=held.init, n_inverted_start=held.n_inverted_start)
    verdict = _verdict(res, center)
    if not verdict[2] and (held_verdict := _verdict(held, center))[2]:
        log("the sliding stage's map is not injective; the held stage's map is kept")
        st.record["sliding_rejected"] = True
        return held, held_verdict
    return res, verdict
