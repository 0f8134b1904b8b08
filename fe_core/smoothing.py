"""Neighbourhood averaging of the tissue stimuli: the rules' length scale.

``RuleSettings.stimulus_radius_mm`` [assume] gives the element-wise rules of the paper a length
scale: each healing-region element sees the volume-weighted mean of εv and εd over the
healing-region elements whose centroids lie within the radius of its own. Without it the
outcome depends on the element size, because a finer mesh resolves higher strain peaks at the
cortex corners and the fracture line (docs/FE_CORE.md §10).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.spatial import cKDTree

from ratheal.fe_core.errors import InputError

__all__ = ["neighbourhood_average_matrix"]


def neighbourhood_average_matrix(
    centroids_mm: NDArray[np.float64], volumes_mm3: NDArray[np.float64], radius_mm: float,
    groups: NDArray[np.int_] | None = None,
) -> sparse.csr_matrix | None:
    """Row-normalised volume weights of the elements within ``radius_mm`` of each element.

    Parameters
    ----------
    centroids_mm : ndarray, shape (n, 3)
        Element centroids.
    volumes_mm3 : ndarray, shape (n,)
        Element volumes (the weights).
    radius_mm : float
        Averaging radius; 0 gives ``None`` (no averaging).
    groups : ndarray of int, shape (n,), optional
        If given, an element averages only over the elements of its own group (e.g. its
        healing-region part: periosteal, gap, endosteal).

    Returns
    -------
    scipy.sparse.csr_matrix of shape (n, n), or None
        ``W`` with ``(W @ s)[i]`` = Σ_j V_j s_j / Σ_j V_j over |x_j − x_i| ≤ R (j = i included).

    Raises
    ------
    InputError
        For a negative or non-finite radius.
    """
    if not np.isfinite(radius_mm) or radius_mm < 0:
        raise InputError(f"stimulus radius must be a finite number >= 0 mm, got {radius_mm!r}")
    if radius_mm == 0:
        return None
    n = centroids_mm.shape[0]
    pairs = cKDTree(centroids_mm).query_pairs(radius_mm, output_type="ndarray")
    if groups is not None:
        groups = np.asarray(groups)
        if groups.shape != (n,):
            raise InputError(f"groups must have shape ({n},), got {groups.shape}")
        pairs = pairs[groups[pairs[:, 0]] == groups[pairs[:, 1]]]
    rows = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    weights = sparse.csr_matrix((volumes_mm3[cols], (rows, cols)), shape=(n, n))
    return sparse.diags(1.0 / np.asarray(weights.sum(axis=1)).ravel()) @ weights
