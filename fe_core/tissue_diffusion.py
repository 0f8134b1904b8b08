"""Diffusion of the bone concentration: ossification that spreads at a physical speed.

``RuleSettings.bone_diffusion_mm2_per_day`` D [assume; the paper's concentrations change only
by each element's own stimuli] lets bone spread into neighbouring healing elements after each
day's update: ∂c/∂t = D ∇²c over the healing region, no flux through its boundary, one
implicit-Euler step a day. The element-wise concentration is discretised by finite volumes:
between two healing tetrahedra that share a face of area A whose centroids are d apart the
flux is D A / d (c_j − c_i) (the two-point flux), so the step matrix is an M-matrix, bone is
conserved and every concentration stays in [0, 1]. Where the bone that arrives and the
cartilage already there exceed the element, bone takes the cartilage's room (endochondral
ossification, as in the daily update).

``RuleSettings.bone_diffusion_gate`` [assume] limits where bone may travel by weighting each
face's flux with a mobility in [0, 1] that is recomputed every day: "everywhere" (1 on every
face, one factorization for the run), "bone_window" (1 across a face whose two elements both
have the day's stimuli in the bone window, else 0) or "hard_tissue" (the smaller of the two
elements' c_bone + c_cart). The weighted matrix is still an M-matrix, so bone stays conserved
and in [0, 1].
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.linalg import splu

from ratheal.fe_core.errors import InputError, RathealError, require_positive

__all__ = ["face_transmissibilities", "BoneDiffusion", "DIFFUSION_GATES"]

#: The values of ``RuleSettings.bone_diffusion_gate``.
DIFFUSION_GATES = ("everywhere", "bone_window", "hard_tissue")

_FACES = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])


def face_transmissibilities(
    nodes_mm: NDArray[np.float64], tets: NDArray[np.int_]
) -> sparse.csr_matrix:
    """A / d for every pair of tetrahedra sharing a face (symmetric, zero diagonal), mm.

    Parameters
    ----------
    nodes_mm : ndarray, shape (n_nodes, 3)
    tets : ndarray of int, shape (n_tets, 4)
        Corner nodes of each tetrahedron.
    """
    n = tets.shape[0]
    faces = np.sort(tets[:, _FACES].reshape(-1, 3), axis=1)
    owner = np.repeat(np.arange(n), 4)
    order = np.lexsort(faces.T[::-1])
    faces, owner = faces[order], owner[order]
    shared = np.flatnonzero(np.all(faces[1:] == faces[:-1], axis=1))
    i, j = owner[shared], owner[shared + 1]
    corners = nodes_mm[faces[shared]]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                         corners[:, 2] - corners[:, 0]), axis=1)
    centroids = nodes_mm[tets].mean(axis=1)
    distance = np.linalg.norm(centroids[i] - centroids[j], axis=1)
    weight = area / distance
    return sparse.csr_matrix((np.concatenate([weight, weight]),
                              (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))


class BoneDiffusion:
    """One implicit step a day of ∂c/∂t = D ∇²c for the healing elements' bone concentration.

    Parameters
    ----------
    nodes_mm : ndarray, shape (n_nodes, 3)
    healing_tets : ndarray of int, shape (n_healing, 4)
        Corner nodes of the healing-region elements.
    volumes_mm3 : ndarray, shape (n_healing,)
        Their volumes.
    diffusion_mm2_per_day : float
        D > 0.
    dt_days : float
    gate : str
        One of :data:`DIFFUSION_GATES` (module docstring).

    Raises
    ------
    InputError
        For D ≤ 0 or an unknown gate.
    """

    def __init__(self, nodes_mm: NDArray[np.float64], healing_tets: NDArray[np.int_],
                 volumes_mm3: NDArray[np.float64], diffusion_mm2_per_day: float,
                 dt_days: float = 1.0, gate: str = "everywhere") -> None:
        diffusion_mm2_per_day = require_positive("bone diffusion (mm²/day)", diffusion_mm2_per_day)
        if gate not in DIFFUSION_GATES:
            raise InputError(f"unknown bone_diffusion_gate {gate!r}; choose "
                             + ", ".join(DIFFUSION_GATES))
        self.gate = gate
        self._weights = face_transmissibilities(nodes_mm, healing_tets).tocoo()
        self._volumes = np.asarray(volumes_mm3, dtype=float)
        self._scale = dt_days * diffusion_mm2_per_day
        self._lu = self._factor(np.ones(self._weights.nnz)) if gate == "everywhere" else None

    def _factor(self, mobility: NDArray[np.float64]) -> Any:
        """LU factors of V + Δt D L with the face weights multiplied by ``mobility``."""
        w = self._weights
        n = self._volumes.size
        weights = sparse.csr_matrix((w.data * mobility, (w.row, w.col)), shape=(n, n))
        laplacian = sparse.diags(np.asarray(weights.sum(axis=1)).ravel()) - weights
        return splu((sparse.diags(self._volumes) + self._scale * laplacian).tocsc())

    def step(self, c_bone: NDArray[np.float64], c_cart: NDArray[np.float64],
             bone_window: NDArray[np.bool_] | None = None
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Spread the bone by one step; cartilage gives up room where bone arrives.

        ``bone_window`` (per element, the day's bone-window mask) is required by the
        "bone_window" gate and ignored by the others.
        """
        lu = self._lu
        if self.gate == "bone_window":
            if bone_window is None:
                raise RathealError("the bone_window gate needs the day's bone-window mask")
            open_ = np.asarray(bone_window, dtype=float)
            lu = self._factor(open_[self._weights.row] * open_[self._weights.col])
        elif self.gate == "hard_tissue":
            hard = np.clip(np.asarray(c_bone) + np.asarray(c_cart), 0.0, 1.0)
            lu = self._factor(np.minimum(hard[self._weights.row], hard[self._weights.col]))
        spread = np.clip(lu.solve(self._volumes * c_bone), 0.0, 1.0)
        return spread, np.minimum(c_cart, 1.0 - spread)
