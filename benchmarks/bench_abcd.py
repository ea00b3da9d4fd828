"""Untangling and optimizing ABCD's 3D problems with positional constraints (not a timed test).

ABCD (Naitsat et al. 2020, AlexNaitsat/ABCD_Algorithm) ships three 3D maps with inverted tets.
Its demo script (``ABCD_PN_demo.m``) runs them with ``free_bnd = 1`` and:

* ``wrench_bended_3d``: the anchors of ``wrench_bended_3d_anchors.mat`` (variable ``wrnech_bended_anchors``);
* ``twisted_3d_bar_30K``: the anchors of ``bar_30K_anchors.mat``;
* ``twisted_3d_bar_12K``: ``fixed_vertices = []`` (unconstrained: the whole mesh is free).

We do the same: ``optimize_map(..., boundary='free', fixed=anchors)`` (no anchors: nothing is held),
and report the time, the steps, the inverted count of the result (the relative ``is_inverted``
rule, and det <= 0) and the final distortion.

    .venv/bin/python benchmarks/bench_abcd.py                     # all three, 100 steps each
    .venv/bin/python benchmarks/bench_abcd.py --only 12K --max-steps 50
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from _results import add_write_results_flag, write_results

DATA = Path(os.environ.get("VOLDIST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "tets" / "abcd"

CASES = [  # (label, stem, anchors file or None)
    ("12K bar", "twisted_3d_bar_12K", None),
    ("30K bar", "twisted_3d_bar_30K", "bar_30K_anchors.mat"),
    ("wrench", "wrench_bended_3d", "wrench_bended_3d_anchors.mat"),
]


def run_case(label, stem, anchors, max_steps, level, untangle_steps=20, untangle_eps0=0.01, verbose=False):
    import voldist_jax as vj
    from voldist_jax.geometry import read_vertex_ids

    mesh, y0 = vj.read_pair(DATA / f"{stem}_s.mat", DATA / f"{stem}_t.mat")
    fixed = read_vertex_ids(DATA / anchors, n_vertices=mesh.n_vertices) if anchors else None
    start = vj.measure(mesh, y0).summary
    t = time.perf_counter()

    def progress(msg):
        if verbose:
            print(f"[{label} {time.perf_counter() - t:7.1f} s] {msg}", flush=True)

    res = vj.optimize_map(
        mesh,
        y0,
        boundary="free",
        fixed=fixed,
        max_steps=max_steps,
        level=level,
        untangle_steps=untangle_steps,
        untangle_eps0=untangle_eps0,
        progress=progress,
    )
    wall = time.perf_counter() - t
    after = vj.measure(res.mesh, res.points).summary
    held_ok = fixed is None or bool((res.points[fixed] == y0[fixed]).all())
    det_le0 = int((vj.signed_volumes(res.points, res.mesh.tets) <= 0).sum())
    return {
        "case": label,
        "tets": mesh.n_tets,
        "fixed": 0 if fixed is None else int(fixed.size),
        "inv_start": start["n_inverted"],
        "inv_after": after["n_inverted"],
        "det<=0": det_le0,
        "untangled": res.untangled,
        "held bitwise": held_ok,
        "unt rounds": res.untangle_iterations,
        "steps": res.steps,
        "seconds": round(wall, 1),
        "K_mean": after["K_mean"],
        "K_max": after["K_max"],
        "C_mean": after["C_mean"],
    }


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # the measures in float64, like the optimizer
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_write_results_flag(ap)
    ap.add_argument("--max-steps", type=int, default=100)
    ap.add_argument("--level", default="both", choices=("vertex", "tet", "both"))
    ap.add_argument("--only", help="run the cases whose label contains this text")
    ap.add_argument("--verbose", action="store_true", help="print the optimizer's progress lines with times")
    ap.add_argument("--untangle-steps", type=int, default=20, help="outer Garanzha rounds (the option's default 20)")
    ap.add_argument(
        "--untangle-eps0", type=float, default=0.01, help="first ε (default 0.01; a badly tangled start needs ~10)"
    )
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"ABCD data not found under {DATA} (set VOLDIST_DATA)", file=sys.stderr)
        return 2
    rows = []
    for label, stem, anchors in CASES:
        if args.only and args.only not in label:
            continue
        r = run_case(
            label, stem, anchors, args.max_steps, args.level, args.untangle_steps, args.untangle_eps0, args.verbose
        )
        rows.append(r)
        print(r, flush=True)
    keys = list(rows[0])
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)
    width = {k: max(len(k), *(len(fmt(r[k])) for r in rows)) for k in keys}
    print(" | ".join(k.ljust(width[k]) for k in keys))
    print("-|-".join("-" * width[k] for k in keys))
    for r in rows:
        print(" | ".join(fmt(r[k]).ljust(width[k]) for k in keys))
    if args.write_results:
        notes = (
            f"{args.max_steps} optimizer steps, level {args.level}, boundary free, ABCD's anchors held bitwise; "
            "inverted: the measure's relative rule (det ≤ ε^0.75·σ1³); seconds: untangling + steps",
        )
        write_results("abcd", keys, [[fmt(r[k]) for k in keys] for r in rows], notes)
    return 0 if all(r["inv_after"] == 0 and r["held bitwise"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
