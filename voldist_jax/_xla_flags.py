"""The XLA CPU flag the package adds on import (before JAX's backend starts): see :func:`tuned_xla_flags`."""

from __future__ import annotations

from collections.abc import Mapping

#: Added to ``XLA_FLAGS`` on the jaxlib versions it was measured on (an unknown flag aborts XLA's start).
FLAG = "--xla_cpu_use_fusion_emitters=false"
TESTED_JAXLIB = ((0, 10),)


def tuned_xla_flags(environ: Mapping[str, str], jaxlib_version: str | None) -> str | None:
    """The ``XLA_FLAGS`` value to set, or None to leave the environment as it is.

    XLA's CPU backend compiles the 3×3 singular-value kernel (the cyclic Jacobi loop in every measure,
    energy and Newton program) about 35% faster with its older loop emitters: 0.60–0.82 s against
    0.83–1.34 s per program here, and spot's ``parametrize`` compiled its 47 programs in 8.6–9.9 s
    against 14.5–15.3 s, for the same run time of the compiled code (README, "Speed"). The flag is added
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
    """jaxlib's version string without starting JAX (None if jaxlib is missing)."""
    try:
        from jaxlib.version import __version__
    except ImportError:
        return None
    return str(__version__)
