"""Config sections → library calls: build a domain, a start map, measure, optimize, write fields.

Experiments compose these; they hold no logic of their own.
"""

from __future__ import annotations

import warnings

import numpy as np

from .._errors import ConfigError
from ..core import OrientationNotice, TetMesh
from ..geometry import fields_for_vtu, read_mesh, write_mesh
from ..optim import OptimizeOptions
from ._config import MESHERS, DomainConfig, MapConfig, MeasureConfig, resolve_path


def make_domain(d: DomainConfig, target_tets: int | None = None) -> TetMesh:
    """The source tet mesh described by a ``domain`` section (a surface meshed to ``target_tets`` if given).

    **Arguments:**

    - `d`: the :class:`DomainConfig`.
    - `target_tets`: ``surface`` with `keep_topology`: about how many tets to mesh it to (None: by
      `d.edge_length`).

    **Returns:** the source :class:`~voldist_jax.core.TetMesh` (points `(n, 3)` float64, tets `(m, 4)` int).

    **Raises:** :class:`~voldist_jax.ConfigError` for a ``wave`` with unequal amplitude and frequency lists,
    or a file kind without a `path`.
    """
    from .. import geometry

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OrientationNotice)
        if d.kind == "cube":
            return geometry.cube_mesh(d.n, split=d.split)
        if d.kind == "wave":
            if len(d.amplitude) != len(d.frequency):
                raise ConfigError(f"domain: {len(d.amplitude)} amplitudes but {len(d.frequency)} frequencies")
            return geometry.wave_mesh(
                list(zip(d.amplitude, d.frequency)), edge_length=d.edge_length, resolution=d.resolution
            )
        if d.path is None:
            raise ConfigError(f"domain.kind={d.kind!r} needs domain.path")
        p = resolve_path(d.path)
        if d.kind == "surface" and d.keep_topology:
            from ..geometry import mesh_surface_keeping_topology

            return mesh_surface_keeping_topology(
                p, edge_length=d.edge_length, target_tets=target_tets, meshers=MESHERS[d.mesher]
            )[0]
        if d.kind == "surface":
            return geometry.mesh_from_surface_file(p, edge_length=d.edge_length)
        return read_mesh(p)


def normalize_to_unit_sphere(mesh: TetMesh) -> TetMesh:
    """Translate and scale a mesh so its smallest enclosing sphere is the unit sphere at the origin.

    Then k(D, B³) = 1 (Eq. 21) and the qi dilatations of different shapes are comparable.

    **Arguments:**

    - `mesh`: the :class:`~voldist_jax.core.TetMesh`.

    **Returns:** a new :class:`~voldist_jax.core.TetMesh` with the same tets and name, points `(n, 3)` float64.
    """
    from ..core import smallest_enclosing_sphere

    c, r = smallest_enclosing_sphere(mesh.points)
    return TetMesh((mesh.points - c) / r, mesh.tets, name=mesh.name)


def make_map(mesh: TetMesh, m: MapConfig):
    """The start map of a ``map`` section.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices).
    - `m`: the :class:`MapConfig`.

    **Returns:** `(y, report)`: the image points `y`, shape `(n, 3)` float64, and for ``ball`` and
    ``cylinder`` the :class:`~voldist_jax.geometry.RadialMapReport` (None for the other kinds).
    """
    from .. import geometry

    center = m.center
    if isinstance(center, list):
        center = np.asarray(center, dtype=float)
    if m.kind == "ball":
        return geometry.ball_map(mesh, a=m.a, center=center, radius=m.radius, return_report=True)
    if m.kind == "cylinder":
        return geometry.cylinder_map(mesh, a=m.a, axis=m.axis, center=center, radius=m.radius, return_report=True)
    if m.kind == "cube-ball":
        return geometry.cube_ball_map(mesh.points), None
    if m.kind == "cube-cylinder":
        return geometry.cube_cylinder_map(mesh.points), None
    return mesh.points.copy(), None


