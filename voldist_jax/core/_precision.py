"""Run a function in float64 whatever the global JAX setting."""

from __future__ import annotations

import functools

import jax


def in_float64(fn):
    """Decorator: call ``fn`` inside ``jax.enable_x64(True)`` (arrays it creates are float64).

    The optimizer needs this for its flip test, its +inf guard and a bitwise boundary; the sphere
    stage for landing the boundary on the sphere to round-off.

    **Arguments:**

    - `fn`: the function to wrap, any signature.

    **Returns:** a function of `fn`'s signature (``functools.wraps``) that returns what `fn` returns; the
    JAX arrays `fn` creates are float64 (int64 for integers) unless it asks for another dtype.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return wrapper
