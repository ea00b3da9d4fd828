"""Test configuration: float64 and strict dtype promotion everywhere; no persistent compilation cache; data location.

The tests compile many small programs and run each a few times, so XLA's backend optimizations are
turned down (about 40% less compile time; results are the same to round-off).
"""

import os
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")
# The CLI tests call main(), which would turn JAX's persistent compilation cache on for the rest of this
# process; thousands of small programs then go through it. One CI run segfaulted reading an entry back
# (jax/_src/compilation_cache.py get_executable_and_time, in a doctest's eager jnp.where), so the tests
# run without it.
os.environ["VOLDIST_COMPILE_CACHE"] = "0"

import contextlib
import logging

import jax
import pytest

from voldist_jax.internal import jaxsetup

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture(autouse=True)
def _free_compiled_programs():
    """Drop JAX's compiled programs when this process holds many memory mappings. Every XLA CPU
    executable keeps about 3 until it is freed (300 small jits: +962 maps; ``jax.clear_caches()`` and a
    collection freed them). The whole suite in one process passed Linux's vm.max_map_count (65,530),
    and the next compile segfaulted inside XLA. The experiment runner does the same between points."""
    yield
    jaxsetup.release_compiled_programs(20_000)


REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VOLDIST_DATA", REPO.parent / "shared" / "data"))


def data_path(rel: str) -> Path:
    """Path of a file in the shared data folder, or skip the test saying where it looked."""
    p = DATA / rel
    if not p.exists():
        pytest.skip(f"data file {rel} not found under {DATA} (set VOLDIST_DATA to the shared/data folder)")
    return p


@pytest.fixture
def data():
    return data_path


@contextlib.contextmanager
def lowered_programs():
    """Collect the names of the programs JAX traces and lowers inside the block (``jit_points_value_and_grad``,
    ...): a program served from JAX's in-memory caches is not lowered again, so an empty list means that
    nothing was retraced. Reads JAX's own debug log line ("Compiling NAME with global shapes ..."), no private
    state."""
    names: list[str] = []

    class _Handler(logging.Handler):
        def emit(self, record):
            if record.msg.startswith("Compiling %s"):
                names.append(str(record.args[0]))

    log = logging.getLogger("jax._src.interpreters.pxla")
    handler, level = _Handler(logging.DEBUG), log.level
    log.addHandler(handler)
    log.setLevel(logging.DEBUG)
    try:
        yield names
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
