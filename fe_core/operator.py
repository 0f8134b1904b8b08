"""The reduced stiffness matrix as a linear function of per-element Lamé parameters."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ratheal.fe_core.assembly import (
    element_geometry,
    element_matrices,
    lame_parameters,
    strain_operator,
)
from ratheal.fe_core.constraints import ConstrainedSpace
from ratheal.fe_core.mesh import TetMesh

__all__ = ["ElasticityOperator"]


class ElasticityOperator:
    """Reduced stiffness ``K(E, ν) = Tᵀ (Σ_e λ_e A_e + μ_e B_e) T`` with a fixed pattern.

    Building the operator is the expensive, once-per-mesh step (element integrals, scatter
    maps). :meth:`matrix` then evaluates the stiffness for any per-element moduli with two
    sparse matrix–vector products.

    Parameters
    ----------
    mesh : TetMesh
    space : ConstrainedSpace
        Clamps and rigid couplings.
    extra_dofs : sequence of ndarray, optional
        Groups of reduced DOFs that will receive constant dense blocks (e.g. a fixator
        condensed onto its pin reference points); their pairs are added to the pattern.
    """

    def __init__(
        self,
        mesh: TetMesh,
        space: ConstrainedSpace,
        extra_dofs: list[np.ndarray] | None = None,
    ) -> None:
        self.mesh = mesh
        self.space = space
        self.geometry = element_geometry(mesh)
        a_loc, b_loc = element_matrices(self.geometry)
        self.strain_op = strain_operator(self.geometry)
        self.element_dofs = (3 * mesh.elements[:, :, None] + np.arange(3)).reshape(-1, 30)
        self._build_maps(a_loc, b_loc, extra_dofs or [])

    @property
    def volumes(self) -> np.ndarray:
        """Element volumes (mm³), isoparametric."""
        return self.geometry.volumes

    def _build_maps(self, a_loc: np.ndarray, b_loc: np.ndarray, extra: list[np.ndarray]) -> None:
        space = self.space
        n_red = space.n_reduced
        n_el = a_loc.shape[0]
        dofs = self.element_dofs
        coupled_node = space.node_role > 0
        is_coupled = coupled_node[self.mesh.elements].any(axis=1)
        simple = np.nonzero(~is_coupled)[0]
        coupled = np.nonzero(is_coupled)[0]

        keys, elem, va, vb = [], [], [], []
        # Elements without tied nodes: each DOF maps to one reduced DOF or is clamped.
        red = space.direct_index[dofs[simple]]  # (s, 30)
        p = np.repeat(red, 30, axis=1)
        q = np.tile(red, (1, 30))
        keep = (p >= 0) & (q >= 0)
        keys.append(p[keep] * n_red + q[keep])
        elem.append(np.broadcast_to(simple[:, None], p.shape)[keep])
        va.append(a_loc[simple].reshape(-1, 900)[keep])
        vb.append(b_loc[simple].reshape(-1, 900)[keep])

        if coupled.size:
            t = space.transform.tocsr()
            counts = np.diff(t.indptr)
            width = int(counts.max())
            tidx = np.zeros((space.n_full, width), dtype=np.int64)
            tval = np.zeros((space.n_full, width))
            slot = np.arange(t.indices.size) - np.repeat(t.indptr[:-1], counts)
            row_of = np.repeat(np.arange(space.n_full), counts)
            tidx[row_of, slot] = t.indices
            tval[row_of, slot] = t.data
            ti, tv = tidx[dofs[coupled]], tval[dofs[coupled]]  # (c, 30, w)
            c = coupled.size
            pp = np.broadcast_to(ti[:, :, None, :, None], (c, 30, 30, width, width))
            qq = np.broadcast_to(ti[:, None, :, None, :], (c, 30, 30, width, width))
            coef = tv[:, :, None, :, None] * tv[:, None, :, None, :]
            keep = coef != 0
            ee = np.broadcast_to(coupled[:, None, None, None, None], keep.shape)[keep]
            keys.append(pp[keep] * n_red + qq[keep])
            elem.append(ee)
            va.append((a_loc[coupled][:, :, :, None, None] * coef)[keep])
            vb.append((b_loc[coupled][:, :, :, None, None] * coef)[keep])

        for group in extra:
            g = np.asarray(group, dtype=np.int64)
            keys.append((g[:, None] * n_red + g[None, :]).ravel())
            elem.append(np.full(g.size**2, -1))
            va.append(np.zeros(g.size**2))
            vb.append(np.zeros(g.size**2))

        all_keys = np.concatenate(keys)
        pattern, inverse = np.unique(all_keys, return_inverse=True)
        all_elem = np.concatenate(elem)
        real = all_elem >= 0
        nnz = pattern.size
        self._map_lambda = sp.csr_matrix(
            (np.concatenate(va)[real], (inverse[real], all_elem[real])), shape=(nnz, n_el)
        )
        self._map_mu = sp.csr_matrix(
            (np.concatenate(vb)[real], (inverse[real], all_elem[real])), shape=(nnz, n_el)
        )
        rows = pattern // n_red
        cols = pattern % n_red
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_red))])
        self._pattern_keys = pattern
        self._template = sp.csr_matrix(
            (np.zeros(nnz), cols.astype(np.int32), indptr.astype(np.int32)),
            shape=(n_red, n_red),
        )

    @property
    def nnz(self) -> int:
        """Stored entries of the reduced matrix."""
        return int(self._pattern_keys.size)

    def positions(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Positions in ``matrix().data`` of entries (rows, cols); they must be in the pattern."""
        keys = np.asarray(rows, dtype=np.int64) * self.space.n_reduced + np.asarray(cols)
        pos = np.searchsorted(self._pattern_keys, keys)
        if np.any(self._pattern_keys[np.minimum(pos, self.nnz - 1)] != keys):
            raise ValueError("entry outside the stiffness pattern")
        return pos

    def data(self, youngs: np.ndarray, poisson: np.ndarray) -> np.ndarray:
        """Stiffness-matrix data for per-element E (MPa) and ν: the cheap daily update."""
        lam, mu = lame_parameters(youngs, poisson)
        return self._map_lambda @ lam + self._map_mu @ mu

    def matrix(self, youngs: np.ndarray, poisson: np.ndarray) -> sp.csr_matrix:
        """Reduced stiffness matrix (CSR, fixed pattern) for per-element E and ν."""
        k = self._template.copy()
        k.data = self.data(youngs, poisson)
        return k

    def strains(self, u_full: np.ndarray) -> np.ndarray:
        """Volume-averaged strain tensors per element, (n_el, 3, 3), from nodal (n, 3) u."""
        u_e = u_full.reshape(-1)[self.element_dofs]  # (e, 30)
        voigt = np.einsum("ekd,ed->ek", self.strain_op, u_e)
        xx, yy, zz, yz, xz, xy = voigt.T
        return np.stack(
            [np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)],
            axis=1,
        )
