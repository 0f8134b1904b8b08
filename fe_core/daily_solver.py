"""Solving the three systems of every healing day with a reused factorization.

Each day needs the physiological system with the fixator, ``(K + P F Pᵀ) u = f``, and the two
bending systems without it, ``K v = e_x``, ``K w = e_y``. ``K`` changes a little every day
(tissue moduli), the fixator block ``F`` (24 × 24, on the pin reference points) never does.

:class:`DailySolver` keeps a Cholesky factorization of ``K`` from an earlier day and uses it as a
preconditioner for conjugate gradients on all three systems at once; for the fixator system the
preconditioner is made exact for the factorized day: with PARDISO by keeping the 24 pin DOFs
in a dense Schur complement to which the fixator block is added, otherwise by a
Sherman–Morrison–Woodbury correction.
Starting from yesterday's solutions (or their linear extrapolation), a few iterations suffice;
the factorization is renewed when the iteration count grows past a threshold, so the cost
adapts to how fast the tissues change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ratheal.fe_core.errors import RathealError
from ratheal.fe_core.fixator import FixatorBlock
from ratheal.fe_core.settings import NumericsSettings
from ratheal.fe_core.solver import LinearSolver

__all__ = ["DailySolver", "SolveStats"]


@dataclass
class SolveStats:
    """Counters for the profile of a simulation."""

    factorizations: int = 0
    iterations: list[int] = field(default_factory=list)
    applications: list[int] = field(default_factory=list)
    factorization_days: list[int] = field(default_factory=list)


class DailySolver:
    """Preconditioned CG for ``[K + PFPᵀ, K, K] X = B`` with a reused factor of ``K``.

    Parameters
    ----------
    solver : LinearSolver
        Direct solver used for the factorizations.
    fixator : FixatorBlock
        Constant fixator contribution (acts on column 0 only).
    settings : NumericsSettings
    """

    def __init__(self, solver: LinearSolver, fixator: FixatorBlock,
                 settings: NumericsSettings | None = None) -> None:
        self.solver = solver
        self.fixator = fixator
        self.settings = settings or NumericsSettings()
        self.stats = SolveStats()
        self._woodbury: tuple[np.ndarray, np.ndarray] | None = None
        self._history: list[np.ndarray] = []
        self._needs_factorization = True
        self._applications = 0
        values, vectors = np.linalg.eigh(fixator.stiffness)
        keep = values > 1e-10 * values.max()
        self._fixator_modes = (values[keep], vectors[:, keep])
        # With a Schur-capable solver (PARDISO) the pin reference DOFs are kept out of the
        # factorization: the fixator block then adds to their dense 24 x 24 Schur complement
        # and the fixator system costs no more than the bending systems (no Woodbury solves).
        self._schur = bool(getattr(solver, "supports_schur", False))
        if self._schur:
            solver.set_schur_dofs(fixator.dofs)

    def _factorize(self, matrix: sp.csr_matrix, day: int) -> None:
        self.solver.factorize(matrix)
        self.stats.factorizations += 1
        self.stats.factorization_days.append(day)
        self._needs_factorization = False
        if self._schur:
            return
        # The fixator block F (24 x 24, on the pin reference points) has rank 18 (its null
        # space is the frame's rigid-body motion): F = V Λ Vᵀ with U = P V,
        # (K + U Λ Uᵀ)⁻¹ = K⁻¹ − Z (Λ⁻¹ + Uᵀ Z)⁻¹ Zᵀ, Z = K⁻¹ U.
        dofs = self.fixator.dofs
        values, vectors = self._fixator_modes
        u = np.zeros((matrix.shape[0], values.size))
        u[dofs] = vectors
        z = self.solver.solve(u).reshape(matrix.shape[0], values.size)
        small = np.linalg.inv(np.diag(1.0 / values) + vectors.T @ z[dofs])
        self._woodbury = (z, small @ vectors.T)

    def _precondition(self, residual: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Exact inverse of the factorized day's matrices for the active columns."""
        if self._schur:
            fixator = self.fixator.stiffness

            def reduced(rhs: np.ndarray, schur: np.ndarray) -> np.ndarray:
                out = np.empty_like(rhs)
                if active[0]:
                    out[:, 0] = np.linalg.solve(schur + fixator, rhs[:, 0])
                if rhs.shape[1] > int(active[0]):
                    out[:, int(active[0]):] = np.linalg.solve(schur, rhs[:, int(active[0]):])
                return out

            return self.solver.solve_split(residual, reduced).reshape(residual.shape)
        out = self.solver.solve(residual).reshape(residual.shape)
        if active[0]:  # the fixator system is always column 0
            z, small = self._woodbury
            out[:, 0] -= z @ (small @ out[self.fixator.dofs, 0])
        return out

    def _apply(self, matrix: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
        return self._apply_columns(matrix, x, np.arange(x.shape[1]))

    def _apply_columns(self, matrix: sp.csr_matrix, x: np.ndarray, cols: np.ndarray):
        y = matrix @ x
        if cols[0] == 0:
            y[:, 0] += self.fixator.apply(x[:, 0])
        return y

    def _start(self, matrix: sp.csr_matrix, rhs: np.ndarray) -> np.ndarray:
        candidates = []
        if self._history:
            candidates.append(self._history[-1])
        if len(self._history) >= 2:
            candidates.append(2 * self._history[-1] - self._history[-2])
        if not candidates:
            return np.zeros_like(rhs)
        norms = [np.linalg.norm(rhs - self._apply(matrix, c), axis=0).sum() for c in candidates]
        return candidates[int(np.argmin(norms))].copy()

    def _tolerances(self, n_columns: int) -> np.ndarray:
        tol = np.full(n_columns, self.settings.rtol_bending)
        tol[0] = self.settings.rtol_load
        return tol

    def solve(self, matrix: sp.csr_matrix, rhs: np.ndarray, day: int) -> np.ndarray:
        """Solutions (n, 3) of the day's three systems; ``rhs`` is (n, 3), column 0 with the
        fixator."""
        if self._needs_factorization:
            self._factorize(matrix, day)
            self._applications = 0
            x = np.zeros_like(rhs)  # the fresh factor solves exactly in one step
        else:
            x = self._start(matrix, rhs)
        x, iterations, applications, converged = self._cg(matrix, rhs, x)
        if not converged:
            self._factorize(matrix, day)
            self._applications = 0
            x, more, applications, converged = self._cg(matrix, rhs, x)
            iterations += more
            if not converged:
                raise RathealError(f"day {day}: the linear solve did not converge")
        self._applications += applications
        self.stats.iterations.append(iterations)
        self.stats.applications.append(applications)
        if self._applications >= self.settings.refactor_after_applications:
            self._needs_factorization = True
        self._history = (self._history + [x.copy()])[-2:]
        return x

    def _cg(self, matrix: sp.csr_matrix, rhs: np.ndarray, x: np.ndarray):
        """Conjugate gradients, one independent recursion per column; converged columns drop
        out of the (multi-right-hand-side) preconditioner solves."""
        tol = self._tolerances(rhs.shape[1]) * np.maximum(np.linalg.norm(rhs, axis=0), 1e-300)
        r = rhs - self._apply(matrix, x) if np.any(x) else rhs.copy()
        active = np.linalg.norm(r, axis=0) > tol
        applications = 0
        if not active.any():
            return x, 0, 0, True
        z = np.zeros_like(r)
        z[:, active] = self._precondition(r[:, active], active)
        applications += int(active.sum())
        p = z.copy()
        rz = np.einsum("ij,ij->j", r, z)
        for iteration in range(1, self.settings.max_iterations + 1):
            cols = np.nonzero(active)[0]
            q = self._apply_columns(matrix, p[:, cols], cols)
            pq = np.einsum("ij,ij->j", p[:, cols], q)
            alpha = rz[cols] / pq
            x[:, cols] += alpha * p[:, cols]
            r[:, cols] -= alpha * q
            active[cols] = np.linalg.norm(r[:, cols], axis=0) > tol[cols]
            if not active.any():
                return x, iteration, applications, True
            cols = np.nonzero(active)[0]
            z_cols = self._precondition(r[:, cols], active)
            applications += cols.size
            rz_new = np.einsum("ij,ij->j", r[:, cols], z_cols)
            beta = rz_new / rz[cols]
            p[:, cols] = z_cols + beta * p[:, cols]
            rz[cols] = rz_new
        return x, self.settings.max_iterations, applications, False
