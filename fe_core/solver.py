"""Pluggable sparse linear solvers for the symmetric positive definite stiffness systems.

- ``"pardiso"``: Intel MKL PARDISO (via pypardiso) as a Cholesky solver (mtype 2, upper
  triangle). The symbolic analysis is done once per sparsity pattern and reused for every
  numeric re-factorization. The default where available (x86-64).
- ``"superlu"``: SciPy's SuperLU, always available, slow for large 3D meshes.

Every solver has ``factorize(K)`` and ``solve(b)`` (b may hold several right-hand sides).
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from ratheal.fe_core.errors import InputError, RathealError

__all__ = ["LinearSolver", "PardisoCholesky", "SuperLUSolver", "make_solver", "available_solvers"]


class LinearSolver:
    """Interface: factorize a matrix once, solve for any number of right-hand sides."""

    name = "base"

    def factorize(self, matrix: sp.csr_matrix) -> None:  # pragma: no cover - interface
        """Factorize ``matrix`` (CSR, full symmetric pattern)."""
        raise NotImplementedError

    def solve(self, rhs: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        """Solve with the last factorization; ``rhs`` of shape (n,) or (n, k)."""
        raise NotImplementedError


@functools.cache
def _pardiso_template():
    from pypardiso import PyPardisoSolver

    return PyPardisoSolver(mtype=2)


def _new_pardiso():
    """A fresh PARDISO handle. pypardiso searches the file system for the MKL library in
    every constructor (about a second); the library is located once and shared."""
    from pypardiso import PyPardisoSolver

    template = _pardiso_template()
    solver = object.__new__(PyPardisoSolver)
    solver.__dict__.update(template.__dict__)
    solver.pt = np.zeros_like(template.pt)
    solver.iparm = np.zeros_like(template.iparm)
    solver.perm = np.zeros_like(template.perm)
    return solver


class PardisoCholesky(LinearSolver):
    """MKL PARDISO, real symmetric positive definite (Cholesky), analysis reused."""

    name = "pardiso"

    #: Supports a Schur complement on a few chosen DOFs (see :meth:`set_schur_dofs`).
    supports_schur = True

    def __init__(self) -> None:
        self._solver = _new_pardiso()
        self._schur_dofs: np.ndarray | None = None
        self.schur: np.ndarray | None = None
        # iparm (1-based, MKL PARDISO reference): 1 = use these values, not defaults;
        # 2 = nested-dissection (METIS) ordering; 8 = no iterative refinement in the solve
        # phase (the defaults spend two extra substitutions per solve; callers that need more
        # accuracy iterate themselves); 24 = two-level parallel factorization.
        for index, value in ((1, 1), (2, 2), (8, 0), (10, 13), (24, 1)):
            self._solver.set_iparm(index, value)
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self._upper: sp.csr_matrix | None = None
        self._mask: np.ndarray | None = None
        self._one_based: tuple[np.ndarray, np.ndarray] | None = None

    def _prepare(self, matrix: sp.csr_matrix) -> None:
        key = (matrix.indptr, matrix.indices)
        if self._pattern is not None and (
            np.array_equal(key[0], self._pattern[0]) and np.array_equal(key[1], self._pattern[1])
        ):
            return
        rows = np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))
        self._mask = matrix.indices >= rows
        counts = np.bincount(rows[self._mask], minlength=matrix.shape[0])
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        upper = sp.csr_matrix(
            (matrix.data[self._mask], matrix.indices[self._mask].astype(np.int32), indptr),
            shape=matrix.shape,
        )
        upper.has_sorted_indices = True
        self._upper = upper
        self._one_based = None
        self._pattern = (matrix.indptr.copy(), matrix.indices.copy())
        self._solver._check_A(upper)
        self._call(11, np.zeros((matrix.shape[0], 1), order="F"))

    def set_schur_dofs(self, dofs: np.ndarray) -> None:
        """Keep the DOFs ``dofs`` out of the factorization: every :meth:`factorize` then also
        returns their Schur complement ``S = K_ss − K_si K_ii⁻¹ K_is`` (dense, in
        :attr:`schur`), and :meth:`solve_split` solves with any dense matrix added to ``S``.
        Must be called before the first factorization (MKL PARDISO iparm(36) = 2, the Schur
        rows marked in ``perm``)."""
        if self._pattern is not None:
            raise RuntimeError("set_schur_dofs must come before the first factorization")
        self._schur_dofs = np.asarray(dofs, dtype=np.int64)

    def _call(self, phase: int, b: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """One PARDISO call on the stored upper triangle; ``x`` receives the output."""
        assert self._upper is not None
        if self._schur_dofs is not None and phase == 11:
            self._solver.perm = np.zeros(self._upper.shape[0], dtype=np.int32)
            self._solver.perm[self._schur_dofs] = 1
            self._solver.set_iparm(36, 2)
        if x is None:
            x = np.zeros_like(b)
        pardiso = self._solver
        error = ctypes.c_int32(0)
        int_p, double_p = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_double)
        if self._one_based is None:  # PARDISO's 1-based CSR, converted once per pattern
            self._one_based = (self._upper.indptr.astype(np.int32) + 1,
                               self._upper.indices.astype(np.int32) + 1)
        ia, ja = self._one_based
        n = self._upper.shape[0]
        pardiso._mkl_pardiso(
            pardiso.pt.ctypes.data_as(ctypes.POINTER(pardiso._pt_type[0])),
            ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(pardiso.mtype)), ctypes.byref(ctypes.c_int32(phase)),
            ctypes.byref(ctypes.c_int32(n)), self._upper.data.ctypes.data_as(double_p),
            ia.ctypes.data_as(int_p), ja.ctypes.data_as(int_p),
            pardiso.perm.ctypes.data_as(int_p),
            ctypes.byref(ctypes.c_int32(1 if b.ndim == 1 else b.shape[1])),
            pardiso.iparm.ctypes.data_as(int_p), ctypes.byref(ctypes.c_int32(0)),
            b.ctypes.data_as(double_p), x.ctypes.data_as(double_p), ctypes.byref(error))
        if error.value != 0:
            raise RathealError(f"PARDISO phase {phase} failed with error {error.value}")
        return x

    def factorize(self, matrix: sp.csr_matrix) -> None:
        """Numeric Cholesky factorization (symbolic analysis reused for the same pattern)."""
        self._prepare(matrix)
        assert self._upper is not None and self._mask is not None
        self._upper.data[:] = matrix.data[self._mask]
        n = matrix.shape[0]
        if self._schur_dofs is None:
            self._call(22, np.zeros((n, 1), order="F"))
            return
        n_schur = self._schur_dofs.size
        out = self._call(22, np.zeros((n, 1), order="F"), np.zeros(max(n, n_schur**2)))
        self.schur = out[: n_schur**2].reshape(n_schur, n_schur).copy()  # row-major

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Forward/backward substitution with the current factor."""
        if self._schur_dofs is not None:
            return self.solve_split(rhs, lambda reduced, schur: np.linalg.solve(schur, reduced))
        b = np.asfortranarray(np.asarray(rhs, dtype=np.float64))
        return np.ascontiguousarray(self._call(33, b))

    def solve_split(
        self, rhs: np.ndarray, reduced_solve: Callable[[np.ndarray, np.ndarray], np.ndarray]
    ) -> np.ndarray:
        """Solve in three steps around the Schur DOFs: forward substitution; the reduced
        (n_schur × k) system by ``reduced_solve(reduced_rhs, schur)``, which may add its own
        dense stiffness to ``schur`` per column; backward substitution."""
        if self._schur_dofs is None or self.schur is None:
            raise RuntimeError("solve_split needs set_schur_dofs and a factorization")
        b = np.asfortranarray(np.asarray(rhs, dtype=np.float64))
        squeeze = b.ndim == 1
        if squeeze:
            b = b.reshape(-1, 1, order="F")
        self._solver.set_iparm(6, 0)
        forward = self._call(331, b.copy(order="F"), np.zeros_like(b, order="F"))
        forward[self._schur_dofs] = reduced_solve(forward[self._schur_dofs], self.schur)
        self._solver.set_iparm(6, 1)  # phase 333 writes the solution over its input
        try:
            self._call(333, forward, np.zeros_like(forward, order="F"))
        finally:
            self._solver.set_iparm(6, 0)
        out = np.ascontiguousarray(forward)
        return out[:, 0] if squeeze else out

    def __del__(self) -> None:  # release MKL memory
        try:
            self._solver.free_memory(everything=True)
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


