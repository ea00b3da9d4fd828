"""``voldist run``: load a strict config, run its experiment's points (cached), write a run folder.

An experiment is a module (built in: ``experiments/<name>.py``, installed as
``voldist_jax.experiments.<name>``; or one registered under the ``voldist_jax.experiments``
entry-point group) that defines
``run_point(cfg, ctx) -> dict`` (metrics of one point; may write files into ``ctx.point_dir``),
optionally ``Params`` (a dataclass: the schema of the config's ``params`` section) and
``finish(cfg, results, ctx) -> dict`` (tables and plots over all points; headline metrics) and
``points(cfg) -> list[dict]`` (run points as dotted-key overrides; default: the config's sweep).

Each run writes ``<out>/<name>/<timestamp>/`` with ``config.yaml`` (resolved), ``metrics.json``,
``points.csv`` and whatever the experiment writes (CSV, PNG, VTU). Finished points are kept in
``<out>/<name>/points/<hash>/`` and not recomputed when a run is repeated or resumed after an
interruption.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import importlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from .._errors import ConfigError
from ..geometry import write_text
from ._config import Config, load_raw, resolve, resolve_path, sweep_points, to_dict, with_point
from ._jaxsetup import release_compiled_programs
from ._report import clean_for_json, rows_csv, write_json


@dataclasses.dataclass
class Context:
    run_dir: Path
    point_dir: Path | None
    log: Callable
    quick: bool = False


ENTRY_POINT_GROUP = "voldist_jax.experiments"


def available_experiments() -> dict[str, str]:
    """Experiment name → module name: the built-in ones (the modules of :mod:`voldist_jax.experiments`,
    the repository's ``experiments/`` folder) and any that an installed package registers under the
    ``voldist_jax.experiments`` entry-point group."""
    import importlib.metadata
    import pkgutil

    experiments = importlib.import_module("voldist_jax.experiments")  # the repository's experiments/ folder

    found = {
        m.name: f"{experiments.__name__}.{m.name}"
        for m in pkgutil.iter_modules(experiments.__path__)
        if not m.name.startswith("_")
    }
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return found


def load_experiment(name: str):
    """The experiment module registered as ``name`` (an error lists the available ones)."""
    avail = available_experiments()
    if name not in avail:
        raise ConfigError(f"unknown experiment {name!r}; available: {sorted(avail)}")
    mod = importlib.import_module(avail[name])
    if not hasattr(mod, "run_point"):
        raise ConfigError(f"experiment {name!r} ({avail[name]}) defines no run_point(cfg, ctx)")
    return mod


def load_config(path, overrides=()) -> tuple[Config, Any]:
    """Validate a config file (with ``--set`` overrides) against the schema and its experiment's params."""
    raw = load_raw(path)
    if "experiment" not in raw:
        raise ConfigError(f"{path}: missing required key 'experiment'")
    for ov in overrides:
        if ov.startswith("experiment="):
            raw["experiment"] = ov.split("=", 1)[1]
    mod = load_experiment(str(raw["experiment"]))
    cfg = resolve(raw, getattr(mod, "Params", None), overrides)
    for point in run_points(cfg, mod):
        with_point(cfg, point)  # every run point passes the checks `run` meets
    return cfg, mod


def check_data_files(cfg: Config, mod) -> list[Path]:
    """Every ``data:`` path of every run point, resolved; a missing one is an error naming it and where
    it was looked for (so ``check-config`` and ``run`` fail before the work, not at the point)."""
    found: list[Path] = []

    def walk(v):
        if isinstance(v, str) and v.startswith("data:"):
            found.append(resolve_path(v))
        elif isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, (list, tuple)):
            for x in v:
                walk(x)

    walk(to_dict(cfg))
    for point in run_points(cfg, mod):
        walk(point)
    return sorted(set(found))


def run_points(cfg: Config, mod) -> list[dict]:
    """The experiment's run points (its ``points(cfg)``, else the config's sweep)."""
    try:
        pts = mod.points(cfg) if hasattr(mod, "points") else sweep_points(cfg)
    except (ValueError, TypeError, KeyError) as e:
        raise ConfigError(f"{cfg.experiment}: cannot make the run points ({type(e).__name__}: {e})") from None
    return pts


def point_key(cfg: Config) -> str:
    d = to_dict(cfg)
    d.pop("sweep", None)
    d.pop("description", None)
    from .. import __version__

    d["voldist_jax"] = __version__  # a new release recomputes cached points
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


INCOMPLETE = ".incomplete"  # in a run folder until its metrics.json is written


