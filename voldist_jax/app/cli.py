"""The ``voldist`` command: a thin argparse layer over the library.

Verbs: ``measure``, ``mesh`` / ``map`` (domains and parametrizations), ``optimize``, ``run``.
All computation is in float64. Bad input ends with one line ``voldist: error: ...`` and exit 2.
"""

from __future__ import annotations

import argparse
import sys

from . import _cli_domains, _cli_measure, _cli_optimize, _cli_parametrize, _cli_run
from ._jaxsetup import configure_jax


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="voldist", description="Volumetric distortion of maps between tet meshes.")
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
        _cli_run.register,
    ):
        register(sub)
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    configure_jax(compile_cache=False if args.no_compile_cache else None)
    from .._errors import VoldistError

    try:
        return int(args.func(args) or 0)
    except (VoldistError, FileNotFoundError) as e:
        print(f"voldist: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("voldist: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