class SuperLUSolver(LinearSolver):
    """SciPy SuperLU (LU with COLAMD ordering); portable fallback."""

    name = "superlu"

    def __init__(self) -> None:
        self._lu = None

    def factorize(self, matrix: sp.csr_matrix) -> None:
        """LU factorization of ``matrix``."""
        from scipy.sparse.linalg import splu

        self._lu = splu(matrix.tocsc(), permc_spec="COLAMD")

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve with the LU factors."""
        assert self._lu is not None
        return self._lu.solve(np.asarray(rhs, dtype=np.float64))


def available_solvers() -> list[str]:
    """Names of the solvers that work on this machine, the default first."""
    names = []
    try:
        import pypardiso  # noqa: F401

        names.append("pardiso")
    except Exception:  # noqa: BLE001 - missing MKL or unsupported platform
        pass
    names.append("superlu")
    return names


def make_solver(name: str = "auto") -> LinearSolver:
    """A new solver: ``"auto"`` (PARDISO where available, else SuperLU), ``"pardiso"`` or
    ``"superlu"``."""
    if name == "auto":
        name = available_solvers()[0]
    if name == "pardiso":
        return PardisoCholesky()
    if name == "superlu":
        return SuperLUSolver()
    raise InputError(f"unknown linear solver {name!r}; choose auto, pardiso or superlu")
