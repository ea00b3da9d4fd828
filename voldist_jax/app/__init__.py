"""Layer 4, the application: the ``voldist`` CLI, strict configs, the experiment runner, reports and plots.

The only layer that prints. Experiments (``experiments/*.py``, installed as
``voldist_jax.experiments``) use the names below; they hold no library logic of their own.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from ..geometry import write_text as write_text
    from ._cli_compare import compare_shapes as compare_shapes
    from ._cli_compare import label_separation as label_separation
    from ._cli_compare import pair_list as pair_list
    from ._cli_optimize import history_csv as history_csv
    from ._config import MAP_KINDS as MAP_KINDS
    from ._config import MESHERS as MESHERS
    from ._config import DomainConfig as DomainConfig
    from ._config import MapConfig as MapConfig
    from ._config import is_int as is_int
    from ._config import is_number as is_number
    from ._config import need as need
    from ._config import one_of as one_of
    from ._pipeline import make_domain as make_domain
    from ._pipeline import make_map as make_map
    from ._pipeline import measure_cfg as measure_cfg
    from ._pipeline import normalize_to_unit_sphere as normalize_to_unit_sphere
    from ._pipeline import optimize_cfg as optimize_cfg
    from ._pipeline import parametrize_cfg as parametrize_cfg
    from ._pipeline import robust_stats as robust_stats
    from ._pipeline import write_fields_vtu as write_fields_vtu
    from ._plots import cross_section as cross_section
    from ._plots import curves as curves
    from ._plots import distribution_plots as distribution_plots
    from ._plots import energy_curve as energy_curve
    from ._plots import energy_title as energy_title
    from ._plots import matrix_plot as matrix_plot
    from ._plots import scatter_plane as scatter_plane
    from ._plots import scatter_planes as scatter_planes
    from ._progress import StageProgress as StageProgress
    from ._render import RenderResult as RenderResult
    from ._render import render_map as render_map
    from ._render import view_map as view_map
    from ._report import summary_lines as summary_lines

__getattr__, __dir__ = lazy_exports(__name__, __file__)
del TYPE_CHECKING, lazy_exports
