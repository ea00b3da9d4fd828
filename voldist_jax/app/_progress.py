"""Progress you can see: a rich bar per optimizer stage (step, energy, K̄, max K, inverted, ETA against the step
budget) and a spinner with the elapsed time for long steps without steps (meshing). Off a terminal, or with
``--quiet``, the library's plain lines as before (or nothing)."""

from __future__ import annotations

import contextlib
from typing import Any


class StageProgress:
    """The ``progress`` argument of :func:`~voldist_jax.optimize_map` and :func:`~voldist_jax.parametrize` for
    the CLI: called with each line, and a :class:`~voldist_jax.optim.ProgressBar` where it draws bars.

    **Arguments:**

    - `console`: a `rich.console.Console`.
    - `quiet`: print nothing at all.
    - `bars`: draw bars and spinners (default: when the console is a terminal and not `quiet`).
    - `parent`: a running `rich.progress.Progress` (with a ``measures`` field column) to add the stage bars to,
      below its own (the corpus's bar over the shapes); None: each stage draws its own.
    """

    def __init__(self, console, quiet: bool = False, bars: bool | None = None, parent: Any = None) -> None:
        self.console = console
        self.quiet = quiet
        self.parent: Any = parent
        # under a parent (the corpus's bar) the stage bars show even when the lines are quiet
        self.bars = bool(console.is_terminal and (parent is not None or not quiet)) if bars is None else bars
        self._live: Any = None
        self._task: Any = None

    def __call__(self, line: str) -> None:
        """Print one progress line (above the bar while one is drawn)."""
        if not self.quiet:
            (self._live.console if self._live is not None else self.console).print(line, highlight=False)

    def begin(self, name: str, total: int) -> None:
        """Start a bar for a solver stage of at most ``total`` steps."""
        if not self.bars:
            return
        if self.parent is not None:
            self._live = self.parent
            self._task = self.parent.add_task(name, total=total, measures="")
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._live = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[measures]}"),
            TimeRemainingColumn(),
            console=self.console,
            transient=True,
            redirect_stdout=False,  # every line comes through __call__; no proxy left on sys.stdout
            redirect_stderr=False,
        )
        self._live.start()
        self._task = self._live.add_task(name, total=total, measures="")

    def advance(self, step: int, row: dict | None) -> None:
        """Move the bar to ``step``; a recorded ``row`` updates the measures shown beside it."""
        if self._live is None:
            return
        fields = {}
        if row is not None:
            fields["measures"] = (
                f"E {row['energy']:.5g}  K̄ {row['K_mean']:.4f}  max K {row['K_max']:.4g}  inv {row['n_inverted']}"
            )
        self._live.update(self._task, completed=step, **fields)

    def end(self) -> None:
        """Stop the bar (it disappears; the lines stay)."""
        live = self._live
        if live is not None:
            if live is self.parent:
                live.remove_task(self._task)
            else:
                live.stop()
            self._live = self._task = None

    @contextlib.contextmanager
    def spinner(self, text: str):
        """A spinner with the elapsed time while the block runs (off a terminal: one line, then nothing)."""
        if not self.bars:
            self(text)
            yield
            return
        parent = self.parent
        if parent is not None:
            task = parent.add_task(text, total=None, measures="")
            try:
                yield
            finally:
                parent.remove_task(task)
            return
        from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        columns = (SpinnerColumn(), TextColumn(text), TimeElapsedColumn())
        with Progress(*columns, console=self.console, transient=True, redirect_stdout=False, redirect_stderr=False):
            yield
