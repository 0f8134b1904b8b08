"""Isoparametric 10-node tetrahedron elasticity, assembled once into moduli-linear maps.

The stiffness of an isotropic element is linear in its Lamé parameters:
``K_e = λ_e · A_e + μ_e · B_e`` with geometry-only matrices ``A_e`` (div–div) and ``B_e``
(symmetric gradient). :class:`ElasticityOperator` computes them once per mesh and scatters them,
through the constraint transformation of :mod:`ratheal.fe_core.constraints`, into two sparse
maps ``M_λ``, ``M_μ`` such that the reduced stiffness matrix data is
``K.data = M_λ @ λ + M_μ @ μ + K_const.data``. A new set of per-element moduli (every day of the
healing loop) therefore costs two sparse matrix–vector products, not a re-assembly, and the
sparsity pattern never changes.

Shape functions and quadrature points are those of scikit-fem's reference tetrahedron
(``skfem.quadrature``); the kernels are vectorised numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ratheal.fe_core.mesh import TetMesh

__all__ = [
    "quadrature",
    "shape_gradients_reference",
    "ElementGeometry",
    "element_geometry",
    "element_matrices",
    "lame_parameters",
    "strain_operator",
    "sparse_from_local",
]


def quadrature(order: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Points (n_qp, 3) and weights (n_qp,) on the reference tetrahedron (volume 1/6).

    Order 5 is a 14-point rule with positive weights (from scikit-fem).
    """
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTet

    points, weights = get_quadrature(RefTet, order)
    return points.T.copy(), weights.copy()


def shape_gradients_reference(points: np.ndarray) -> np.ndarray:
    """Gradients of the 10 quadratic shape functions at reference points.

    Returns an array (n_points, 10, 3). Node order: vertices, then the mid-nodes of edges
    (0,1), (1,2), (0,2), (0,3), (1,3), (2,3) (see :data:`ratheal.fe_core.mesh.TET_EDGES`).
    """
    x, y, z = points.T
    lam = np.stack([1 - x - y - z, x, y, z], axis=1)  # barycentric (n, 4)
    dlam = np.array([[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)  # (4, 3)
    n = points.shape[0]
    grads = np.empty((n, 10, 3))
    for i in range(4):
        grads[:, i] = (4 * lam[:, i] - 1)[:, None] * dlam[i]
    pairs = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]
    for m, (i, j) in enumerate(pairs):
        grads[:, 4 + m] = 4 * (lam[:, i, None] * dlam[j] + lam[:, j, None] * dlam[i])
    return grads


@dataclass
class ElementGeometry:
    """Physical shape-function gradients and integration weights of every element.

    Attributes
    ----------
    gradients : ndarray, shape (n_el, n_qp, 10, 3)
    weights : ndarray, shape (n_el, n_qp)
        Quadrature weight × |det J| (their sum is the element volume).
    """

    gradients: np.ndarray
    weights: np.ndarray

    @property
    def volumes(self) -> np.ndarray:
        """Element volumes (mm³)."""
        return self.weights.sum(axis=1)


def element_geometry(mesh: TetMesh, order: int = 5) -> ElementGeometry:
    """Jacobians of the isoparametric map, physical gradients and weights for all elements."""
    points, weights = quadrature(order)
    ref = shape_gradients_reference(points)  # (q, 10, 3)
    xe = mesh.nodes[mesh.elements]  # (e, 10, 3)
    jac = np.einsum("eai,qaj->eqij", xe, ref)  # dx_i/dxi_j
    det = np.linalg.det(jac)
    if np.any(det <= 0):
        raise ValueError("mesh has an inverted element (non-positive Jacobian)")
    inv = np.linalg.inv(jac)  # dxi_j/dx_i  -> inv[e,q,j,i]
    grads = np.einsum("qaj,eqji->eqai", ref, inv)
    return ElementGeometry(grads, det * weights[None, :])


def element_matrices(geom: ElementGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Geometry-only element matrices ``A`` (div–div) and ``B`` (2·ε:ε), each (n_el, 30, 30).

    Local DOF order is node-major: (node 0: x, y, z), (node 1: x, y, z), ...
    For Lamé parameters λ, μ the element stiffness is ``λ·A + μ·B``.
    """
    g, w = geom.gradients, geom.weights
    n_el, n_qp = w.shape
    # A = Gᵀ W G as one batched matrix product over elements, G[e] of shape (n_qp, 30).
    weighted = (g * w[:, :, None, None]).reshape(n_el, n_qp, 30)
    a_mat = np.matmul(weighted.transpose(0, 2, 1), g.reshape(n_el, n_qp, 30))
    a_mat = a_mat.reshape(n_el, 10, 3, 10, 3)
    # B[a i, b j] = δ_ij Σ_k A[a k, b k] + A[a j, b i]
    dot = np.einsum("eakbk->eab", a_mat)
    b_mat = a_mat.transpose(0, 1, 4, 3, 2) + dot[:, :, None, :, None] * np.eye(3)[None, None, :,
                                                                                  None, :]
    return a_mat.reshape(n_el, 30, 30), b_mat.reshape(n_el, 30, 30)


def lame_parameters(youngs: np.ndarray, poisson: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lamé λ and μ (MPa) from Young's modulus (MPa) and Poisson's ratio."""
    youngs = np.asarray(youngs, dtype=float)
    poisson = np.asarray(poisson, dtype=float)
    lam = youngs * poisson / ((1 + poisson) * (1 - 2 * poisson))
    mu = youngs / (2 * (1 + poisson))
    return lam, mu


def strain_operator(geom: ElementGeometry) -> np.ndarray:
    """Volume-averaged strain operator per element, (n_el, 6, 30), Voigt order
    (xx, yy, zz, yz, xz, xy) with tensor (not engineering) shear components."""
    g, w = geom.gradients, geom.weights
    vol = w.sum(axis=1)
    gbar = np.einsum("eq,eqai->eai", w, g) / vol[:, None, None]  # (e, 10, 3)
    n_el = g.shape[0]
    op = np.zeros((n_el, 6, 10, 3))
    for row, (i, j) in enumerate([(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]):
        op[:, row, :, i] += 0.5 * gbar[:, :, j]
        op[:, row, :, j] += 0.5 * gbar[:, :, i]
    return op.reshape(n_el, 6, 30)


def sparse_from_local(
    local_dofs: np.ndarray, values: np.ndarray, n_dofs: int
) -> sp.csr_matrix:
    """Plain assembly of element matrices ``values`` (n_el, k, k) on ``local_dofs`` (n_el, k)."""
    rows = np.repeat(local_dofs, local_dofs.shape[1], axis=1).ravel()
    cols = np.tile(local_dofs, (1, local_dofs.shape[1])).ravel()
    return sp.csr_matrix((values.ravel(), (rows, cols)), shape=(n_dofs, n_dofs))
