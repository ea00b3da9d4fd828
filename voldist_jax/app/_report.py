"""Printing summaries as tables and writing them as JSON (atomically)."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

from ..geometry import write_text

if TYPE_CHECKING:
    from rich.table import Table


def format_value(v):
    if v is None:
        return "—"
    if isinstance(v, (int, str)):
        return str(v)
    if isinstance(v, float) and (math.isinf(v) or math.isnan(v)):
        return str(v)
    return f"{v:.6g}"


def summary_table(summary: dict, title: str = "distortion") -> Table:
    """A rich table of the vertex and tet statistics of a summary."""
    from rich.table import Table

    t = Table(title=title)
    for col in ("measure", "mean", "max", "p50", "p99", "tet mean", "tet max"):
        t.add_column(col, justify="right" if col != "measure" else "left")
    for q, name in (("K", "K (Eq. 8)"), ("C", "C (Eq. 9)"), ("H", "H (Eq. 7)")):
        t.add_row(
            name,
            *(
                format_value(summary.get(k))
                for k in (f"{q}_mean", f"{q}_max", f"{q}_p50", f"{q}_p99", f"{q}_tet_mean", f"{q}_tet_max")
            ),
        )
    return t


def summary_lines(summary: dict) -> list[str]:
    """The lines printed under :func:`summary_table`: counts, inverted and flat elements, the bounding spheres.

    **Arguments:**

    - `summary`: a :attr:`~voldist_jax.core.Measurement.summary` (at least `n_vertices`, `n_tets`,
      `n_inverted` and `n_inverted_vertices`; the degenerate counts and `k`, `r_source`, `r_target`,
      `Cb_mean` are shown when present).

    **Returns:** the lines, a list of str (two to four).
    """
    s = summary
    lines = [
        f"vertices {s['n_vertices']}, tets {s['n_tets']}",
        f"inverted tets (det <= 0): {s['n_inverted']}; inverted vertices (det of Eq. 15 Jacobian <= 0): "
        f"{s['n_inverted_vertices']}" + (" — left out of the vertex statistics" if s["n_inverted_vertices"] else ""),
    ]
    nd = (s.get("n_degenerate_vertices") or 0, s.get("n_degenerate_tet") or 0)
    if any(nd):
        lines.append(f"numerically flat (det > 0, K overflows): {nd[0]} vertices, {nd[1]} tets — left out too")
    if s.get("k") is not None:
        lines.append(
            f"bounding spheres r_source={format_value(s['r_source'])} r_target={format_value(s['r_target'])}: "
            f"k={format_value(s['k'])} (Eq. 21), k-bounded C̄′={format_value(s['Cb_mean'])} (Eq. 20)"
        )
    return lines


def print_summary(summary: dict, title: str = "distortion", console=None):
    from rich.console import Console

    console = console or Console()
    console.print(summary_table(summary, title))
    for line in summary_lines(summary):
        console.print(line)


def rows_csv(rows: list[dict]) -> str:
    """CSV text of a list of dicts (columns: the union of their keys, in first-seen order)."""
    import csv
    import io

    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k) for k in keys})
    return buf.getvalue()


def clean_for_json(o):
    if isinstance(o, dict):
        return {k: clean_for_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean_for_json(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def write_json(path, obj):
    """Write ``obj`` as JSON atomically; non-finite floats become null."""
    return write_text(path, json.dumps(clean_for_json(obj), indent=2, sort_keys=False) + "\n")
