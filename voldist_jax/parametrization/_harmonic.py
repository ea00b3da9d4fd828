"""Harmonic extension of a boundary map into the volume (Dirichlet problem for the Laplace equation).

Given boundary positions, interior positions solve ``L_II y_I = −L_IB y_B`` for a tet-mesh Laplacian ``L``:

* ``"cotan"`` — the linear FEM (cotangent) Laplacian of the rest tets, ``w_ij = (1/6) Σ l_kl cot θ_kl``
  over the tets around edge ij (libigl ``cotmatrix``); a discretization of the continuous harmonic map, but
  with negative weights on obtuse dihedral angles (no discrete maximum principle).
* ``"uniform"`` — the graph Laplacian (all edge weights 1): Tutte's barycentric condition in 3-D; every
  interior vertex at the mean of its neighbours, so the image stays inside the convex hull of the boundary.

Neither is guaranteed injective in 3-D (unlike Tutte's theorem in 2-D); the count of inverted tets is what
to compare (see ``benchmarks/bench_sphere_map.py``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._errors import MapError
from ..core import TetMesh

#: The choices of :func:`tet_laplacian`'s ``kind`` (and of ``ParametrizeOptions.laplacian``).
LAPLACIANS = ("cotan", "uniform")


def tet_laplacian(mesh: TetMesh, kind: str = "cotan") -> sp.csr_matrix:
    """The ``(n, n)`` Laplacian of the tet mesh (negative semi-definite, rows sum to 0).

    **Arguments:** `mesh`, the :class:`~voldist_jax.TetMesh` (`n` vertices); `kind`, one of
    :data:`LAPLACIANS`.

    **Returns:** a `scipy.sparse.csr_matrix`, shape `(n, n)`, float64. **Raises:**
    :class:`~voldist_jax.MapError` for another `kind`. On one tet the uniform one is 1 off the diagonal:

    >>> import numpy as np
    >>> from voldist_jax.core import TetMesh
    >>> m = TetMesh(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 1, 2, 3]]))
    >>> tet_laplacian(m, "uniform").toarray()[0].tolist()
    [-3.0, 1.0, 1.0, 1.0]
    """
    if kind == "cotan":
        import igl

        return sp.csr_matrix(igl.cotmatrix(mesh.points, mesh.tets))
    if kind == "uniform":
        e = mesh.tets[:, [0, 1, 0, 2, 0, 3, 1, 2, 1, 3, 2, 3]].reshape(-1, 2)
        n = mesh.n_vertices
        A = sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
        A.data[:] = 1.0
        return sp.csr_matrix(A - sp.diags(np.asarray(A.sum(1)).ravel()))
    raise MapError(f"tet_laplacian: kind must be one of {LAPLACIANS}, got {kind!r}")


def harmonic_extension(mesh: TetMesh, boundary_positions, laplacian: str = "uniform") -> np.ndarray:
    """Interior positions harmonic w.r.t. ``laplacian`` with ``boundary_positions`` as Dirichlet data.

    ``boundary_positions`` is either ``(n_vertices, 3)`` (only the rows of ``mesh.boundary_vertices`` are
    read) or ``(len(mesh.boundary_vertices), 3)`` in that order. Returns the full ``(n_vertices, 3)`` map.
    One sparse LU factorization (SciPy ``splu``) solves all three coordinates.

    **Arguments:**

    - `mesh`: the :class:`~voldist_jax.TetMesh` (`n` vertices, `b` on the boundary).
    - `boundary_positions`: shape `(n, 3)` or `(b, 3)`, float, finite.
    - `laplacian`: one of :data:`LAPLACIANS`.

    **Returns:** the map, shape `(n, 3)`, float64, equal to the data on the boundary. **Raises:**
    :class:`~voldist_jax.MapError` for a wrong shape or non-finite data.
    """
    bnd = mesh.boundary_vertices
    yb = np.asarray(boundary_positions, dtype=np.float64)
    if yb.shape == (mesh.n_vertices, 3):
        yb = yb[bnd]
    if yb.shape != (bnd.size, 3):
        raise MapError(
            f"harmonic_extension: boundary positions have shape {yb.shape}; {mesh.name} has "
            f"{mesh.n_vertices} vertices, {bnd.size} on the boundary"
        )
    if not np.isfinite(yb).all():
        raise MapError(f"harmonic_extension: {int((~np.isfinite(yb).all(1)).sum())} boundary positions are NaN/inf")
    y = np.zeros((mesh.n_vertices, 3))
    y[bnd] = yb
    free = np.flatnonzero(~mesh.is_boundary_vertex)
    if free.size == 0:
        return y
    L = tet_laplacian(mesh, laplacian)
    Lii = sp.csc_matrix(L[free][:, free])
    rhs = -(L[free][:, bnd] @ yb)
    y[free] = spla.splu(Lii).solve(rhs)
    return y


__all__ = ["LAPLACIANS", "harmonic_extension", "tet_laplacian"]
