"""Layer 2, geometry: mesh files (io), domains (cube, wave Eq. 25/29, tetrahedralization) and maps
(radial ball/cylinder Eq. 22–24, cube, affine, Möbius).

Imports only from :mod:`voldist_jax.core`. The public names are re-exported by :mod:`voldist_jax`.
"""
