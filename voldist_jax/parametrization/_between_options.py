"""The options of :func:`~voldist_jax.parametrization.map_between`, without JAX (the CLI builds its flags
from them before any computation)."""

from __future__ import annotations

import dataclasses

from ..optim import TARGETS, check_fields, option

#: The ways :func:`~voldist_jax.parametrization.map_between` aligns the two balls.
ALIGNMENTS = ("auto", "identity")


@dataclasses.dataclass(frozen=True)
class BetweenOptions:
    """Options of :func:`map_between` (the optimizer's own are an :class:`~voldist_jax.OptimizeOptions`)."""

    align: str = option(
        "auto",
        "rotation R between the two balls: identity (pre-aligned inputs), or auto: the best by the composed "
        "start's score of the identity and the 24 rotations taking A's principal axes onto B's",
        ALIGNMENTS,
    )
    affine_candidates: bool = option(
        True,
        "align auto: also try, for each rotation, the affine map nearest to its composed start, refined by "
        "affine ICP of A's boundary onto B's surface (the start when B is an affine image of A)",
    )
    held_steps: int = option(
        100, "Newton steps with A's boundary held where the composed start puts it", check=lambda v: v >= 0, must=">= 0"
    )
    slide_rounds: int = option(
        12,
        "rounds of the sliding stage: A's boundary vertices move in the tangent planes of B's surface and are "
        "put back on it through g2's sphere coordinates; 0: the boundary stays held",
        check=lambda v: v >= 0,
        must=">= 0",
    )
    slide_steps: int = option(25, "L-BFGS steps per sliding round", check=lambda v: v >= 1, must=">= 1")
    slide_rtol: float = option(
        1e-6,
        "the sliding stage stops when a round lowers the energy by less than this, relative",
        check=lambda v: v > 0,
        must="> 0",
    )

    target: str = option(
        "mean",
        "mean: the sliding stage minimizes the optimizer's energy (ΣK + λC, a mean), and the max K of that map is "
        "the estimate; max: then it minimizes the p-norm of K (tets and Eq. 15 vertices), p = 4, 8, ... up to "
        "max_p, whose limit is max K (Eq. 11)",
        TARGETS,
    )
    max_p: int = option(32, "target max: the last p of the p-norm stages", check=lambda v: v >= 4, must=">= 4")

    def __post_init__(self):
        check_fields(self)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)
