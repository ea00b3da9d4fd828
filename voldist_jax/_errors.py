"""Typed exceptions. Every message says what was received."""


class VoldistError(ValueError):
    """Base class of all errors raised by voldist_jax on bad input."""


class MeshError(VoldistError):
    """A tetrahedral mesh is malformed (shapes, indices, NaN, degenerate or mixed-orientation tets)."""


class MeshFormatError(VoldistError):
    """A mesh file cannot be read: unknown extension, malformed line, missing variable."""


class MapError(VoldistError):
    """A map (image points) does not fit its source mesh, or a parametrization failed."""


class ConfigError(VoldistError):
    """An experiment config is invalid (unknown key, wrong type, bad value)."""


class SurfaceError(VoldistError):
    """A boundary surface is not a closed, manifold, consistently oriented triangle mesh."""


def first_indices(mask_or_idx, n: int = 5) -> str:
    """Format the first ``n`` indices of a boolean mask or index array, e.g. ``'[3, 17, 40, ...]'``."""
    import numpy as np

    a = np.asarray(mask_or_idx)
    idx = np.flatnonzero(a) if a.dtype == bool else a.ravel()
    shown = ", ".join(str(int(i)) for i in idx[:n])
    return f"[{shown}{', ...' if idx.size > n else ''}]"
