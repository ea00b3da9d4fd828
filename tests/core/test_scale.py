"""Many maps in one call (vmap) and the tet axis sharded across (host) devices."""

import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np

import voldist_jax as vj
from voldist_jax.core import batched_energy, batched_fields


def test_batched_fields_and_energy_equal_one_map_at_a_time():
    m = vj.cube_mesh(2)
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    rng = np.random.default_rng(0)
    ys = jnp.asarray(np.stack([m.points + 0.05 * rng.normal(size=m.points.shape) for _ in range(3)]))
    f = batched_fields(rest, ys)
    e = batched_energy(rest, ys)
    assert f["K_v"].shape == (3, m.n_vertices) and e.shape == (3,)
    for i in range(3):
        np.testing.assert_allclose(f["K_v"][i], vj.distortion_fields(rest, ys[i])["K_v"], rtol=1e-12)
        np.testing.assert_allclose(e[i], vj.vertex_energy(rest, ys[i]), rtol=1e-12)


SHARDED = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    import voldist_jax as vj
    from voldist_jax.internal import svd3 as _svd3
    from voldist_jax.core import mapped_jacobians
    from voldist_jax.core import shard_rest_geometry
    assert len(jax.devices()) == 4
    # the tets' σ go block by block (as on large meshes); 136 = 8 · 17 padded tets: gcd 8, groups padded 17 → 18
    _svd3.BLOCK, _svd3.BLOCKED_ABOVE = 16, 16
    m = vj.cube_mesh(3, split=5)  # 135 tets: not a multiple of 4, so the tet axis is padded
    rest = vj.rest_geometry(m, dtype=jnp.float64)
    y = jnp.asarray(vj.cube_ball_map(m.points))
    f = lambda r, y: vj.vertex_energy(r, y, "K+lambda*C_smooth") + vj.tet_energy(r, y, "K+lambda*C_smooth")
    vg = jax.jit(jax.value_and_grad(f, argnums=1))
    e1, g1 = vg(rest, y)
    sharded = shard_rest_geometry(rest)
    assert len(sharded.tets.sharding.device_set) == 4
    e4, g4 = vg(sharded, y)
    assert abs(float(e4 - e1)) <= 1e-12 * abs(float(e1)), (float(e1), float(e4))
    assert float(jnp.max(jnp.abs(g4 - g1))) <= 1e-12 * float(jnp.max(jnp.abs(g1))), float(jnp.max(jnp.abs(g4 - g1)))
    def collectives(f, *args):  # the cross-device operations in f's compiled program
        hlo = f.lower(*args).compile().as_text()
        return [c for c in ("all-gather", "all-to-all", "collective-permute", "all-reduce") if c in hlo]

    sigma = jax.jit(lambda r, y: _svd3.singular_values_3x3(mapped_jacobians(r, y)))
    assert sigma(sharded, y).sharding.spec == jax.sharding.PartitionSpec("tets"), sigma(sharded, y).sharding  # kept
    assert not collectives(sigma, sharded, y), collectives(sigma, sharded, y)
    spec = jax.sharding.NamedSharding(sharded.tets.sharding.mesh, jax.sharding.PartitionSpec("tets"))
    for m in (132, 140, 136):  # gcd with 16: 4, 4, 8; all padded inside their groups
        j = jax.device_put(jnp.asarray(np.random.default_rng(m).normal(size=(m, 3, 3))), spec)
        s = jax.jit(lambda j: _svd3.singular_values_3x3(j))
        assert s(j).sharding.spec == jax.sharding.PartitionSpec("tets"), (m, s(j).sharding)
        assert not collectives(s, j), (m, collectives(s, j))
        ref = np.linalg.svd(np.asarray(j), compute_uv=False)
        assert np.max(np.abs(np.asarray(s(j)) - ref)) <= 1e-13 * np.max(ref), m
    print("ok")
    """
)


def test_sharded_energy_and_gradient_equal_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]
