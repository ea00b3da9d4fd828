"""Random genus-0 trees of limbs (the robustness corpus's shapes)."""

import numpy as np
import pytest

from voldist_jax import VoldistError
from voldist_jax.geometry import SHAPE_FAMILIES, random_limb_shape, surface_topology

pytest.importorskip("skimage", reason="random_limb_shape needs scikit-image (the test extra installs it)")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_random_shape_is_one_outward_genus_0_surface_and_reproducible(seed):
    s = random_limb_shape(seed, resolution=40, max_faces=3000)
    top = surface_topology(s.faces, len(s.vertices))
    assert top.is_sphere and top.n_nonmanifold_vertices == 0 and len(s.faces) <= 3000
    v, f = s.vertices, s.faces
    vol = np.sum(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))) / 6.0
    assert vol > 0  # outward
    lo, hi = SHAPE_FAMILIES["limbs"]["n_limbs"]
    assert lo <= s.n_limbs <= hi and 0.0 <= s.multi_exit <= 1.0 and s.tries >= 1
    again = random_limb_shape(seed, resolution=40, max_faces=3000)
    assert np.array_equal(again.faces, s.faces) and np.allclose(again.vertices, s.vertices)


def test_the_shapes_are_not_star_shaped():
    # rays from the centroid that cross the surface more than once: some for every shape of these seeds
    assert min(random_limb_shape(k, resolution=40, max_faces=3000).multi_exit for k in range(3)) > 0.02


def test_an_unknown_family_is_refused():
    with pytest.raises(VoldistError, match="family must be one of"):
        random_limb_shape(0, family="blobs")
