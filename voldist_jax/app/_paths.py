"""Output paths: nothing the user gave is overwritten, and outputs are all-or-nothing.

:class:`OutputSet` checks every output before any computation (not an input, by path or by
``os.path.samefile``; not a directory; its folder exists or can be created and is writable; its
extension has a writer), then writes them all to temporary files in their target folders and
renames them only once every one of them was written.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterable
from pathlib import Path

from .._errors import VoldistError


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


_INTERRUPTED: list[int] = []  # signals the CLI's handlers received (see request_interrupt)


def request_interrupt(signum: int) -> None:
    """Note that SIGINT/SIGTERM arrived: :meth:`OutputSet.commit` then writes nothing, even if a
    library swallowed the ``KeyboardInterrupt`` the handler raised."""
    _INTERRUPTED.append(signum)


def clear_interrupt() -> None:
    """Forget the signals noted by :func:`request_interrupt` (at the start of each CLI call)."""
    _INTERRUPTED.clear()


def interrupted() -> bool:
    """Whether SIGINT/SIGTERM arrived since :func:`clear_interrupt`."""
    return bool(_INTERRUPTED)


def refuse_overwrite(out, *inputs, what: str = "output") -> None:
    """Raise unless ``out`` differs from every input path (by path, and by ``os.path.samefile`` for links)."""
    if out is None:
        return
    o = Path(out)
    for p in inputs:
        if p is None:
            continue
        p = Path(p)
        if _same(o, p):
            raise VoldistError(f"{what} {out} is the input file {p}: refusing to overwrite an input")


def check_folder(folder, what: str = "output folder") -> None:
    """Raise unless ``folder`` is a writable directory or can be created (its first existing ancestor is one)."""
    f = Path(folder)
    probe = f
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise VoldistError(f"{what} {f} cannot be created: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise VoldistError(f"{what} {f}: {probe} is not writable")


def check_output(out, *inputs, what: str = "output", exts: Iterable[str] | None = None) -> Path:
    """All checks of one output path before any work: not an input, not a folder, folder writable, known extension."""
    o = Path(out)
    refuse_overwrite(o, *inputs, what=what)
    if o.is_dir():
        raise VoldistError(f"{what} {o} is an existing directory; give a file name")
    if exts is not None:
        exts = tuple(exts)
        if o.suffix.lower() not in exts:
            raise VoldistError(f"{what} {o}: no writer for {o.suffix or 'no extension'!r}; known: {', '.join(exts)}")
    check_folder(o.parent if str(o.parent) else Path("."), what=f"{what} folder")
    return o


class OutputSet:
    """Outputs of one command, checked up front and written all-or-nothing.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> outs = OutputSet(inputs=[d / "in.txt"])
    >>> p = outs.plan(d / "a.txt")
    >>> outs.stage(p, lambda tmp: pathlib.Path(tmp).write_text("hi"))
    >>> _ = outs.commit()
    >>> p.read_text()
    'hi'
    """

    def __init__(self, inputs: Iterable = ()):
        self.inputs = [Path(p) for p in inputs if p is not None]
        self._planned: dict[Path, str] = {}
        self._staged: list[tuple[Path, Callable]] = []

    def plan(self, out, what: str = "output", exts: Iterable[str] | None = None) -> Path:
        """Check an output path now (before any work); returns it as a Path."""
        o = check_output(out, *self.inputs, what=what, exts=exts)
        for prev, pwhat in self._planned.items():
            if _same(o, prev):
                raise VoldistError(f"{what} {o} is also the {pwhat}: give different paths")
        self._planned[o] = what
        return o

    def stage(self, out, write_fn: Callable) -> None:
        """Queue ``write_fn(tmp_path)``; it runs in :meth:`commit`."""
        o = Path(out)
        if not any(_same(o, p) for p in self._planned):
            self.plan(o)
        self._staged.append((o, write_fn))

    def commit(self) -> list[Path]:
        """Write every staged output to a temporary file beside it; rename them all only if all succeeded."""
        from ..geometry import temp_beside

        created: list[Path] = []
        temps: list[tuple[str, Path]] = []
        if _INTERRUPTED:
            raise KeyboardInterrupt
        try:
            for o, fn in self._staged:
                created += make_folders(o.parent)
                tmp = temp_beside(o)
                temps.append((tmp, o))
                fn(tmp)
            with _signals_held():  # SIGINT/SIGTERM wait until every rename is done: no half-published set
                if _INTERRUPTED:
                    raise KeyboardInterrupt
                for tmp, o in temps:
                    os.replace(tmp, o)
        except BaseException as e:
            for tmp, _ in temps:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            for d in reversed(created):
                try:
                    d.rmdir()
                except OSError:
                    pass
            if isinstance(e, OSError):
                raise VoldistError(f"cannot write {e.filename or 'an output'}: {e.strerror or e}") from None
            raise
        return [o for o, _ in self._staged]


@contextlib.contextmanager
def _signals_held():
    """Block SIGINT and SIGTERM (delivered on exit) where the platform allows it."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, ValueError, OSError):
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and missing parents; return the folders created (outermost first)."""
    missing = []
    f = folder
    while not f.exists() and f.parent != f:
        missing.append(f)
        f = f.parent
    for d in reversed(missing):
        d.mkdir()
    return list(reversed(missing))
