"""singular_values_3x3 against LAPACK (jnp.linalg.svd) and finite differences, float64 (conftest)."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from voldist_jax.core import sigma_and_det, signed_det_3x3
from voldist_jax.core import singular_values_3x3 as _sv
from voldist_jax.internal import svd3 as _svd3

singular_values_3x3 = jax.jit(_sv)  # one compilation per shape keeps the tests fast


def rot(seed, reflect=False):
    """A random rotation (det +1), or a reflection (det −1)."""
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    q = q * np.sign(np.linalg.det(q))
    return q @ np.diag([1.0, 1.0, -1.0]) if reflect else q


def usv(s, seed=0, reflect=False):
    """R1 diag(s) R2 with random rotations (R1 a reflection if ``reflect``)."""
    return rot(seed, reflect) @ np.diag(s) @ rot(seed + 100).T


def smooth_max(a, b, delta=1e-2):
    return 0.5 * (a + b + jnp.sqrt((a - b) ** 2 + delta**2))


def kc_smooth(j):
    """Σ (K + C) with smooth max (det > 0 here)."""
    s, d = sigma_and_det(j)
    s1, s3 = s[..., 0], s[..., 2]
    return jnp.sum(smooth_max(d / s3**3, s1**3 / d) + smooth_max(1.0 / s3, s1))


GRAD_KC = jax.jit(jax.grad(kc_smooth))
JAC = jax.jit(jax.jacobian(singular_values_3x3))
GRAD_SUM = jax.jit(jax.grad(lambda x: jnp.sum(singular_values_3x3(x))))


def lapack(j):
    return np.asarray(jnp.linalg.svd(jnp.asarray(j), compute_uv=False))


def exact_sigma3(j):
    """|det| of the float64 matrix in exact rational arithmetic, divided by LAPACK's σ1 σ2."""
    f = [[Fraction(float(x)) for x in row] for row in j]
    det = sum(
        f[0][k] * (f[1][(k + 1) % 3] * f[2][(k + 2) % 3] - f[1][(k + 2) % 3] * f[2][(k + 1) % 3]) for k in range(3)
    )
    s = lapack(j)
    return abs(float(det)) / (s[0] * s[1])


SPECIAL = {  # name: matrix (ties, rotations, reflections, rank-deficient, negative det)
    "identity": np.eye(3),
    "diag211": np.diag([2.0, 1.0, 1.0]),
    "diag221": np.diag([2.0, 2.0, 1.0]),
    "diag_unsorted": np.diag([1.0, 3.0, 2.0]),
    "rotation": rot(1),
    "reflection": rot(2, reflect=True),
    "2*rotation": 2 * rot(3),
    "rot_diag211_rotT": rot(4) @ np.diag([2.0, 1.0, 1.0]) @ rot(4).T,
    "rot_diag221_rot": usv([2.0, 2.0, 1.0], 5),
    "refl_diag211_rot": usv([2.0, 1.0, 1.0], 6, reflect=True),
    "negative_det": usv([3.0, 2.0, 0.5], 7, reflect=True),
    "near_singular": usv([1.0, 0.5, 1e-12], 8),
    "singular": usv([1.0, 0.5, 0.0], 9),
    "rank1": np.outer([1.0, 2.0, -1.0], [0.5, 0.0, 3.0]),
    "zero": np.zeros((3, 3)),
    "huge_entries": 1e100 * usv([3.0, 2.0, 1.0], 10),
    "tiny_entries": 1e-100 * usv([3.0, 2.0, 1.0], 11),
}


def test_random_matches_lapack():
    j = np.random.default_rng(0).normal(size=(500, 3, 3))
    s, ref = np.asarray(singular_values_3x3(jnp.asarray(j))), lapack(j)
    np.testing.assert_allclose(s, ref, rtol=1e-12)
    assert s.dtype == np.float64 and np.all(np.diff(s, axis=-1) <= 0)


