"""argparse flags derived from an options dataclass (one flag per field, help and choices from its metadata)."""

from __future__ import annotations

import argparse
import dataclasses

_TYPES = {"int": int, "float": float, "str": str, "bool": bool}


def add_option_arguments(parser: argparse.ArgumentParser, cls, group: str | None = None) -> None:
    """Add ``--field-name`` for every field of ``cls``; defaults are left unset (None) so that only
    the flags a user gave override the options. A flag the parser already has (an earlier group's field of the
    same name: ``compare``'s ``--target`` is :class:`~voldist_jax.BetweenOptions`') stays that group's."""
    target = parser.add_argument_group(group) if group else parser
    taken = {s for a in parser._actions for s in a.option_strings}
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        if flag in taken:
            continue
        typ = f.type if isinstance(f.type, type) else _TYPES[f.type]
        meta = f.metadata
        help_ = f"{meta.get('help', '')} (default {f.default})"
        if typ is bool:
            target.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None, help=help_)
            continue
        target.add_argument(
            flag,
            dest=f.name,
            type=typ,
            default=None,
            choices=meta.get("choices"),
            metavar=None if meta.get("choices") else f.name.upper(),
            help=help_,
        )


def options_from_args(cls, args: argparse.Namespace, base=None):
    """An instance of ``cls``: ``base`` (or the defaults) with the flags given on the command line."""
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None}
    return dataclasses.replace(base or cls(), **given)
