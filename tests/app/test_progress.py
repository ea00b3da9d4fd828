"""Progress you can see: the CLI's rich bar per optimizer stage, and plain lines off a terminal."""

from __future__ import annotations

import io

from rich.console import Console

import voldist_jax as vj


def _run(progress):
    m = vj.cube_mesh(2)
    return vj.optimize_map(m, vj.cube_ball_map(m.points), solver="newton", max_steps=5, progress=progress)


def test_on_a_terminal_each_solver_stage_draws_a_bar_with_the_measures():
    out = io.StringIO()
    con = Console(file=out, force_terminal=True, width=160)
    prog = vj.app.StageProgress(con)
    events = []
    begin, advance = prog.begin, prog.advance
    prog.begin = lambda name, total: (events.append(("begin", name, total)), begin(name, total))[-1]
    prog.advance = lambda i, row: (events.append(("advance", i, row is not None)), advance(i, row))[-1]
    res = _run(prog)
    assert events[0] == ("begin", "newton, fixed boundary", 5)
    steps = [e[1] for e in events if e[0] == "advance"]
    assert steps and steps == sorted(steps) and steps[-1] == res.steps  # every step, in order
    text = out.getvalue()
    assert "step     0" in text  # the library's lines still print, above the bar
    assert "newton, fixed boundary" in text and "K̄" in text  # the bar drew, with its measures


def test_off_a_terminal_or_quiet_there_are_plain_lines_or_nothing():
    out = io.StringIO()
    con = Console(file=out, force_terminal=False, width=160)
    prog = vj.app.StageProgress(con)
    assert not prog.bars
    _run(prog)
    text = out.getvalue()
    assert "step     0" in text and "\x1b[" not in text  # lines, no escape codes
    quiet = io.StringIO()
    _run(vj.app.StageProgress(Console(file=quiet, force_terminal=True), quiet=True))
    assert quiet.getvalue() == ""
