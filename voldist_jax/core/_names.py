"""The names of the energies and σ kernels, without JAX: what options, configs and CLI flags validate against.

``voldist --help`` lists them without importing JAX. :data:`~voldist_jax.core.ENERGIES` (the registry of
functions) has exactly the names of :data:`ENERGY_NAMES`, in the same order; a test checks it.
"""

#: Every energy of :data:`voldist_jax.core.ENERGIES`, by name.
ENERGY_NAMES = (
    "K",
    "K_smooth",
    "C",
    "C_smooth",
    "H",
    "K+lambda*C",
    "K+lambda*C_smooth",
    "(K+lambda*C_smooth)^p",
    "symmetric_dirichlet",
    "exp_symmetric_dirichlet",
    "amips",
    "conformal_amips",
    "arap",
)

#: The 3×3 singular-value kernels: ``jacobi`` (pure JAX, :mod:`voldist_jax.core._svd3`) or ``lapack``.
SIGMA_METHODS = ("jacobi", "lapack")
