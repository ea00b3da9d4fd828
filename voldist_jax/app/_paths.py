"""Output paths: nothing the user gave is overwritten."""

from __future__ import annotations

import os
from pathlib import Path

from .._errors import VoldistError


def refuse_overwrite(out, *inputs, what: str = "output") -> None:
    """Raise unless ``out`` differs from every input path (by path, and by ``os.path.samefile`` for links)."""
    if out is None:
        return
    o = Path(out)
    for p in inputs:
        if p is None:
            continue
        p = Path(p)
        same = o.resolve() == p.resolve()
        if not same and o.exists() and p.exists():
            same = os.path.samefile(o, p)
        if same:
            raise VoldistError(f"{what} {out} is the input file {p}: refusing to overwrite an input")
