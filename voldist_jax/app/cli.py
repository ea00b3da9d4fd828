"""The ``voldist`` command: a thin argparse layer over the library.

Verbs: ``measure``, ``mesh`` / ``map`` (domains and parametrizations), ``optimize``, ``run``, ``render``, ``view``.
All computation is in float64. Bad input ends with one line ``voldist: error: ...`` and exit 2.
"""

from __future__ import annotations

import argparse
import sys

from . import _cli_compare, _cli_domains, _cli_measure, _cli_optimize, _cli_parametrize, _cli_render, _cli_run

EXIT_CODES = (
    "exit codes: 0 ok; 1 the result is not injective (optimize could not untangle); "
    "2 bad input or an output that cannot be written (one line 'voldist: error: ...'); "
    "130 interrupted (SIGINT or SIGTERM; no partial output is left)"
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="voldist", description="Volumetric distortion of maps between tet meshes.", epilog=EXIT_CODES
    )
    from .. import __version__

    ap.add_argument("--version", action="version", version=f"voldist_jax {__version__}")
    ap.add_argument(
        "--no-compile-cache",
        action="store_true",
        help="do not use JAX's persistent compilation cache ($VOLDIST_CACHE/jax; also VOLDIST_COMPILE_CACHE=0)",
    )
    sub = ap.add_subparsers(dest="command", required=True)
    for register in (
        _cli_measure.register,
        _cli_domains.register,
        _cli_optimize.register,
        _cli_parametrize.register,
        _cli_compare.register,
        _cli_run.register,
        _cli_render.register,
    ):
        register(sub)
    for p in sub.choices.values():
        p.epilog = p.epilog or EXIT_CODES
    return ap


def _raise_interrupt(signum, frame):
    from ._paths import request_interrupt

    request_interrupt(signum)
    raise KeyboardInterrupt


def _install_handlers() -> dict:
    """SIGINT (unless ignored, as in a shell's background job) and SIGTERM raise KeyboardInterrupt and
    are remembered; returns the previous handlers."""
    import signal

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            if signal.getsignal(sig) is signal.SIG_IGN:
                continue
            old[sig] = signal.signal(sig, _raise_interrupt)
        except ValueError:  # not the main thread: leave the signals alone
            pass
    return old


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    if isinstance(e, OSError) and e.filename and str(e.filename) not in text:
        text = f"{e.filename}: {text}"
    return text


def main(argv=None) -> int:
    """Run the CLI; returns the exit code (see :data:`EXIT_CODES`)."""
    import signal

    ap = build_parser()
    args = ap.parse_args(argv)
    from .._errors import VoldistError
    from ._jaxsetup import configure_jax  # here: JAX and the rest load only when a verb runs
    from ._paths import clear_interrupt, interrupted

    clear_interrupt()
    old = _install_handlers()
    try:
        configure_jax(compile_cache=False if args.no_compile_cache else None)
        rc = int(args.func(args) or 0)
        if interrupted():  # a library swallowed the KeyboardInterrupt; OutputSet wrote nothing after it
            raise KeyboardInterrupt
        return rc
    except (VoldistError, OSError, MemoryError) as e:  # OSError: missing input, unwritable output, full disk
        print(f"voldist: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("voldist: interrupted", file=sys.stderr)
        return 130
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def entry() -> None:
    """The ``voldist`` console script: :func:`main`, then exit with its code.

    After ``main`` returns, SIGINT and SIGTERM are ignored, so a signal during interpreter
    shutdown cannot turn a finished run into a death by signal (exit -2) instead of 0/1/2/130.
    """
    import signal

    rc = 130
    try:
        rc = main()
    except KeyboardInterrupt:  # arrived between main's handlers being restored and here
        rc = 130
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    sys.exit(rc)


if __name__ == "__main__":
    entry()
