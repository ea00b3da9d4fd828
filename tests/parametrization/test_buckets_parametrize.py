"""Compile once per size bucket in parametrize (issue 33 item 1): the sphere relaxation and the sliding stage
padded against unpadded (the same results to round-off) and across two shapes of one bucket (no new program)."""

import jax
import numpy as np
import pytest
from conftest import lowered_programs
from helpers import split_face

import voldist_jax as vj
from voldist_jax.internal import pipeline as P
from voldist_jax.parametrization import PARAMETRIZE_OPTIMIZE, ParametrizeOptions, parametrize, relax_surface_on_sphere


def _surface(mesh: vj.TetMesh):
    """The boundary surface (vertices, faces in its numbering) and its radial sphere image."""
    bnd = mesh.boundary_vertices
    local = np.full(mesh.n_vertices, -1)
    local[bnd] = np.arange(bnd.size)
    v = mesh.points[bnd]
    return v, local[mesh.boundary_faces], v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("which", ["cube", "split_face"])
def test_relax_padded_equals_unpadded(which):
    m = vj.cube_mesh(3) if which == "cube" else split_face(vj.cube_mesh(3))
    v, f, u = _surface(m)
    a, sa = relax_surface_on_sphere(v, f, u, max_steps=5, linear_solver="scipy", pad_buckets=False)
    b, sb = relax_surface_on_sphere(v, f, u, max_steps=5, linear_solver="scipy", pad_buckets=True)
    assert sa == sb >= 1 and b.shape == a.shape == u.shape
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-10)


def test_relax_of_a_second_surface_of_the_bucket_compiles_nothing():
    jax.clear_caches()  # the first mesh's programs compile here, none are left from an earlier test
    sa, sb = _surface(vj.cube_mesh(3)), _surface(split_face(vj.cube_mesh(3)))
    assert sb[0].shape[0] == sa[0].shape[0] + 1
    relax_surface_on_sphere(*sa, max_steps=3)
    with lowered_programs() as traced:
        _, steps = relax_surface_on_sphere(*sb, max_steps=3)
    assert steps >= 1 and traced == [], f"compiled again for a surface of the same bucket: {traced}"


def test_parametrize_sliding_stage_of_a_second_shape_compiles_nothing(monkeypatch):
    jax.clear_caches()  # the first mesh's programs compile here, none are left from an earlier test
    seen: dict = {}
    sliding = P._sliding_newton

    def counted(*args, **kw):
        with lowered_programs() as traced:
            out = sliding(*args, **kw)
        seen.setdefault("sliding", []).append(list(traced))
        return out

    monkeypatch.setattr(P, "_sliding_newton", counted)
    opt = vj.OptimizeOptions.from_kwargs(PARAMETRIZE_OPTIMIZE, max_steps=3)
    a, b = vj.cube_mesh(3), split_face(vj.cube_mesh(3))
    parametrize(a, ParametrizeOptions(), opt, progress=lambda s: None)
    with lowered_programs() as traced:
        r = parametrize(b, ParametrizeOptions(), opt, progress=lambda s: None)
    assert r.injective and r.stages["sphere_relax"]["steps"] >= 1 and len(seen["sliding"]) == 2
    assert seen["sliding"][1] == [], f"the sliding stage compiled again: {seen['sliding'][1]}"
    relax = {"_cone_value_and_grad", "_cone_max_step"}
    assert not relax & {n.removeprefix("jit(").rstrip(")") for n in traced}, traced
