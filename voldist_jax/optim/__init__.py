"""Layer 3, optimization: flip-free line search, refinement of all-boundary tets, untangling (Garanzha;
on the sphere), the objective ``fn(y, args)``, solver loops and the driver :func:`optimize_map`.

Imports only from :mod:`voldist_jax.core` and :mod:`voldist_jax.geometry`. Never prints.
"""
