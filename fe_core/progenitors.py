"""Progenitor-cell diffusion: a length scale of the healing that is a physical property.

``RuleSettings.progenitor_diffusion_mm2_per_day`` D [assume; not in the paper, whose rates act
on each element's own strain at once] adds a scalar field m ∈ [0, 1], the relative density of
the cells that can form cartilage or bone, to the healing region. The cells arrive from the
cortex — the periosteum, the marrow and the fragment ends — as in the mechanobiological models
with cell migration (Lacroix & Prendergast 2002, J Biomech 35:1163, where mesenchymal cells
migrate into the callus from the periosteum, the marrow and the surrounding tissue). m solves
the diffusion equation ∂m/∂t = D ∇²m in the healing region with m = 1 on the nodes it shares
with the cortex and no flux elsewhere, starting from m = 0 (day 0), by linear tetrahedra on the
corner nodes of the mesh and one implicit-Euler step a day (lumped mass). The formation rates
of bone and cartilage are multiplied by each element's mean m; resorption is not.

Unlike a threshold acting on each element, the diffusion has a physical length √(D t) that a
finer mesh resolves better instead of differently (docs/FE_CORE.md §10).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.linalg import splu

from ratheal.fe_core.errors import InputError, require_positive

__all__ = ["linear_tet_diffusion_matrices", "ProgenitorField"]


def linear_tet_diffusion_matrices(
    nodes_mm: NDArray[np.float64], tets: NDArray[np.int_]
) -> tuple[sparse.csr_matrix, NDArray[np.float64]]:
    """Laplacian stiffness and lumped mass of linear tetrahedra.

    Parameters
    ----------
    nodes_mm : ndarray, shape (n_nodes, 3)
        Node coordinates.
    tets : ndarray of int, shape (n_tets, 4)
        Corner nodes of each tetrahedron (any orientation).

    Returns
    -------
    stiffness : scipy.sparse.csr_matrix, shape (n_nodes, n_nodes)
        ``K_ij = Σ_e V_e ∇φ_i · ∇φ_j`` (mm).
    lumped_mass : ndarray, shape (n_nodes,)
        ``Σ_e V_e / 4`` over the tetrahedra at each node (mm³); 0 at nodes of no tetrahedron.
    """
    corners = nodes_mm[tets]                                   # (e, 4, 3)
    edges = corners[:, 1:] - corners[:, :1]                    # (e, 3, 3), rows x_k − x_0
    volumes = np.abs(np.linalg.det(edges)) / 6.0
    if np.any(volumes <= 0):
        raise InputError("degenerate tetrahedron in the diffusion mesh")
    inverse = np.linalg.inv(edges)                             # columns: ∇λ_1..∇λ_3
    grads = np.empty((tets.shape[0], 4, 3))
    grads[:, 1:] = np.transpose(inverse, (0, 2, 1))
    grads[:, 0] = -grads[:, 1:].sum(axis=1)
    local = volumes[:, None, None] * np.einsum("eik,ejk->eij", grads, grads)
    rows = np.repeat(tets, 4, axis=1).ravel()
    cols = np.tile(tets, (1, 4)).ravel()
    n = nodes_mm.shape[0]
    stiffness = sparse.csr_matrix((local.ravel(), (rows, cols)), shape=(n, n))
    lumped_mass = np.bincount(tets.ravel(), weights=np.repeat(volumes / 4.0, 4), minlength=n)
    return stiffness, lumped_mass


class ProgenitorField:
    """Relative progenitor-cell density m on the healing region, one implicit step a day.

    Parameters
    ----------
    nodes_mm : ndarray, shape (n_nodes, 3)
        All mesh nodes.
    healing_tets : ndarray of int, shape (n_healing, 4)
        Corner nodes of the healing-region elements.
    source_nodes : ndarray of int
        Nodes held at m = 1 (those the healing region shares with the cortex).
    diffusion_mm2_per_day : float
        D > 0.
    dt_days : float
        Step length (the paper's iteration is one day).
    """

    def __init__(self, nodes_mm: NDArray[np.float64], healing_tets: NDArray[np.int_],
                 source_nodes: NDArray[np.int_], diffusion_mm2_per_day: float,
                 dt_days: float = 1.0) -> None:
        diffusion_mm2_per_day = require_positive("progenitor diffusion (mm²/day)",
                                                 diffusion_mm2_per_day)
        used = np.unique(healing_tets)
        local = np.full(nodes_mm.shape[0], -1)
        local[used] = np.arange(used.size)
        self.tets = local[healing_tets]
        stiffness, mass = linear_tet_diffusion_matrices(nodes_mm[used], self.tets)
        is_source = np.zeros(used.size, dtype=bool)
        sources = local[np.asarray(source_nodes)]
        is_source[sources[sources >= 0]] = True
        if not is_source.any():
            raise InputError("the progenitor field needs at least one source node")
        self.is_source = is_source
        free = ~is_source
        system = (sparse.diags(mass) + dt_days * diffusion_mm2_per_day * stiffness).tocsc()
        self._free = free
        self._mass_free = mass[free]
        self._coupling = system[free][:, is_source] @ np.ones(is_source.sum())
        self._lu = splu(system[free][:, free].tocsc())
        self.values = np.where(is_source, 1.0, 0.0)

    def step(self) -> None:
        """Advance m by one step: (M + Δt D K) m⁺ = M m on the free nodes, m = 1 at sources."""
        rhs = self._mass_free * self.values[self._free] - self._coupling
        self.values[self._free] = np.clip(self._lu.solve(rhs), 0.0, 1.0)

    def element_values(self) -> NDArray[np.float64]:
        """Mean m of each healing element's four corners, shape (n_healing,)."""
        return self.values[self.tets].mean(axis=1)