def measure_cfg(mesh, y, m: MeasureConfig):
    """:func:`~voldist_jax.core.measure` with a config's ``measure`` section.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices).
    - `y`: the image points, shape `(n, 3)`, float.
    - `m`: the ``measure`` section (its `weights`, `sigma` and `directions`).

    **Returns:** the :class:`~voldist_jax.core.Measurement` of the map.
    """
    from ..core import measure

    return measure(mesh, y, weights=m.weights, sigma=m.sigma, directions=m.directions)  # type: ignore[arg-type]


def optimize_cfg(mesh, y, o: OptimizeOptions, progress=None):
    """Run the optimizer with a config's ``optimize`` section (an :class:`OptimizeOptions`).

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices).
    - `y`: the start map's image points, shape `(n, 3)`, float.
    - `o`: the :class:`~voldist_jax.OptimizeOptions`.
    - `progress`: passed to :func:`~voldist_jax.optimize_map` (a line callback such as a
      :class:`StageProgress`, or None).

    **Returns:** the :class:`~voldist_jax.OptimizeResult`.
    """
    from ..optim import optimize_map

    return optimize_map(mesh, y, o, progress=progress)


def parametrize_cfg(mesh, o: OptimizeOptions, start: str = "harmonic", progress=None):
    """:func:`~voldist_jax.parametrization.parametrize` with a config's ``optimize`` section.

    **Arguments:**

    - `mesh`: the source :class:`~voldist_jax.core.TetMesh`.
    - `o`: the :class:`~voldist_jax.OptimizeOptions` of the optimizer stages.
    - `start`: the :class:`~voldist_jax.parametrization.ParametrizeOptions` start (default ``harmonic``).
    - `progress`: passed to :func:`~voldist_jax.parametrization.parametrize` (a line callback such as a
      :class:`StageProgress`, or None).

    **Returns:** the :class:`~voldist_jax.parametrization.ParametrizeResult`.
    """
    from ..parametrization import ParametrizeOptions, parametrize

    return parametrize(mesh, ParametrizeOptions(start=start), o, progress=progress)


def write_fields_vtu(path, mesh: TetMesh, y, measurement, extra_point=None):
    """Write the image mesh with K, C, H, σ, det per vertex and per tet (and the source positions), atomically.

    **Arguments:**

    - `path`: the file to write (a meshio format by extension, ``.vtu`` for ParaView).
    - `mesh`: the source :class:`~voldist_jax.core.TetMesh` (`n` vertices).
    - `y`: the image points, shape `(n, 3)`, float.
    - `measurement`: the :class:`~voldist_jax.core.Measurement` of the map.
    - `extra_point`: more point fields, name → array with `n` rows (None: none).

    **Returns:** the written path (a `pathlib.Path`).
    """
    pdata, cdata = fields_for_vtu(measurement.fields)
    pdata["source_position"] = mesh.points
    pdata.update(extra_point or {})
    return write_mesh(path, y, mesh.tets, pdata, cdata)


def robust_stats(measurement) -> dict:
    """Statistics insensitive to a few huge values: medians, trimmed (p99) cell means, log-means.

    Taken over the vertices that are not inverted and have a finite K.

    **Arguments:**

    - `measurement`: a :class:`~voldist_jax.core.Measurement`.

    **Returns:** a dict of floats: `K_median`, `K_trimmed_mean` (the mean of the values up to the 99th
    percentile), `K_log_mean` (the geometric mean), and the same three for `C`.
    """
    f = measurement.fields
    ok = ~f["inverted_v"] & np.isfinite(f["K_v"])
    out = {}
    for q in ("K", "C"):
        v = f[f"{q}_v"][ok]
        cut = np.percentile(v, 99)
        keep = v <= cut
        out[f"{q}_median"] = float(np.median(v))
        out[f"{q}_trimmed_mean"] = float(np.mean(v[keep]))
        out[f"{q}_log_mean"] = float(np.exp(np.mean(np.log(v))))
    return out
