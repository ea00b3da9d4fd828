"""Stress test: interrupt ``voldist optimize`` at random times; no crash, no partial output.

Starts ``voldist optimize`` on a small cube mesh ``--runs`` times (default 50), each in a fresh
folder, sends SIGINT (or SIGTERM with ``--signal TERM``) after a random delay in
[0, ``--max-delay``] seconds, and checks every run:

* the exit code is 0/1 (finished before the signal) or 130 (interrupted), never a crash (139,
  or death by another signal); a signal during the imports, before ``main`` installs its handler,
  ends Python its own way (death by that signal, which a shell reports as 128+2 = 130, or exit 1
  from ``python -m``'s runpy), with no output; a signal during Python/JAX start-up, before the CLI's handler is
  installed, may not stop the run (JAX's gc callback swallows the KeyboardInterrupt): those are
  listed as notes, their outputs checked like any other;
* the folder holds either every output, complete (the mesh reads back with SOURCE's tets, the
  JSON parses, the CSV has a header), or none of them, and no temporary files.

    .venv/bin/python benchmarks/stress_sigint.py                  # 50 runs, SIGINT
    .venv/bin/python benchmarks/stress_sigint.py --runs 10 --signal TERM
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import add_write_results_flag, write_results

OUTPUTS = ("o.vtu", "o.history.csv", "o.json")


def check_folder(d: Path) -> str | None:
    """None if the folder holds all outputs complete or none of them; else what is wrong."""
    import voldist_jax as vj

    names = sorted(p.name for p in d.iterdir())
    extra = [n for n in names if n not in ("s.vtu", *OUTPUTS)]
    if extra:
        return f"unexpected files {extra}"
    have = [n for n in OUTPUTS if (d / n).exists()]
    if not have:
        return None
    if len(have) != len(OUTPUTS):
        return f"partial outputs {have}"
    try:
        vj.read_pair(d / "s.vtu", d / "o.vtu")
        json.loads((d / "o.json").read_text())
        if not (d / "o.history.csv").read_text().startswith("step"):
            return "history CSV without header"
    except Exception as e:
        return f"incomplete output: {type(e).__name__}: {e}"
    return None


def _default_signals():
    """Default SIGINT/SIGTERM in the child: a shell starts background jobs with SIGINT ignored, and
    an ignored disposition survives exec (Python then installs no KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--max-delay", type=float, default=None, help="seconds (default: 1.2 × a full run)")
    ap.add_argument("--signal", choices=("INT", "TERM"), default="INT")
    ap.add_argument("--seed", type=int, default=0)
    add_write_results_flag(ap)
    args = ap.parse_args(argv)
    import voldist_jax as vj

    rng = random.Random(args.seed)
    sig = signal.SIGINT if args.signal == "INT" else signal.SIGTERM
    root = Path(tempfile.mkdtemp(prefix="stress_sigint."))
    m = vj.cube_mesh(2)
    exe = [sys.executable, "-m", "voldist_jax.app.cli"]
    cmd = ["optimize", "s.vtu", "--out", "o.vtu", "--json", "o.json", "--max-steps", "30", "--quiet"]

    def fresh(i):
        d = root / f"run{i:03d}"
        d.mkdir()
        vj.write_mesh(d / "s.vtu", m.points, m.tets)
        return d

    t = time.perf_counter()
    d = fresh(999)
    full = subprocess.run(exe + cmd, cwd=d, capture_output=True, text=True, preexec_fn=_default_signals)
    t_full = time.perf_counter() - t
    assert full.returncode in (0, 1), full.stderr
    assert check_folder(d) is None and (d / "o.vtu").exists()
    max_delay = args.max_delay if args.max_delay is not None else 1.2 * t_full
    print(f"a full run takes {t_full:.1f} s; signals at uniform random times in [0, {max_delay:.1f}] s")
    counts: dict = {}
    bad: list = []
    notes: list = []
    for i in range(args.runs):
        d = fresh(i)
        delay = rng.uniform(0, max_delay)
        p = subprocess.Popen(
            exe + cmd, cwd=d, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals
        )
        sent = False
        try:
            p.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            p.send_signal(sig)
            sent = True
        try:
            _, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            bad.append((i, delay, "hung after the signal"))
            continue
        rc = p.returncode
        counts[(rc, sent)] = counts.get((rc, sent), 0) + 1
        note = ""
        if sent and rc != 130:
            # before main installs its handler (Python and JAX start-up), the default handler's
            # KeyboardInterrupt can be swallowed (JAX's gc callback: "Exception ignored in
            # _xla_gc_callback"); outputs are then complete (or absent), which check_folder verifies
            note = "  (note: the signal did not stop the run; arrived during start-up?)"
            notes.append((i, round(delay, 2), rc))
        problem = check_folder(d)
        if rc not in (0, 1, 130, -sig):  # -sig: died of the signal itself before main (a shell shows 128+sig)
            problem = f"exit {rc}: {err.strip().splitlines()[-1:] if err else ''}"
        if problem:
            bad.append((i, round(delay, 2), problem))
        when = f"signal after {delay:5.2f} s" if sent else f"finished before the signal at {delay:5.2f} s"
        print(f"run {i:2d}: {when} → exit {rc}{'  ' + problem if problem else ''}{note}", flush=True)
    print(f"(exit code, signal sent): count = {dict(sorted(counts.items()))}; problems: {len(bad)}")
    print(f"signals that did not stop a run (outputs checked complete or absent): {notes}")
    for b in bad:
        print("  ", b)
    if args.write_results:
        table = [(rc, "yes" if sent else "no (finished first)", k) for (rc, sent), k in sorted(counts.items())]
        table.append(("problems (crash, hang, partial output)", "", len(bad)))
        lines = (
            f"{args.runs} runs of voldist optimize, SIG{args.signal} at uniform random times in [0, {max_delay:.1f}] s "
            f"(a full run: {t_full:.1f} s); signals that did not stop a run: {len(notes)}",
        )
        write_results("stress_sigint", ("exit code", "signal sent", "runs"), table, lines)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
