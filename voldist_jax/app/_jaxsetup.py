"""Process-wide JAX settings of the CLI and the experiment runner: float64 and the compilation cache."""

from __future__ import annotations

import os
from pathlib import Path

from ..geometry import cache_dir


def configure_jax(compile_cache: bool | None = None) -> Path | None:
    """Enable float64 and JAX's persistent compilation cache under ``cache_dir()/jax``.

    The cache is on unless ``compile_cache`` is False or ``VOLDIST_COMPILE_CACHE=0``; a second process
    then loads the optimizer's compiled programs instead of compiling them again. Returns the cache
    folder (None when off).
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    if compile_cache is None:
        compile_cache = os.environ.get("VOLDIST_COMPILE_CACHE", "1") not in ("0", "false", "no", "off")
    if not compile_cache:
        return None
    path = cache_dir() / "jax"
    jax.config.update("jax_compilation_cache_dir", str(path))
    # the jitted programs, whose compiling dominates a short process's start (the optimizer's small pieces
    # add up), but not the eager op-by-op ones, which compile fast and would fill the cache with one entry
    # per op and shape (measured: docs/benchmarks.md, benchmarks/bench_slim_process.py, cold vs warm cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def memory_mappings() -> int:
    """Memory mappings of this process (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/maps", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return 0


def release_compiled_programs(limit: int = 20_000) -> bool:
    """Free JAX's compiled programs (and collect) when this process holds more than ``limit`` mappings.

    Every XLA CPU executable keeps about 3 memory mappings until freed, and Linux refuses new ones past
    ``vm.max_map_count`` (65,530 by default): a fig6 run (8 poses, each of its own size) died that way in
    its 6th pose, "LLVM ERROR: Unable to allocate section memory". The runner calls this between points.
    Returns whether it freed them.
    """
    if memory_mappings() <= limit:
        return False
    import gc

    import jax

    jax.clear_caches()
    gc.collect()
    return True
