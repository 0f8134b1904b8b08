"""Clamps and rigid couplings, applied exactly by eliminating degrees of freedom.

A rigid coupling (the paper's "tent" of rigid beams) ties a set of nodes to a reference point
with 6 degrees of freedom (3 translations, 3 rotations)::

    u_node = u_ref + θ_ref × (x_node − x_ref)

Clamped nodes have zero displacement. Both are expressed by one sparse transformation
``u_full = T @ u_reduced``; reduced unknowns are the free node DOFs followed by the reference-
point DOFs. The reduced stiffness is ``Tᵀ K T`` (assembled element by element in
:mod:`ratheal.fe_core.operator`), exact and symmetric positive definite once the model is clamped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = ["RigidCoupling", "ConstrainedSpace"]


@dataclass(frozen=True)
class RigidCoupling:
    """Nodes rigidly tied to a reference point.

    Parameters
    ----------
    name : str
        Name of the reference point (e.g. ``"proximal"``, ``"pin0"``).
    node_ids : ndarray of int
        Tied (slave) nodes.
    reference_point : tuple of float
        Position of the reference point (mm).
    """

    name: str
    node_ids: np.ndarray
    reference_point: tuple[float, float, float]


@dataclass
class ConstrainedSpace:
    """Map between full nodal DOFs and reduced unknowns.

    Parameters
    ----------
    nodes : ndarray, shape (n_nodes, 3)
    clamped_nodes : ndarray of int
        Nodes with all three displacements fixed at zero.
    couplings : list of RigidCoupling
    """

    nodes: np.ndarray
    clamped_nodes: np.ndarray
    couplings: list[RigidCoupling] = field(default_factory=list)

    def __post_init__(self) -> None:
        n_nodes = self.nodes.shape[0]
        role = np.zeros(n_nodes, dtype=np.int64)  # 0 free, -1 clamped, k+1 coupling k
        role[np.asarray(self.clamped_nodes, dtype=np.int64)] = -1
        for k, coupling in enumerate(self.couplings):
            ids = np.asarray(coupling.node_ids, dtype=np.int64)
            if ids.size == 0:
                raise ValueError(f"rigid coupling {coupling.name!r} has no nodes")
            if np.any(role[ids] != 0):
                raise ValueError(f"rigid coupling {coupling.name!r} overlaps another constraint")
            role[ids] = k + 1
        self.node_role = role
        free_nodes = np.nonzero(role == 0)[0]
        self.n_free_node_dofs = 3 * free_nodes.size
        self.n_reference_dofs = 6 * len(self.couplings)
        self.n_reduced = self.n_free_node_dofs + self.n_reference_dofs
        self.n_full = 3 * n_nodes
        # reduced index of each full DOF for free nodes, -1 otherwise
        direct = -np.ones(self.n_full, dtype=np.int64)
        direct[(3 * free_nodes[:, None] + np.arange(3)).ravel()] = np.arange(
            self.n_free_node_dofs
        )
        self.direct_index = direct
        self.reference_index = {
            c.name: self.n_free_node_dofs + 6 * k + np.arange(6)
            for k, c in enumerate(self.couplings)
        }
        self.transform = self._build_transform()

    def _build_transform(self) -> sp.csr_matrix:
        rows, cols, vals = [], [], []
        free = np.nonzero(self.direct_index >= 0)[0]
        rows.append(free)
        cols.append(self.direct_index[free])
        vals.append(np.ones(free.size))
        for k, coupling in enumerate(self.couplings):
            ids = np.asarray(coupling.node_ids, dtype=np.int64)
            d = self.nodes[ids] - np.asarray(coupling.reference_point)[None, :]
            base = self.n_free_node_dofs + 6 * k
            dx, dy, dz = d.T
            one = np.ones(ids.size)
            # u = u_ref + theta x d
            entries = [
                (0, 0, one), (0, 4, dz), (0, 5, -dy),
                (1, 1, one), (1, 5, dx), (1, 3, -dz),
                (2, 2, one), (2, 3, dy), (2, 4, -dx),
            ]
            for comp, ref_dof, value in entries:
                rows.append(3 * ids + comp)
                cols.append(np.full(ids.size, base + ref_dof))
                vals.append(value)
        return sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(self.n_full, self.n_reduced),
        )

    def expand(self, u_reduced: np.ndarray) -> np.ndarray:
        """Full nodal displacements (n_nodes, 3) [or (n_nodes, 3, k)] from reduced unknowns."""
        u = self.transform @ u_reduced
        if u.ndim == 1:
            return u.reshape(-1, 3)
        return u.reshape(-1, 3, u.shape[1])

    def reference_dofs(self, name: str) -> np.ndarray:
        """The six reduced indices (ux, uy, uz, rx, ry, rz) of a reference point."""
        return self.reference_index[name]
