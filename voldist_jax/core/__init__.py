"""Layer 1, the pure core: mesh type and rest geometry, Jacobians (Eq. 14–15), singular values
(Eq. 16), dilatations H, K, C (Eq. 7–9, 20–21), statistics (Eq. 11–12, 26–27) and energies.

Imports nothing from the other layers. The public names are re-exported by :mod:`voldist_jax`.
"""