@pytest.mark.parametrize("kappa", [1e-3, 1e-6])
def test_ill_conditioned(kappa):
    rng = np.random.default_rng(1)
    for seed in range(20):
        j = usv([1.0, rng.uniform(0.5, 1.0), kappa * rng.uniform(0.5, 1.0)], seed, reflect=bool(seed % 2))
        s, ref = np.asarray(singular_values_3x3(jnp.asarray(j))), lapack(j)
        np.testing.assert_allclose(s[:2], ref[:2], rtol=1e-13)
        np.testing.assert_allclose(s[2], exact_sigma3(j), rtol=1e-10)  # LAPACK itself is off by ~ε/κ


@pytest.mark.parametrize("name", SPECIAL)
def test_special_matches_lapack(name):
    j = SPECIAL[name]
    s, ref = np.asarray(singular_values_3x3(jnp.asarray(j))), lapack(j)
    np.testing.assert_allclose(s, ref, rtol=1e-13, atol=1e-14 * ref[0])
    np.testing.assert_allclose(
        float(signed_det_3x3(jnp.asarray(j))), np.linalg.det(j), rtol=1e-12, atol=1e-15 * ref[0] ** 3
    )


def test_float32():
    j = np.random.default_rng(2).normal(size=(500, 3, 3))
    s = singular_values_3x3(jnp.asarray(j, dtype=jnp.float32))
    assert s.dtype == jnp.float32
    ref = lapack(j)
    assert np.all(np.abs(np.asarray(s) - ref) <= 1e-5 * ref[:, :1])
    g = jax.grad(lambda x: jnp.sum(singular_values_3x3(x)))(jnp.eye(3, dtype=jnp.float32))
    assert g.dtype == jnp.float32 and np.allclose(g, np.eye(3))


FUNCS = {
    "sigma1": lambda j: singular_values_3x3(j)[0],
    "sigma2": lambda j: singular_values_3x3(j)[1],
    "sigma3": lambda j: singular_values_3x3(j)[2],
    "kc_smooth": kc_smooth,
}


FD_POINTS = np.stack([usv([3.0, 2.0, 0.5], 12), usv([1.5, 1.0, 0.7], 13), np.eye(3) + 0.3 * rot(14)])


