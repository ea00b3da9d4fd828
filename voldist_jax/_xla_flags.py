"""The XLA CPU flag the package adds on import (before JAX's backend starts): see :func:`tuned_xla_flags`."""

from __future__ import annotations

from collections.abc import Mapping

#: Added to ``XLA_FLAGS`` on the jaxlib versions it was measured on (an unknown flag aborts XLA's start).
FLAG = "--xla_cpu_use_fusion_emitters=false"
TESTED_JAXLIB = ((0, 10),)


def tuned_xla_flags(environ: Mapping[str, str], jaxlib_version: str | None) -> str | None:
    """The ``XLA_FLAGS`` value to set, or None to leave the environment as it is.

    XLA's CPU backend compiles the 3×3 singular-value kernel (the cyclic Jacobi loop in every measure,
    energy and Newton program) about a third faster with its older loop emitters, for the same run time of
    the compiled code (measured: docs/benchmarks.md). The flag is added
    only on the jaxlib versions of :data:`TESTED_JAXLIB` (XLA aborts the process on a flag it does not
    know), only when ``XLA_FLAGS`` does not set it already (a user's own choice wins), and not at all
    when ``VOLDIST_XLA_FLAGS=0``.

    >>> tuned_xla_flags({"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}, "0.10.2")
    '--xla_force_host_platform_device_count=4 --xla_cpu_use_fusion_emitters=false'
    >>> tuned_xla_flags({}, "0.11.0") is None
    True
    """
    if environ.get("VOLDIST_XLA_FLAGS", "1").lower() in ("0", "false", "no", "off"):
        return None
    flags = environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags or jaxlib_version is None:
        return None
    try:
        minor = tuple(int(p) for p in jaxlib_version.split(".")[:2])
    except ValueError:
        return None
    if minor not in TESTED_JAXLIB:
        return None
    return f"{flags} {FLAG}".strip()


def installed_jaxlib() -> str | None:
    """jaxlib's version string from its installed metadata, without importing it (None if jaxlib is missing)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxlib")
    except PackageNotFoundError:
        return None
