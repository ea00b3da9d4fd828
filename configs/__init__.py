"""The experiment configs that ship with the package, as ``voldist_jax.configs`` (package data).

``voldist run default`` (or ``fig1``, ...) finds one by name; ``voldist run path/to/config.yaml`` runs any
file. A ``.py`` file here only so that the folder installs as a package.
"""
