"""Compile once per size bucket (issue 33 item 1): the seconds of a second ``optimize_map`` call on another mesh
of the same size bucket, with the padding (``pad_buckets``) and without. Not a timed test.

Two meshes: ``cube_mesh(n)`` and the same with ``--split`` tets split at their centroids (other vertex and
tet counts, one bucket; its start inverts 2 tets, and the untangling runs unpadded: its programs compile again). Each mode runs in a fresh process with JAX's persistent compilation cache off: the
first call compiles; the second, on the other mesh, is the figure (padded, it should compile nothing). Also
printed: the programs JAX compiled during the second call and the seconds of the first.

With ``--parametrize``: the same for ``parametrize`` (Newton, held then sliding boundary), the second mesh
also with ``--split`` boundary triangles split at their centroids (other boundary sizes too); printed per
stage, the seconds of the second call. Both meshes must fall in one bucket of every padded stage (the
volume, the surface's vertices and triangles, after parametrize's refinements): ``--n 6 --split 3`` does;
``--n 7`` and ``--n 8`` with 5 splits cross a rung (the surface's triangles, 588 → 598 across 590; the vertices
across 737), and the second call's compile list shows it.

    python benchmarks/bench_buckets.py [--n 7] [--split 5] [--steps 20] [--solvers lbfgs newton]
        [--parametrize] [--write-results]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from _results import add_write_results_flag, write_results

_CHILD = r"""
import json, logging, sys, time
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import voldist_jax as vj

n, n_split, steps, solver, pad = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5] == "1"

def split(mesh, k):
    t, c = mesh.tets[k], mesh.n_vertices
    pts = np.vstack([mesh.points, mesh.points[t].mean(axis=0)])
    new = [[c, t[1], t[2], t[3]], [t[0], c, t[2], t[3]], [t[0], t[1], c, t[3]], [t[0], t[1], t[2], c]]
    return vj.TetMesh(pts, np.vstack([np.delete(mesh.tets, k, axis=0), new]))

a = vj.cube_mesh(n)
b = a
interior = np.flatnonzero(~a.is_boundary_vertex[a.tets].all(axis=1))
for k in interior[np.linspace(0, interior.size - 1, n_split).astype(int)][::-1]:  # from the back: ids stay valid
    b = split(b, int(k))
names = []

class H(logging.Handler):
    def emit(self, r):
        if r.msg.startswith("Compiling %s"):
            names.append(str(r.args[0]))

log = logging.getLogger("jax._src.interpreters.pxla")
log.addHandler(H(logging.DEBUG)); log.setLevel(logging.DEBUG)
stages = {}
if solver == "parametrize":
    from voldist_jax.parametrization import PARAMETRIZE_OPTIMIZE, ParametrizeOptions, parametrize

    for k in range(n_split):  # boundary triangles split at their centroids: one more boundary vertex each
        f = b.boundary_faces[(k * 7919) % b.boundary_faces.shape[0]]
        ti = int(np.flatnonzero(np.isin(b.tets, f).sum(axis=1) == 3)[0])
        c, t = b.n_vertices, b.tets[ti]
        pts = np.vstack([b.points, b.points[f].mean(axis=0)])
        b = vj.TetMesh(pts, np.vstack([np.delete(b.tets, ti, axis=0), [np.where(t == v, c, t) for v in f]]))
    popt = vj.OptimizeOptions.from_kwargs(PARAMETRIZE_OPTIMIZE, max_steps=steps, pad_buckets=pad)
    run = lambda m: parametrize(m, ParametrizeOptions(), popt, progress=lambda s: None)
else:
    kw = dict(solver=solver, max_steps=steps, pad_buckets=pad, progress=lambda s: None)
    run = lambda m: vj.optimize_map(m, vj.cube_ball_map(m.points), **kw)
t = time.perf_counter(); ra = run(a); first = time.perf_counter() - t
names.clear()
t = time.perf_counter(); rb = run(b); second = time.perf_counter() - t
if solver == "parametrize":
    stages = {k: round(v["seconds"], 2) for k, v in rb.stages.items() if isinstance(v, dict) and "seconds" in v}
    rb = rb.optimize
print(json.dumps({"first": first, "second": second, "compiled": len(names), "steps": rb.steps,
                  "sizes": [a.n_vertices, a.n_tets, b.n_vertices, b.n_tets], "energy": rb.energy_after, "names": names,
                  "stages": stages}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=7, help="cube_mesh(n)")
    ap.add_argument("--split", type=int, default=5, help="tets of the second mesh split at their centroids")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--solvers", nargs="+", default=["lbfgs", "newton"])
    ap.add_argument("--parametrize", action="store_true", help="parametrize (held then sliding Newton) instead")
    add_write_results_flag(ap)
    args = ap.parse_args()
    if args.parametrize:
        args.solvers = ["parametrize"]
    env = {**os.environ, "VOLDIST_COMPILE_CACHE": "0", "JAX_ENABLE_COMPILATION_CACHE": "false"}
    rows = []
    for solver in args.solvers:
        for pad in (False, True):
            cmd = [sys.executable, "-c", _CHILD, str(args.n), str(args.split), str(args.steps), solver, str(int(pad))]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            na, ta, nb, tb = r["sizes"]
            row = [solver, "on" if pad else "off", f"{na}/{ta} → {nb}/{tb}", f"{r['first']:.2f}", f"{r['second']:.2f}",
                   r["compiled"], r["steps"], f"{r['energy']:.10g}"]  # fmt: skip
            rows.append(row)
            if r["compiled"]:
                print("  compiled:", ", ".join(sorted(set(r["names"]))), flush=True)
            if r["stages"]:
                print("  stages of the second call, s:", r["stages"], flush=True)
            print(" | ".join(str(c) for c in row), flush=True)
    headers = ["solver", "pad_buckets", "vertices/tets", "first call s", "second call s", "compiled in 2nd",
               "steps", "energy (2nd)"]  # fmt: skip
    notes = [
        "second call: optimize_map on the other mesh of the bucket in the same process, after the first; "
        "persistent compilation cache off; each mode in a fresh process",
        "compiled in 2nd: JAX programs compiled during the second call (its 'Compiling ...' debug lines)",
    ]
    if args.write_results:
        write_results("buckets_parametrize" if args.parametrize else "buckets", headers, rows, notes)


if __name__ == "__main__":
    main()
