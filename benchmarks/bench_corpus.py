"""A random-shape robustness corpus through ``voldist parametrize --out-dir`` in one process (not a timed test).

Shapes come from :func:`voldist_jax.geometry.random_limb_shape`: genus-0 trees of limbs, smooth-unioned and
marched (checked genus 0), in two families: ``limbs`` (4–8 limbs) and ``thin`` (10–16 thin limbs, the
harder family). Each shape runs as ``voldist parametrize SHAPE --out-dir DIR`` in this process, one after
the other, so the programs compiled for one shape stay for the next; JAX's compile events are summed per
shape (``jax.monitoring``: tracing, lowering and backend compilation). It reports the fraction that come out
injective, the K̄ and max K distributions, and the seconds per shape with the shares of compilation and
meshing.

    .venv/bin/python benchmarks/bench_corpus.py --limbs 50 --thin 10 --out /tmp/corpus
    .venv/bin/python benchmarks/bench_corpus.py --limbs 4 --thin 2          # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import add_write_results_flag, write_results

COMPILE_EVENTS = ("/jax/core/compile/",)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--limbs", type=int, default=50, help="shapes of the ordinary family")
    ap.add_argument("--thin", type=int, default=10, help="shapes of the harder family (10–16 thin limbs)")
    ap.add_argument("--seed", type=int, default=0, help="the first seed (shape k has seed + k)")
    ap.add_argument("--out", default=None, help="working folder (default: a temporary one); reruns resume")
    ap.add_argument("--edge-length", type=float, default=0.05)
    ap.add_argument("--max-steps", type=int, default=None, help="parametrize's steps per stage (default its own)")
    add_write_results_flag(ap)
    a = ap.parse_args(argv)

    import jax
    import trimesh

    from voldist_jax.app.cli import main as voldist
    from voldist_jax.geometry import random_limb_shape

    compile_s = [0.0]

    def on_duration(event: str, duration: float, **kw) -> None:
        if event.startswith(COMPILE_EVENTS):
            compile_s[0] += duration

    jax.monitoring.register_event_duration_secs_listener(on_duration)
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="voldist_corpus_"))
    (root / "shapes").mkdir(parents=True, exist_ok=True)
    print(f"load average {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs; working in {root}")
    jobs = [("limbs", a.seed + k) for k in range(a.limbs)] + [("thin", a.seed + k) for k in range(a.thin)]
    rows, paths = [], []
    for family, seed in jobs:
        path = root / "shapes" / f"{family}_{seed:03d}.obj"
        info = root / "shapes" / f"{family}_{seed:03d}.json"
        t0 = time.perf_counter()
        if not path.exists():
            s = random_limb_shape(seed, family)
            trimesh.Trimesh(s.vertices, s.faces, process=False).export(path)
            info.write_text(json.dumps({"n_limbs": s.n_limbs, "tries": s.tries, "multi_exit": s.multi_exit}))
        gen = time.perf_counter() - t0
        paths.append(str(path))
        meta = json.loads(info.read_text())
        report = root / "maps" / f"{path.stem}.json"
        timing = root / "timing" / f"{path.stem}.json"  # this benchmark's own times, kept for a resumed run
        done = report.exists()
        c0, t0 = compile_s[0], time.perf_counter()
        argv_ = ["parametrize", str(path), "--out-dir", str(root / "maps"), "--edge-length", str(a.edge_length)]
        argv_ += ["--quiet"] + (["--max-steps", str(a.max_steps)] if a.max_steps else [])
        voldist(argv_)
        wall, comp = time.perf_counter() - t0, compile_s[0] - c0
        if not done:
            timing.parent.mkdir(exist_ok=True)
            timing.write_text(json.dumps({"seconds": wall, "compile": comp}))
        elif timing.exists():
            wall, comp = (json.loads(timing.read_text())[k] for k in ("seconds", "compile"))
            done = False
        rep = json.loads(report.read_text())
        mesh_s = (rep.get("stages") or {}).get("meshing", {}).get("seconds", float("nan"))
        row = {
            "shape": path.stem,
            "family": family,
            "limbs": meta["n_limbs"],
            "multi_exit": meta["multi_exit"],
            "tets": rep.get("n_tets"),
            "injective": bool(rep.get("injective")),
            "K_mean": rep.get("K_mean"),
            "K_max": rep.get("K_max"),
            "seconds": None if done else wall,
            "compile": None if done else comp,
            "meshing": mesh_s,
            "generate": gen,
            "error": rep.get("error"),
        }
        rows.append(row)
        print(
            f"{row['shape']}: {row['limbs']} limbs, multi-exit {row['multi_exit']:.2f}, {row['tets']} tets, "
            f"{'injective' if row['injective'] else 'NOT injective'}, K̄ {row['K_mean']}, max K {row['K_max']}; "
            + ("(done earlier)" if done else f"{wall:.1f} s, compiling {comp:.1f} s, meshing {mesh_s:.1f} s")
            + (f"; {row['error']}" if row["error"] else "")
        )
    voldist(["parametrize", *paths, "--out-dir", str(root / "maps"), "--quiet"])  # the merged table

    def summary(fam_rows, label):
        if not fam_rows:
            return None
        inj = [r for r in fam_rows if r["injective"]]
        timed = [r for r in fam_rows[1:] if r["seconds"] is not None]  # after the first (it compiles everything)
        k_mean = np.array([r["K_mean"] for r in inj], float)
        k_max = np.array([r["K_max"] for r in inj], float)
        sec = np.array([r["seconds"] for r in timed], float)
        comp = np.array([r["compile"] for r in timed], float)
        mesh = np.array([r["meshing"] for r in timed], float)

        def q(x):
            return "—" if x.size == 0 else f"{np.median(x):.3g} ({np.percentile(x, 10):.3g}–{np.percentile(x, 90):.3g})"

        return [
            label,
            f"{len(inj)}/{len(fam_rows)}",
            q(np.array([r["tets"] or 0 for r in fam_rows], float)),
            q(k_mean),
            q(k_max),
            q(sec),
            "—" if sec.size == 0 else f"{comp.sum() / sec.sum():.0%}",
            "—" if sec.size == 0 else f"{mesh.sum() / sec.sum():.0%}",
        ]

    headers = (
        "family",
        "injective",
        "tets: median (p10–p90)",
        "K̄",
        "max K",
        "seconds per shape (after the first)",
        "compiling",
        "meshing",
    )
    table = [s for s in (summary([r for r in rows if r["family"] == f], f) for f in ("limbs", "thin")) if s]
    print("\n| " + " | ".join(headers) + " |\n|" + "---|" * len(headers))
    for t in table:
        print("| " + " | ".join(t) + " |")
    failed = [r for r in rows if not r["injective"]]
    for r in failed:
        print(f"not injective: {r['shape']} ({r['error'] or 'see its report'})")
    if a.write_results:
        notes = [
            f"{len(rows)} shapes, seeds from {a.seed}, in one process; shapes made earlier in --out are counted "
            "in the verdicts but not in the times",
            "compiling: JAX's tracing, lowering and backend compilation events (jax.monitoring) over the wall time",
            "K̄ and max K over the injective maps; p10–p90 in brackets",
        ] + [f"not injective: {r['shape']} ({r['error'] or 'see its report'})" for r in failed]
        write_results("corpus", headers, table, notes)


if __name__ == "__main__":
    main()
