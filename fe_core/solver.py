"""Pluggable sparse linear solvers for the symmetric positive definite stiffness systems.

- ``"pardiso"``: Intel MKL PARDISO (via pypardiso) as a Cholesky solver (mtype 2, upper
  triangle). The symbolic analysis is done once per sparsity pattern and reused for every
  numeric re-factorization. The default where available (x86-64).
- ``"superlu"``: SciPy's SuperLU, always available, slow for large 3D meshes.

Every solver has ``factorize(K)`` and ``solve(b)`` (b may hold several right-hand sides).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from ratheal.fe_core.errors import InputError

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

    def __init__(self) -> None:
        self._solver = _new_pardiso()
        # iparm (1-based, MKL PARDISO reference): 1 = use these values, not defaults;
        # 2 = nested-dissection (METIS) ordering; 8 = no iterative refinement in the solve
        # phase (the defaults spend two extra substitutions per solve; callers that need more
        # accuracy iterate themselves); 24 = two-level parallel factorization.
        for index, value in ((1, 1), (2, 2), (8, 0), (10, 13), (24, 1)):
            self._solver.set_iparm(index, value)
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self._upper: sp.csr_matrix | None = None
        self._mask: np.ndarray | None = None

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
        self._pattern = (matrix.indptr.copy(), matrix.indices.copy())
        self._solver.set_phase(11)
        self._solver._check_A(upper)
        self._solver._call_pardiso(upper, np.zeros((matrix.shape[0], 1)))

    def factorize(self, matrix: sp.csr_matrix) -> None:
        """Numeric Cholesky factorization (symbolic analysis reused for the same pattern)."""
        self._prepare(matrix)
        assert self._upper is not None and self._mask is not None
        self._upper.data[:] = matrix.data[self._mask]
        self._solver.set_phase(22)
        self._solver._call_pardiso(self._upper, np.zeros((matrix.shape[0], 1)))

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Forward/backward substitution with the current factor."""
        assert self._upper is not None
        b = np.asfortranarray(np.asarray(rhs, dtype=np.float64))
        self._solver.set_phase(33)
        return self._solver._call_pardiso(self._upper, b)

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