def incomplete_runs(root: Path) -> list[Path]:
    """Run folders under ``root`` (one config's) that never finished: they still hold the marker."""
    if not root.is_dir():
        return []
    return sorted(p.parent for p in root.glob(f"*/{INCOMPLETE}") if p.parent.name != "points")


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"I/N"`` (1 ≤ I ≤ N) → (I, N); None stays None.

    >>> parse_shard("2/3")
    (2, 3)
    """
    if text is None:
        return None
    try:
        i, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise ConfigError(f"--shard expects I/N (e.g. 1/4), got {text!r}") from None
    if not 1 <= i <= n:
        raise ConfigError(f"--shard I/N needs 1 <= I <= N, got {text!r}")
    return i, n


def run_experiment(
    config_path, overrides=(), out=None, progress: bool = True, quick: bool = False, shard: tuple | None = None
) -> Path:
    """Run a config; return the run folder.

    ``shard=(I, N)`` runs only the points I, I+N, I+2N, ... (counted from 1) into the shared point
    cache and skips the experiment's ``finish``: a job array runs ``--shard 1/N`` … ``--shard N/N``
    with ``--out`` on a shared filesystem, then one plain run merges (every point is then cached).

    The folder holds ``.incomplete`` until ``metrics.json`` is written; if the run fails or is
    interrupted, the run folder and the point folders it created (without their metrics) are removed.
    """
    from rich.console import Console

    from ._jaxsetup import configure_jax
    from ._paths import check_folder, make_folders

    configure_jax()
    cfg, mod = load_config(config_path, overrides)
    check_data_files(cfg, mod)
    con = Console(stderr=True, quiet=not progress)
    root = Path(out or "runs") / cfg.name
    check_folder(root, "run folder")
    for old in incomplete_runs(root):
        con.print(f"[yellow]note:[/yellow] incomplete earlier run of {cfg.name}: {old} (no metrics.json)")
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    run_dir = root / stamp
    created = make_folders(run_dir.parent)
    run_dir.mkdir(exist_ok=False)
    (run_dir / INCOMPLETE).write_text("this run did not finish: no metrics.json\n")
    new_points: list[Path] = []
    try:
        _run_points(cfg, mod, root, run_dir, con, progress, quick, new_points, shard)
    except BaseException:
        shutil.rmtree(run_dir, ignore_errors=True)
        for pdir in new_points:
            if not (pdir / "metrics.json").exists():
                shutil.rmtree(pdir, ignore_errors=True)
        for d in [root / "points", *reversed(created)]:
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        raise
    (run_dir / INCOMPLETE).unlink()
    con.print(f"wrote {run_dir}")
    return run_dir


def _run_points(
    cfg, mod, root: Path, run_dir: Path, con, progress: bool, quick: bool, new_points: list, shard=None
) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    write_text(run_dir / "config.yaml", yaml.safe_dump(clean_for_json(to_dict(cfg)), sort_keys=False))
    points = run_points(cfg, mod)
    if shard is not None:
        points = points[shard[0] - 1 :: shard[1]]
    results = []
    con.print(f"[bold]{cfg.name}[/bold] ({cfg.experiment}): {len(points)} point(s) → {run_dir}")
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=con,
        disable=not progress,
    ) as bar:
        task = bar.add_task(cfg.name, total=len(points))
        for point in points:
            pcfg = with_point(cfg, point)
            key = point_key(pcfg)
            pdir = root / "points" / key
            done = pdir / "metrics.json"
            label = ", ".join(f"{k}={v}" for k, v in point.items()) or "single point"
            if done.exists():
                metrics = json.loads(done.read_text())
                con.print(f"  {label}: cached ({pdir})")
            else:
                if not pdir.exists():
                    new_points.append(pdir)
                pdir.mkdir(parents=True, exist_ok=True)
                bar.update(task, description=f"{cfg.name}: {label}")
                metrics = mod.run_point(pcfg, Context(run_dir, pdir, con.print, quick))
                metrics = {"point": point, **metrics}
                write_json(done, metrics)
                release_compiled_programs()  # long sweeps: stay under the kernel's memory-mapping limit
            results.append({"point": point, "key": key, "dir": str(pdir), "metrics": metrics})
            for f in pdir.iterdir():
                if f.name != "metrics.json" and f.is_file():
                    dest = run_dir / (f"{key}-{f.name}" if len(points) > 1 else f.name)
                    shutil.copy2(f, dest)
            bar.advance(task)
    rows = [
        {**r["point"], **{k: v for k, v in r["metrics"].items() if not isinstance(v, (dict, list))}} for r in results
    ]
    write_text(run_dir / "points.csv", rows_csv(rows))
    if shard is not None:  # a shard only fills the point cache; a plain run merges
        headline = {"shard": f"{shard[0]}/{shard[1]}", "n_points": len(results)}
    elif hasattr(mod, "finish"):
        headline = mod.finish(cfg, results, Context(run_dir, None, con.print, quick))
    else:
        headline = {}
    write_json(
        run_dir / "metrics.json",
        {
            "name": cfg.name,
            "experiment": cfg.experiment,
            "headline": headline,
            "points": [r["metrics"] for r in results],
        },
    )
    print_headline(cfg.name, headline)


def print_headline(name: str, headline: dict, console=None) -> None:
    """The run's headline as a table: ``X_before`` / ``X_after`` pairs side by side, other numbers alone."""
    from rich.console import Console
    from rich.table import Table

    from ._report import format_value

    scalars = {k: v for k, v in headline.items() if isinstance(v, (int, float, str)) or v is None}
    if not scalars:
        return
    pairs = [
        k[: -len("_before")] for k in scalars if k.endswith("_before") and k[: -len("_before")] + "_after" in scalars
    ]
    t = Table(title=f"{name}: summary")
    t.add_column("quantity")
    if pairs:
        t.add_column("before", justify="right")
        t.add_column("after", justify="right")
        for q in pairs:
            t.add_row(q, format_value(scalars[q + "_before"]), format_value(scalars[q + "_after"]))
    else:
        t.add_column("value", justify="right")
    done = {q + sfx for q in pairs for sfx in ("_before", "_after")}
    for k, v in scalars.items():
        if k not in done:
            t.add_row(k, *([format_value(v), ""] if pairs else [format_value(v)]))
    (console or Console()).print(t)
