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

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop JAX's compiled programs after each test module. Every XLA CPU executable keeps memory
    mappings; over the whole suite one process passed Linux's vm.max_map_count (65,530; 12,237 maps
    after 90 s of tests), and the next compile segfaulted inside XLA."""
    yield
    jax.clear_caches()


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
