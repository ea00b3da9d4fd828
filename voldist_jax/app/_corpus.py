"""``voldist parametrize A B C ... --out-dir DIR``: many shapes in one process, a results table at the end.

Each shape NAME (its file stem) writes ``DIR/NAME.vtu`` (the ball map), ``DIR/NAME.source.vtu`` (the mesh it
is defined on, when meshed or refined) and ``DIR/NAME.json`` (the report of ``parametrize --json``). A shape
that raises is recorded in ``DIR/NAME.json`` with its ``error`` and the run goes on. A shape whose report
exists is skipped (a rerun resumes; ``--retry-failed`` runs the failed ones again); ``--shard I/N`` runs every
N-th shape from the I-th. Every run ends by writing ``DIR/results.csv`` and ``DIR/results.json`` over all the
shapes with a report, so a plain rerun after the shards merges them.

The JIT programs compiled for one shape are kept for the next one in the same process (and JAX's persistent
cache holds them across processes).
"""

from __future__ import annotations

import csv
import io
import json
import time
import traceback
from pathlib import Path

from .._errors import VoldistError

#: The results table's leading columns (then ``seconds_<stage>`` for every stage any shape ran).
COLUMNS = ("shape", "source", "n_tets", "injective", "K_mean", "K_max", "C_mean", "C_max", "seconds", "error")


def results_table(reports: list[dict]) -> tuple[list[str], list[dict]]:
    """The columns and rows of ``results.csv``: one row per report, ``seconds_<stage>`` per stage.

    **Arguments:** `reports`, the per-shape reports (``NAME.json``: a ``parametrize`` report with ``shape``
    and ``source``, or ``{shape, source, error}`` for a shape that failed).

    **Returns:** `(columns, rows)`: the column names and one dict per shape (missing values: None).

    >>> cols, rows = results_table([{"shape": "a", "source": "a.obj", "error": "boom"}])
    >>> rows[0]["error"], rows[0]["injective"]
    ('boom', False)
    """
    stages: list[str] = []
    for r in reports:
        for k in r.get("stages") or {}:
            if k not in stages:
                stages.append(k)
    rows = []
    for r in reports:
        row = {c: r.get(c) for c in COLUMNS}
        row["injective"] = bool(r.get("injective", False))
        for k in stages:
            row[f"seconds_{k}"] = (r.get("stages") or {}).get(k, {}).get("seconds")
        rows.append(row)
    return [*COLUMNS, *(f"seconds_{k}" for k in stages)], rows


def _csv_text(columns: list[str], rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)) for k, v in row.items()})
    return buf.getvalue()


def run_corpus(args, popt, oopt) -> int:
    """Parametrize ``args.sources`` into ``args.out_dir`` (module docstring); exit 0 only if every shape with a
    report is injective."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ._paths import OutputSet, check_folder
    from ._progress import StageProgress
    from ._report import write_json
    from ._runner import parse_shard
    from ._volumes import parametrize_one, shape_names

    if args.out is not None or args.json or args.png:
        raise VoldistError(
            "parametrize --out-dir writes DIR/NAME.vtu and DIR/NAME.json per shape: drop --out, --json, --png"
        )
    names = shape_names(args.sources, "parametrize --out-dir")
    root = Path(args.out_dir)
    check_folder(root, "--out-dir")
    for p in args.sources:
        if Path(p).resolve().is_relative_to(root.resolve()):
            raise VoldistError(f"--out-dir {root} holds the input {p}: give a folder of its own")
    shard = parse_shard(args.shard)
    mine = list(range(len(names)))[shard[0] - 1 :: shard[1]] if shard else list(range(len(names)))

    def report_of(i: int) -> dict | None:
        p = root / f"{names[i]}.json"
        return json.loads(p.read_text()) if p.exists() else None

    todo = []
    for i in mine:
        rep = report_of(i)
        if rep is None or (args.retry_failed and rep.get("error")):
            todo.append(i)
    con = Console(stderr=True, quiet=args.quiet)
    con.print(
        f"{len(mine)} shapes{f' (shard {shard[0]}/{shard[1]})' if shard else ''}, {len(mine) - len(todo)} done, "
        f"{len(todo)} to run"
    )
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[measures]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=con, disable=args.quiet or not con.is_terminal) as bar:
        task = bar.add_task("shapes", total=len(todo), measures="")
        for i in todo:
            bar.update(task, description=f"shapes ({names[i]})")
            log = StageProgress(con, quiet=args.quiet or not args.verbose, parent=bar)
            outs = OutputSet(inputs=args.sources)
            out = outs.plan(root / f"{names[i]}.vtu", "shape output")
            js = outs.plan(root / f"{names[i]}.json", "shape report")
            t0 = time.perf_counter()
            try:
                rep = parametrize_one(args.sources[i], out, outs, popt, oopt, log, args.edge_length)
                line = (
                    f"{'injective' if rep['injective'] else 'NOT injective'}, K̄ {rep['K_mean']:.4g}, "
                    f"max K {rep['K_max']:.4g}"
                )
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # a failed shape is reported, and the corpus goes on
                outs = OutputSet(inputs=args.sources)
                js = outs.plan(root / f"{names[i]}.json", "shape report")
                rep = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=8)}
                line = f"FAILED ({rep['error']})"
            rep = {"shape": names[i], "source": str(args.sources[i])} | rep
            rep.setdefault("seconds", time.perf_counter() - t0)
            outs.stage(js, lambda tmp, rep=rep: write_json(tmp, rep))
            outs.commit()
            con.print(f"{names[i]}: {line}; {time.perf_counter() - t0:.1f} s")
            bar.advance(task)
    reports = [r for r in (report_of(i) for i in range(len(names))) if r is not None]
    cols, rows = results_table(reports)
    outs = OutputSet(inputs=args.sources)
    outs.stage(root / "results.csv", lambda tmp: Path(tmp).write_text(_csv_text(cols, rows)))
    outs.stage(root / "results.json", lambda tmp: write_json(tmp, {"columns": cols, "rows": rows}))
    outs.commit()
    bad = [r["shape"] for r in rows if not r["injective"]]
    con.print(
        f"wrote {root / 'results.csv'} and results.json: {len(rows)} of {len(names)} shapes, "
        f"{len(rows) - len(bad)} injective" + (f"; not injective or failed: {', '.join(bad)}" if bad else "")
    )
    return 1 if bad else 0
