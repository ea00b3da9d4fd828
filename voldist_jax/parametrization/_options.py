"""The options of :func:`~voldist_jax.parametrization.parametrize`, without JAX (the CLI builds its flags
from them before any computation)."""

from __future__ import annotations

import dataclasses

from ..optim import OptimizeOptions, check_fields, option


@dataclasses.dataclass(frozen=True)
class ParametrizeOptions:
    """Options of the start map of :func:`parametrize` (the optimizer's are an :class:`OptimizeOptions`).

    **Fields:** each field's help text (its metadata, shown by ``voldist parametrize --help``) is its
    documentation: the interior start (`start`, `laplacian`), the boundary's sphere map (`flow_steps`,
    `flow_dt`, `relax_steps`) and the refinement (`refine_rounds`, `split_chords`). Validated on
    construction (:func:`~voldist_jax.optim.check_fields`).

    >>> ParametrizeOptions(start="radial").laplacian
    'uniform'
    """

    start: str = option(
        "harmonic",
        "interior start: harmonic extension of the sphere map, or the radial map (Eq. 24)",
        ("harmonic", "radial"),
    )
    laplacian: str = option("uniform", "Laplacian of the harmonic extension", ("uniform", "cotan"))
    flow_steps: int = option(30, "steps of the conformalized mean-curvature flow", check=lambda v: v >= 1, must=">= 1")
    flow_dt: float = option(0.2, "time step of the flow", check=lambda v: v > 0, must="> 0")
    relax_steps: int = option(
        100,
        "Newton steps that even out the sphere map's area distortion before the interior is built "
        "(conformal maps crowd protrusions into tiny caps); 0: none",
        check=lambda v: v >= 0,
        must=">= 0",
    )
    refine_rounds: int = option(
        3,
        "newton: where the untangling with the boundary held leaves tets inverted (at most 1000), split their "
        "interior edges and untangle again, at most this many times",
        check=lambda v: v >= 0,
        must=">= 0",
    )
    split_chords: bool = option(
        True,
        "split every interior edge between two boundary vertices first (with the boundary on the sphere "
        "such an edge is a fixed chord, and the tets around it may have no untangled position)",
    )

    def __post_init__(self):
        check_fields(self)

    def as_dict(self) -> dict:
        """Every field by name (the ``options`` object of the JSON report)."""
        return dataclasses.asdict(self)


#: The optimizer's defaults for a parametrization: projected Newton, the all-boundary tets get interior
#: vertices, at most 100 steps per stage. :func:`parametrize` runs Newton in two stages: the sphere map's
#: boundary held (untangling and optimizing against a fixed convex boundary is the robust part), then
#: sliding on the sphere (holding alone leaves distortion a sliding boundary removes). Newton's matrix is
#: the per-tet term's (``newton_hessian='tet'``, a 1-ring proxy: half the blocks of the full 2-ring Hessian
#: for about the same energy). Measured: docs/benchmarks.md (bench_parametrize).
PARAMETRIZE_OPTIMIZE = OptimizeOptions(
    boundary="sphere",
    split_boundary_tets=True,
    max_steps=100,
    untangle_steps=40,
    solver="newton",
    newton_hessian="tet",
)


#: Largest untangling patch (in rings) of the tries that refinement follows: where a 6-ring patch leaves tets
#: inverted, splitting their edges is cheaper than larger patches (docs/benchmarks.md, bench_parametrize).
QUICK_PATCH_RINGS = 6

#: Stopping test of the held-boundary stage (relative energy decrease of a step), which only starts the
#: sliding one: a tighter test spends its last steps on half steps that the sliding stage makes moot.
HELD_RTOL = 1e-3
