"""MkDocs hook: the CLI reference, generated from the ``voldist`` argparse parsers.

``docs/cli.md`` holds the marker ``<!-- cli-reference -->``; at build time it is replaced by one section
per verb (nested verbs such as ``mesh cube`` included) with its usage line, its description and a table
of every argument: flags, value, default, choices and help. Nothing is copied by hand, so a new flag
or default shows up at the next build. ``python docs/hooks/cli_reference.py`` prints the same Markdown.
"""

from __future__ import annotations

import argparse
import re

MARKER = "<!-- cli-reference -->"
_DEFAULT_IN_HELP = re.compile(r"\s*[(;,]?\s*\(?default:? ([^()]+?)\)?\s*$")


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def _default(action: argparse.Action, help_text: str) -> tuple[str, str]:
    """(default shown, help without a trailing '(default X)': the default column shows it)."""
    m = _DEFAULT_IN_HELP.search(help_text)
    stated = m.group(1).strip() if m else None
    if m:
        help_text = help_text[: m.start()].rstrip(" ;,")
    if isinstance(action, argparse._StoreTrueAction):
        return "off", help_text
    if isinstance(action, argparse._StoreFalseAction):
        return "on", help_text
    if not action.option_strings:
        return ("required" if action.nargs not in ("?", "*") else (stated or "—")), help_text
    if action.required:
        return "required", help_text
    value = action.default
    if value is None or value is argparse.SUPPRESS:
        # options-dataclass flags (app/_cli_options.py) leave argparse's default unset and state it in the help
        if stated is None:
            return "—", help_text
        value = {"True": True, "False": False}.get(stated, stated)
    if isinstance(action, argparse.BooleanOptionalAction) or isinstance(value, bool):
        return ("on" if value in (True, "on") else "off"), help_text
    shown = " ".join(map(str, value)) if isinstance(value, list | tuple) else str(value)
    return _code(shown), help_text


def _flag(action: argparse.Action) -> str:
    if not action.option_strings:
        return _code(action.metavar if isinstance(action.metavar, str) else action.dest.upper())
    names = list(action.option_strings)
    if action.nargs == 0:
        return ", ".join(_code(n) for n in names)
    metavar = action.metavar if isinstance(action.metavar, str) else action.dest.upper()
    if action.choices is not None and action.metavar is None:
        metavar = "CHOICE"
    return ", ".join(_code(f"{n} {metavar}") for n in names)


def _table(parser: argparse.ArgumentParser, actions: list[argparse.Action]) -> list[str]:
    formatter = parser._get_formatter()
    lines = ["| argument | default | choices | help |", "|---|---|---|---|"]
    for action in actions:
        help_text = formatter._expand_help(action) if action.help else ""
        default, help_text = _default(action, help_text)
        choices = ", ".join(_code(str(c)) for c in action.choices) if action.choices is not None else ""
        if action.nargs == "append" or isinstance(action, argparse._AppendAction):
            help_text += " (repeatable)"
        lines.append(f"| {_escape(_flag(action))} | {_escape(default)} | {_escape(choices)} | {_escape(help_text)} |")
    return lines


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                out.append((name, helps.get(name, ""), sub))
    return out


def _section(parser: argparse.ArgumentParser, level: int, summary: str) -> list[str]:
    lines = [f"{'#' * level} `{parser.prog}`", ""]
    if summary:
        lines += [summary[:1].upper() + summary[1:] + ".", ""]
    usage = parser.format_usage().strip()
    lines += ["```text", usage, "```", ""]
    if parser.description and parser.description != summary:
        lines += [parser.description, ""]
    for group in parser._action_groups:
        actions = [
            a
            for a in group._group_actions
            if not isinstance(a, argparse._HelpAction | argparse._SubParsersAction) and a.help != argparse.SUPPRESS
        ]
        if actions:
            lines += [f"**{group.title}**", "", *_table(parser, actions), ""]
    subs = _subcommands(parser)
    if subs and level > 2:
        lines += ["Subcommands: " + ", ".join(f"`{name}`" for name, _, _ in subs) + ".", ""]
    for _name, help_text, sub in subs:
        lines += _section(sub, level + 1, help_text)
    return lines


def cli_markdown() -> str:
    """The whole reference, from :func:`voldist_jax.app.cli.build_parser`."""
    from voldist_jax.app.cli import build_parser

    parser = build_parser()
    lines = _section(parser, 2, "")
    if parser.epilog:
        lines += [f"*{parser.epilog[:1].upper() + parser.epilog[1:]}.*", ""]
    return "\n".join(lines)


def on_page_markdown(markdown: str, page, config, files) -> str:
    """MkDocs ``on_page_markdown`` event: fill the marker of the CLI page."""
    if MARKER in markdown:
        return markdown.replace(MARKER, cli_markdown())
    return markdown


if __name__ == "__main__":
    print(cli_markdown())
