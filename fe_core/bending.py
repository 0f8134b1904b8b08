"""Virtual cantilever bending test (docs/MODEL.md §9) [paper, Eq. 1].

The distal end face is clamped in all DOFs; the proximal end face is rigidly coupled to one
reference point at its centre whose rotations (and other translations) are free. A transverse
force F at the reference point deflects it by U; EI = F·l³ / (3·U). This is the same linear
problem as the paper's prescribed deflection Us = 1 mm with reaction force Fs. Kc is
100·EI / EI_intact, with EI_intact from the same test on the intact tube.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ratheal.fe_core.constraints import ConstrainedSpace, RigidCoupling
from ratheal.fe_core.errors import InputError
from ratheal.fe_core.mesh import TetMesh
from ratheal.fe_core.solver import LinearSolver

__all__ = ["AXES", "BendingTest", "cantilever_space", "bending_loads", "flexural_rigidity"]

#: Bending axes by the direction of the applied deflection: "x" bends in the x–z plane.
AXES = ("x", "y")
PROXIMAL = "proximal"


def cantilever_space(mesh: TetMesh, extra: list[RigidCoupling] | None = None) -> ConstrainedSpace:
    """Distal end clamped, proximal end rigidly coupled to a reference point at its centre."""
    half = mesh.geometry.length_mm / 2
    couplings = [RigidCoupling(PROXIMAL, mesh.end_nodes("proximal"), (0.0, 0.0, half))]
    return ConstrainedSpace(mesh.nodes, mesh.end_nodes("distal"), couplings + (extra or []))


def bending_loads(space: ConstrainedSpace, axes: tuple[str, ...]) -> np.ndarray:
    """Right-hand sides (n_reduced, len(axes)): a unit transverse force per axis."""
    rhs = np.zeros((space.n_reduced, len(axes)))
    ref = space.reference_dofs(PROXIMAL)
    for column, axis in enumerate(axes):
        if axis not in AXES:
            raise InputError(f"unknown bending axis {axis!r}; choose x, y or both")
        rhs[ref[AXES.index(axis)], column] = 1.0
    return rhs


def flexural_rigidity(
    space: ConstrainedSpace, displacement: np.ndarray, axes: tuple[str, ...], length_mm: float
) -> dict[str, float]:
    """EI (N·mm²) per axis from the unit-force solutions (columns of ``displacement``)."""
    ref = space.reference_dofs(PROXIMAL)
    result = {}
    for column, axis in enumerate(axes):
        deflection = displacement[ref[AXES.index(axis)], column]
        result[axis] = float(length_mm**3 / (3.0 * deflection))
    return result


@dataclass
class BendingTest:
    """Bending test on one mesh, reusable for many sets of element moduli.

    Parameters
    ----------
    mesh : TetMesh
    solver : LinearSolver
    """

    mesh: TetMesh
    solver: LinearSolver
    space: ConstrainedSpace = field(init=False)

    def __post_init__(self) -> None:
        from ratheal.fe_core.operator import ElasticityOperator

        self.space = cantilever_space(self.mesh)
        self.operator = ElasticityOperator(self.mesh, self.space)

    def run(
        self, youngs: np.ndarray, poisson: np.ndarray, axes: tuple[str, ...] = AXES
    ) -> tuple[dict[str, float], np.ndarray]:
        """EI per axis and the reduced displacement solutions (n_reduced, len(axes))."""
        self.solver.factorize(self.operator.matrix(youngs, poisson))
        u = self.solver.solve(bending_loads(self.space, axes))
        u = u.reshape(self.space.n_reduced, len(axes))
        return flexural_rigidity(self.space, u, axes, self.mesh.geometry.length_mm), u
