"""``map_between`` on one pair with both ball maps cached (issue 32 item 5: ≤ 60 s at about 8k tets each on
the 2-core machine). Not a timed test.

The two shapes are meshed (topology-keeping path, ``--target-tets``), parametrized once (not timed: the ball
maps are cached in ``--cache``), then ``map_between`` runs twice on the cached ball maps; the second run is
the figure (the first includes JAX compilation).

    python benchmarks/bench_between.py [--a sumner-cat/cat-01.obj] [--b sumner-cat/cat-02.obj]
        [--target-tets 8000] [--target mean|max] [--cache DIR] [--verbose] [--write-results]

Data: ``$VOLDIST_DATA`` or ``../shared/data``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from _results import add_write_results_flag, write_results

DATA = Path(os.environ.get("VOLDIST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", default="sumner-cat/cat-01.obj")
    ap.add_argument("--b", default="sumner-cat/cat-02.obj")
    ap.add_argument("--target-tets", type=int, default=8000)
    ap.add_argument("--target", default="mean", choices=("mean", "max"))
    ap.add_argument("--cache", default="runs/bench_between")
    ap.add_argument("--runs", type=int, default=2, help="map_between runs on the cached ball maps (the first compiles)")
    ap.add_argument("--verbose", action="store_true", help="print map_between's progress lines, timed")
    add_write_results_flag(ap)
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    from voldist_jax.geometry import mesh_surface_keeping_topology
    from voldist_jax.parametrization import BallMap, BetweenOptions, ball_map_of, map_between

    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    balls = []
    for rel in (args.a, args.b):
        path = cache / f"{Path(rel).stem}_{args.target_tets}.npz"
        if path.exists():
            balls.append(BallMap.load(path))
            continue
        mesh, _, _ = mesh_surface_keeping_topology(DATA / "surfaces" / rel, 0.04, target_tets=args.target_tets)
        t = time.perf_counter()
        b = ball_map_of(mesh, progress=lambda s: None)
        print(
            f"{rel}: {mesh.n_tets} tets, ball map in {time.perf_counter() - t:.1f} s (max K {b.summary['K_max']:.4g})"
        )
        b.save(path)
        balls.append(b)
    opt = BetweenOptions(target=args.target)
    t_start = time.perf_counter()

    def log(line: str) -> None:
        print(f"  [{time.perf_counter() - t_start:7.1f} s] {line}", flush=True)

    rows, stage_names = [], []
    for k in range(args.runs):
        run = "first (compiles)" if k == 0 else f"run {k + 1}"
        res = map_between(balls[0], balls[1], opt, progress=log if args.verbose else (lambda s: None))
        s = res.summary
        stages = {name: v["seconds"] for name, v in res.stages.items() if not v.get("cached")}
        stage_names += [n for n in stages if n not in stage_names]
        print(
            f"{run}: {res.seconds:.1f} s ({', '.join(f'{n} {t:.1f}' for n, t in stages.items())}); injective "
            f"{res.injective}; max K {s['K_max']:.4g}, K̄ {s['K_mean']:.4g}, C̄ {s['C_mean']:.4g}; start max K "
            f"{res.summary_start['K_max']:.4g}; via-ball bound {res.via_ball['bound']:.4g}",
            flush=True,
        )
        rows.append((run, res, stages))
    if args.write_results:
        headers = ["run", "total s", *(f"{n} s" for n in stage_names), "injective", "max K", "K̄", "C̄",
                   "start max K", "via-ball bound", "tets"]  # fmt: skip
        table = [
            [run, f"{res.seconds:.1f}", *(f"{st[n]:.1f}" if n in st else None for n in stage_names), res.injective,
             f"{res.summary['K_max']:.4g}", f"{res.summary['K_mean']:.4g}", f"{res.summary['C_mean']:.4g}",
             f"{res.summary_start['K_max']:.4g}", f"{res.via_ball['bound']:.4g}", res.mesh.n_tets]
            for run, res, st in rows
        ]  # fmt: skip
        notes = [
            f"{args.a} → {args.b}, each meshed to about {args.target_tets} tets (topology-keeping path); both ball "
            "maps cached (not timed); target " + args.target + ".",
            "Goal (issue 32 item 5): one pair ≤ 60 s on the 2-core machine once both ball maps exist; the first "
            "run includes JAX compilation, later runs are the figure.",
            "start: the composed map g2⁻¹∘R∘g1; via-ball bound: K(A, B³)·K(B, B³) of the two ball maps.",
        ]
        write_results("between" + ("" if args.target == "mean" else f"_{args.target}"), headers, table, notes,
                      argv=sys.argv)  # fmt: skip


if __name__ == "__main__":
    main()