def test_gradient_matches_fd():
    """σ1, σ2, σ3, K+C smooth: jax.grad vs central differences (h = 1e-6) at well-separated σ."""
    every = lambda j: jnp.stack([f(j) for f in FUNCS.values()])
    g = np.asarray(jax.jit(jax.vmap(jax.jacobian(every)))(jnp.asarray(FD_POINTS)))  # (3, 4, 3, 3)
    h, e = 1e-6, 1e-6 * np.eye(9).reshape(1, 9, 3, 3)
    fv = jax.jit(jax.vmap(jax.vmap(every)))(
        jnp.asarray(np.concatenate([FD_POINTS[:, None] + e, FD_POINTS[:, None] - e], 1))
    )
    fd = np.asarray(fv[:, :9] - fv[:, 9:]) / (2 * h)  # (3, 9, 4)
    np.testing.assert_allclose(g, fd.transpose(0, 2, 1).reshape(3, 4, 3, 3), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", SPECIAL)
def test_gradient_finite_everywhere(name):
    j = jnp.asarray(SPECIAL[name])
    g = JAC(j)
    assert np.all(np.isfinite(g))
    if float(signed_det_3x3(j)) > 0 and name not in ("near_singular", "huge_entries", "tiny_entries"):
        assert np.all(np.isfinite(GRAD_KC(j)))


@pytest.mark.parametrize("j", [np.eye(3), rot(15), 2.0 * np.eye(3) / 2.0])
def test_kc_smooth_stationary_at_rotations(j):
    np.testing.assert_allclose(np.asarray(GRAD_KC(jnp.asarray(j))), 0.0, atol=1e-12)


@pytest.mark.parametrize("q", [np.eye(3), rot(16), rot(17, reflect=True), 2.0 * rot(18)])
def test_grad_sum_sigma_is_polar_factor(q):
    g = GRAD_SUM(jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(g), q / np.linalg.norm(q[0]), atol=1e-12)


def test_tie_derivative_is_cluster_average_and_linear():
    j = jnp.diag(jnp.array([2.0, 1.0, 1.0]))
    jvp = jax.jit(lambda t: jax.jvp(singular_values_3x3, (j,), (jnp.asarray(t),))[1])
    np.testing.assert_allclose(np.asarray(jvp(np.diag([0.0, 1.0, 0.0]))), [0.0, 0.5, 0.5], atol=1e-15)
    t1, t2 = np.random.default_rng(3).normal(size=(2, 3, 3))
    np.testing.assert_allclose(np.asarray(jvp(t1 + 2 * t2)), np.asarray(jvp(t1) + 2 * jvp(t2)), atol=1e-13)
    np.testing.assert_allclose(
        np.asarray(jvp(t1)), [t1[0, 0], (t1[1, 1] + t1[2, 2]) / 2] * 1 + [(t1[1, 1] + t1[2, 2]) / 2], atol=1e-13
    )


def test_jit_vmap_batch_shapes():
    j = jnp.asarray(np.random.default_rng(4).normal(size=(2, 5, 3, 3)))
    s = singular_values_3x3(j)
    assert s.shape == (2, 5, 3)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(jax.vmap(_sv)))(j)), np.asarray(s), rtol=1e-14)
    g = jax.jit(jax.vmap(GRAD_SUM))(j[0])
    np.testing.assert_allclose(np.asarray(g), np.asarray([GRAD_SUM(x) for x in j[0]]), rtol=1e-13)
    _, det = jax.jit(sigma_and_det)(j)
    np.testing.assert_allclose(np.asarray(det), np.linalg.det(np.asarray(j)), rtol=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_power_of_two_scaling_matches_frexp_and_ldexp(dtype):
    """The kernel's exact scaling: the bit-pattern exponent is frexp's (normal numbers), 2^e is ldexp(1, e)."""
    _exponent, _pow2 = _svd3._exponent, _svd3._pow2

    fi = np.finfo(dtype)
    x = np.array([0.75, 1.0, 3.0, 1e-30, 1e30, float(fi.tiny), float(fi.max) / 4, 0.1], dtype=dtype)
    np.testing.assert_array_equal(np.asarray(_exponent(jnp.asarray(x))), np.frexp(x)[1])
    # clipped to ±minexp, so that 2^-e is normal too: subnormals and the top two binades
    edge = np.array([float(fi.tiny) / 8, float(fi.max)], dtype=dtype)
    assert np.asarray(_exponent(jnp.asarray(edge))).tolist() == [fi.minexp, -fi.minexp]
    e = np.arange(fi.minexp, -fi.minexp + 1)
    np.testing.assert_array_equal(np.asarray(_pow2(jnp.asarray(e), dtype)), np.ldexp(np.ones(1, dtype), e))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_unrolled_sweeps_match_the_loop(dtype):
    """``unroll=True`` (the measure's straight-line sweeps) gives the looped kernel's σ and derivative."""
    rng = np.random.default_rng(7)
    special = [m for m in SPECIAL.values() if np.all(np.abs(m) < np.finfo(dtype).max)]  # huge_entries: f64 only
    j = np.concatenate([rng.normal(size=(64, 3, 3)), np.stack(special)]).astype(dtype)
    looped = np.asarray(jax.jit(_sv)(jnp.asarray(j)))
    unrolled = np.asarray(jax.jit(lambda x: _sv(x, True))(jnp.asarray(j)))
    rtol = 1e-13 if dtype == np.float64 else 1e-5
    np.testing.assert_allclose(unrolled, looped, rtol=rtol, atol=rtol * np.abs(looped).max())
    dj = rng.normal(size=j.shape).astype(dtype)
    t_loop = jax.jvp(_sv, (jnp.asarray(j),), (jnp.asarray(dj),))[1]
    t_unr = jax.jvp(lambda x: _sv(x, True), (jnp.asarray(j),), (jnp.asarray(dj),))[1]
    np.testing.assert_allclose(np.asarray(t_unr), np.asarray(t_loop), rtol=rtol, atol=rtol * np.abs(looped).max())


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
# blocks of 8: 37 and 5·13 = 65 (gcd 1) padded at the end; 36 (gcd 4: 4 groups of 9 padded to 10) and 3·14 = 42
# (gcd 2: 2 groups of 21 padded to 24; its vmapped rows of 14: 2 groups of 7 padded to 8) padded inside groups
@pytest.mark.parametrize("shape", [(37,), (5, 13), (36,), (3, 14)])
def test_blocked_kernel_matches_one_piece(monkeypatch, dtype, shape):
    """Block by block (:func:`_svd3.blocked`, here blocks of 8 above 12 matrices) gives the one-piece σ,
    derivative, gradient and vmapped σ, on random matrices and the special ones (ties, rank-deficient,
    reflections)."""
    rng = np.random.default_rng(11)
    special = [m for m in SPECIAL.values() if np.all(np.abs(m) < np.finfo(dtype).max)]
    n = int(np.prod(shape))
    j = np.concatenate([np.stack(special), rng.normal(size=(n - len(special), 3, 3))]).astype(dtype)
    j = jnp.asarray(rng.permutation(j).reshape(shape + (3, 3)))
    dj = jnp.asarray(rng.normal(size=j.shape).astype(dtype))

    def parts(x):
        weighted = jax.grad(lambda m: jnp.sum(_sv(m) * jnp.array([1.0, 2.0, 3.0], m.dtype)))
        rows = x.reshape((shape[0] if len(shape) > 1 else 1, -1, 3, 3))  # vmapped: each row its own batch
        return _sv(x), jax.jvp(_sv, (x,), (dj,))[1], weighted(x), jax.vmap(_sv)(rows).reshape(x.shape[:-1])

    one = [np.asarray(a) for a in jax.jit(lambda x: parts(x))(j)]
    monkeypatch.setattr(_svd3, "BLOCK", 8)
    monkeypatch.setattr(_svd3, "BLOCKED_ABOVE", 12)
    calls = []
    real = _svd3.svd_parts
    monkeypatch.setattr(_svd3, "svd_parts", lambda m, **kw: calls.append(m.shape) or real(m, **kw))
    blocks = [np.asarray(a) for a in jax.jit(lambda x: parts(x))(j)]  # a new function: traced again
    assert calls and all(s == (8, 3, 3) for s in calls), calls  # it did go block by block
    rtol = 1e-14 if dtype == np.float64 else 1e-6
    # In float32 the rank-deficient ones (rank1, singular, zero) get σ2 or σ3 = ‖J v‖ of pure round-off, so
    # their u and the subgradient there depend on how XLA rounds (the unblocked kernel alike): compare σ only.
    full_rank = (one[0][..., 2] > 1e-3 * one[0][..., 0]) | (dtype == np.float64)
    for k, (a, b) in enumerate(zip(blocks, one)):
        assert a.shape == b.shape
        a, b = (a, b) if k in (0, 3) else (a[full_rank], b[full_rank])
        np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * np.abs(b).max())


def test_blocks_only_on_the_cpu(monkeypatch):
    """On another default backend (an accelerator) :func:`_svd3.blocked` evaluates the batch in one piece."""
    monkeypatch.setattr(_svd3, "BLOCK", 8)
    monkeypatch.setattr(_svd3, "BLOCKED_ABOVE", 12)
    seen = []

    def first_columns(m):
        seen.append(m.shape)
        return m[..., 0]

    j = jnp.asarray(np.random.default_rng(3).normal(size=(40, 3, 3)))
    np.testing.assert_array_equal(np.asarray(_svd3.blocked(first_columns, j)), np.asarray(j[..., 0]))
    assert set(seen) == {(8, 3, 3)}, seen
    seen.clear()
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    np.testing.assert_array_equal(np.asarray(_svd3.blocked(first_columns, j)), np.asarray(j[..., 0]))
    assert seen == [(40, 3, 3)], seen
