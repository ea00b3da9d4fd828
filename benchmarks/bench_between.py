"""``map_between`` on one pair with both ball maps cached (issue 32 item 5: ≤ 60 s at about 8k tets each on
the 2-core machine). Not a timed test.

The two shapes are meshed (topology-keeping path, ``--target-tets``), parametrized once (not timed: the ball
maps are cached in ``--cache``), then ``map_between`` runs twice on the cached ball maps; the second run is
the figure (the first includes JAX compilation).

    python benchmarks/bench_between.py [--a sumner-cat/cat-01.obj] [--b sumner-cat/cat-02.obj]
        [--target-tets 8000] [--target mean|max] [--cache DIR]

Data: ``$VOLDIST_DATA`` or ``../shared/data``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

DATA = Path(os.environ.get("VOLDIST_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", default="sumner-cat/cat-01.obj")
    ap.add_argument("--b", default="sumner-cat/cat-02.obj")
    ap.add_argument("--target-tets", type=int, default=8000)
    ap.add_argument("--target", default="mean", choices=("mean", "max"))
    ap.add_argument("--cache", default="runs/bench_between")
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
    for run in ("first (compiles)", "second"):
        res = map_between(balls[0], balls[1], opt, progress=lambda s: None)
        s = res.summary
        stages = ", ".join(f"{k} {v['seconds']:.1f}" for k, v in res.stages.items())
        print(
            f"{run}: {res.seconds:.1f} s ({stages}); injective {res.injective}; max K {s['K_max']:.4g}, "
            f"K̄ {s['K_mean']:.4g}, C̄ {s['C_mean']:.4g}; start max K {res.summary_start['K_max']:.4g}; "
            f"via-ball bound {res.via_ball['bound']:.4g}"
        )


if __name__ == "__main__":
    main()
