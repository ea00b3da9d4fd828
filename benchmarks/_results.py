"""Latest results of a benchmark as a Markdown file that the docs' benchmarks page includes.

Each benchmark script takes ``--write-results`` (opt-in, so that a quick or partial run does not replace
the page's figures) and then calls :func:`write_results`, which writes
``docs/benchmarks/results/<name>.md``: the date, the machine (CPU model, cores, memory, load average),
the commit (and whether the work tree had uncommitted changes), the command line, and the figures as a
Markdown table. ``docs/benchmarks.md`` includes these files (``pymdownx.snippets``); nothing else
holds the figures.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import os
import platform
import subprocess
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = ROOT / "docs" / "benchmarks" / "results"


def add_write_results_flag(ap: argparse.ArgumentParser) -> None:
    """Add ``--write-results`` to a benchmark's parser."""
    ap.add_argument(
        "--write-results",
        action="store_true",
        help="write the figures to docs/benchmarks/results/ (the docs' benchmarks page includes them)",
    )


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else :func:`platform.processor`)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine() -> str:
    """CPU model, cores, memory and the 1-minute load average, in one line."""
    parts = [cpu_model(), f"{os.cpu_count()} cores"]
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        parts.append(f"{pages * size / 2**30:.0f} GiB")
    except (ValueError, OSError, AttributeError):
        pass
    try:
        parts.append(f"load average {os.getloadavg()[0]:.2f} at the end")
    except OSError:
        pass
    return ", ".join(parts)


def commit() -> str:
    """The checkout's short commit, with a note when tracked files had uncommitted changes."""

    def git(*args: str) -> str:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=False)
        return out.stdout.strip() if out.returncode == 0 else ""

    head = git("rev-parse", "--short", "HEAD")
    if not head:
        return "unknown (not a git checkout)"
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"`{head}`" + (" with uncommitted changes" if dirty else "")


def _cell(v: object) -> str:
    return ("—" if v is None else str(v)).replace("|", "\\|").replace("\n", " ")


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """A Markdown table; ``None`` cells print as a dash, pipes are escaped."""
    lines = ["| " + " | ".join(_cell(h) for h in headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def write_results(
    name: str,
    headers: Sequence[str],
    rows: Iterable[Sequence[object]],
    notes: Sequence[str] = (),
    argv: Sequence[str] | None = None,
) -> Path:
    """Write ``docs/benchmarks/results/<name>.md`` (replacing the previous run's) and return its path.

    ``headers`` and ``rows`` make the table; ``notes`` are lines printed under it (units, what a
    column means). ``argv`` defaults to this process's command line.
    """
    argv = list(sys.argv if argv is None else argv)
    script = os.path.relpath(Path(argv[0]).resolve(), ROOT) if argv else "?"
    command = " ".join(["python", script, *argv[1:]])
    try:
        jax_version = importlib.metadata.version("jax")
    except importlib.metadata.PackageNotFoundError:
        jax_version = "not installed"
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = [
        f"<!-- Written by {script} --write-results (benchmarks/_results.py). Do not edit: rerun the benchmark. -->",
        "",
        f"*Latest recorded run*: {when} · {machine()} · commit {commit()} · "
        f"Python {platform.python_version()}, jax {jax_version} · `{command}`",
        "",
        markdown_table(headers, rows),
        "",
        *[f"- {n}" for n in notes],
    ]
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.md"
    path.write_text("\n".join(text).rstrip() + "\n")
    print(f"wrote {os.path.relpath(path, Path.cwd())}", file=sys.stderr)
    return path
