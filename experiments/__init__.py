"""Built-in experiments of `voldist run` (installed as ``voldist_jax.experiments``): one module per experiment."""
