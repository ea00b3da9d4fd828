"""Scale past one map and one device: many maps of one mesh in one call, the tet axis across devices.

- :func:`batched_fields` / :func:`batched_energy` evaluate many maps ``ys`` (shape ``(b, n, 3)``) of
  one mesh with ``jax.vmap``.
- :func:`shard_rest_geometry` lays the tet axis of a :class:`RestGeometry` across devices
  (``NamedSharding`` over a 1-D device mesh, axis ``"tets"``); every per-vertex array and the map
  stay replicated. The ring average of Eq. 15 is a ``segment_sum`` from tets to vertices, which XLA
  turns into a per-device partial sum plus one cross-device sum. The same code runs on several
  hosts after ``jax.distributed.initialize()``: ``jax.devices()`` then lists every host's devices.

The tet count is padded to a multiple of the device count with copies of tet 0 of zero weight
(zero volume and ring weights), which change no sum.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._energies import EnergyParams, vertex_energy
from ._jacobian import RestGeometry
from ._stats import distortion_fields


def batched_fields(rest: RestGeometry, ys, **options) -> dict:
    """:func:`distortion_fields` of each map in ``ys`` (``(b, n, 3)``): every field gains a leading axis b.

    **Arguments:**

    - `rest`: the rest geometry of the mesh (:func:`~voldist_jax.core.rest_geometry`).
    - `ys`: mapped points of b maps, shape `(b, n, 3)`, float.
    - `**options`: keyword arguments of :func:`~voldist_jax.core.distortion_fields`.

    **Returns:** the dict of :func:`~voldist_jax.core.distortion_fields`, each array with a leading axis of
    size b (shape `(b, ...)`), in its dtype there.
    """
    return jax.jit(jax.vmap(lambda y: distortion_fields(rest, y, **options)))(ys)


def batched_energy(rest: RestGeometry, ys, energy: str = "K+lambda*C_smooth", params=EnergyParams()):
    """:func:`vertex_energy` of each map in ``ys`` (``(b, n, 3)``), shape ``(b,)``.

    **Arguments:**

    - `rest`: the rest geometry of the mesh (:func:`~voldist_jax.core.rest_geometry`).
    - `ys`: mapped points of b maps, shape `(b, n, 3)`, float.
    - `energy`: a name of :data:`~voldist_jax.core.ENERGY_NAMES`.
    - `params`: the energy's parameters (:class:`~voldist_jax.core.EnergyParams`).

    **Returns:** the energy of each map, shape `(b,)`, in the dtype of `ys`.
    """
    return jax.vmap(lambda y: vertex_energy(rest, y, energy, params))(ys)


def shard_rest_geometry(rest: RestGeometry, devices=None) -> RestGeometry:
    """``rest`` with its tet axis split across ``devices`` (default: all of ``jax.devices()``).

    Functions of (rest, y) then run on every device's share of the tets under ``jax.jit``; their
    results equal the single-device ones to round-off.

    **Arguments:**

    - `rest`: the rest geometry to place (:func:`~voldist_jax.core.rest_geometry`).
    - `devices`: the devices to split the tets across, a sequence of ``jax.Device``; `None` for all of
      ``jax.devices()``.

    **Returns:** a :class:`~voldist_jax.core.RestGeometry` of the same dtypes whose per-tet fields (`tets`,
    `grads`, `volumes`, `w_volume`, `w_uniform`) have ``t + pad`` rows (a multiple of the device count,
    the padding of zero weight) sharded along axis ``"tets"``, and whose per-vertex fields are replicated;
    its `rings` is `None`.
    """
    devices = list(jax.devices() if devices is None else devices)
    n = len(devices)
    m = rest.n_tets
    pad = (-m) % n
    fields = {
        "tets": rest.tets,
        "grads": rest.grads,
        "volumes": rest.volumes,
        "w_volume": rest.w_volume,
        "w_uniform": rest.w_uniform,
    }
    if pad:
        idx = np.zeros(pad, np.int64)
        zero = ("volumes", "w_volume", "w_uniform")  # the padding tets weigh nothing
        fields = {k: jnp.concatenate([v, jnp.zeros_like(v[idx]) if k in zero else v[idx]]) for k, v in fields.items()}
    mesh = Mesh(np.asarray(devices), ("tets",))
    tets_axis = NamedSharding(mesh, P("tets"))
    replicated = NamedSharding(mesh, P())
    placed = {k: jax.device_put(v, tets_axis) for k, v in fields.items()}
    return RestGeometry(
        **placed,
        cell_volumes=jax.device_put(rest.cell_volumes, replicated),
        is_boundary=jax.device_put(rest.is_boundary, replicated),
        n_vertices=rest.n_vertices,
    )
