"""Sphere map + harmonic extension vs the radial ball map, on real shapes (issue 10).

For each shape: tets, boundary topology, mesher, repair Hausdorff, sphere-map folds (after Möbius, after
repair), seconds, and inverted tets of (i) ``ball_map(mesh, center='centroid')`` and (ii) the sphere map of
the boundary + harmonic extension (uniform and cotangent Laplacian).

    PYTHONPATH=. python benchmarks/bench_sphere_map.py [--edge 0.04] [--only NAME ...]

Data: ``$VOLDIST_DATA`` or ``../shared/data``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

import numpy as np
from _results import add_write_results_flag, write_results

import voldist_jax as vj
from voldist_jax.geometry import read_surface, repair_surface, surface_topology, tetrahedralize_keeping_topology
from voldist_jax.parametrization import harmonic_extension, sphere_map

DATA = Path(os.environ.get("VOLDIST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
TETS = ["bunny_attributes.t", "lion_volume.t", "hippo.t"]
SURFACES = (
    [f"sumner-cat/cat-{k}.obj" for k in ("reference", "01", "02", "03")]
    + [f"sumner-lion/lion-{k}.obj" for k in ("reference", "01", "02", "03")]
    + ["misc/spot.obj", "misc/bunny_oded.obj", "camel-gallop/camel-gallop-03.off"]
)


def n_inverted(mesh, y) -> int:
    return int(np.sum(vj.signed_volumes(y, mesh.tets) <= 0))


def load(name: str, edge: float):
    """(mesh, mesher, Hausdorff-rel or None)."""
    if name.endswith(".t"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return vj.read_mesh(DATA / "tets" / "qc_tool" / name), "given", None
    s = read_surface(DATA / "surfaces" / name)
    v, f, rep = repair_surface(s.vertices, s.faces, name=name)
    mesh, trep = tetrahedralize_keeping_topology(v, f, edge, name=Path(name).stem)
    why = "" if len(trep.attempts) == 1 else " (pytetwild boundary not a sphere)"
    return mesh, trep.mesher + why, rep.hausdorff_rel


def row(name: str, edge: float) -> str:
    t0 = time.perf_counter()
    mesh, mesher, haus = load(name, edge)
    t_mesh = time.perf_counter() - t0
    topo = surface_topology(mesh.boundary_faces, mesh.n_vertices)
    topo_s = "sphere" if topo.is_sphere else topo.describe()
    if not topo.is_sphere:
        return f"| {name} | {mesh.n_tets} | {topo_s} | {mesher} | | | | | | |"
    t1 = time.perf_counter()
    U, srep = sphere_map(mesh.points, mesh.boundary_faces, name=name)
    t_sph = time.perf_counter() - t1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        radial = n_inverted(mesh, vj.ball_map(mesh, center="centroid"))
    harm = {k: n_inverted(mesh, harmonic_extension(mesh, U, k)) for k in ("uniform", "cotan")}
    h = "" if haus is None else f"{haus:.1e}"
    return (
        f"| {name} | {mesh.n_tets} | {topo_s} | {mesher} | {h} | {srep.n_folded_mobius} → {srep.n_folded_after}"
        f" ({srep.method}) | {t_mesh:.1f} / {t_sph:.1f} | {radial} | {harm['uniform']} | {harm['cotan']} |"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edge", type=float, default=0.04, help="target edge length / bbox diagonal")
    ap.add_argument("--only", nargs="*", help="substrings of the shape names to run")
    add_write_results_flag(ap)
    a = ap.parse_args(argv)
    names = [n for n in TETS + SURFACES if not a.only or any(s in n for s in a.only)]
    header = (
        "| shape | tets | boundary | mesher | Hausdorff/diag | sphere folded (Möbius → repaired) | s mesh / sphere "
        "| inverted radial | inverted sphere+harmonic (uniform) | (cotan) |"
    )
    print(header)
    lines = []
    print("|---|---|---|---|---|---|---|---|---|---|", flush=True)
    for n in names:
        try:
            lines.append(row(n, a.edge))
        except vj.VoldistError as e:
            lines.append(f"| {n} | error: {type(e).__name__}: {str(e)[:300]} |")
        print(lines[-1], flush=True)
    if a.write_results:
        cells = lambda line: [c.strip() for c in line.strip().strip("|").split(" | ")]
        write_results(
            "sphere_map", cells(header), [cells(ln) for ln in lines], (f"edge length {a.edge} of the diagonal",)
        )


if __name__ == "__main__":
    main()
