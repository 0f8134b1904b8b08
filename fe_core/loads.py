"""Physiological load case (docs/MODEL.md §6) as a reduced load vector."""

from __future__ import annotations

import numpy as np

from ratheal.fe_core.bending import PROXIMAL
from ratheal.fe_core.constraints import ConstrainedSpace
from ratheal.fe_core.settings import LoadSettings, bodyweight_newton

__all__ = ["physiological_load_components", "physiological_load"]


def physiological_load_components(bodyweight_g: float, load: LoadSettings) -> np.ndarray:
    """Forces (N) and moments (N·mm) on the proximal reference point, (Fx, Fy, Fz, Mx, My, Mz).

    The axial component is a compression of ``axial_bw`` × BW (6 × BW [paper: Wehner 2010]),
    pointing distally (−z, since the proximal end is at +z).
    """
    bw = bodyweight_newton(bodyweight_g)
    return bw * np.array(
        [
            load.shear_x_bw,
            load.shear_y_bw,
            -load.axial_bw,
            load.moment_x_bw_mm,
            load.moment_y_bw_mm,
            load.torque_bw_mm,
        ]
    )


def physiological_load(
    space: ConstrainedSpace, bodyweight_g: float, load: LoadSettings
) -> np.ndarray:
    """Reduced load vector of the physiological load case."""
    rhs = np.zeros(space.n_reduced)
    rhs[space.reference_dofs(PROXIMAL)] = physiological_load_components(bodyweight_g, load)
    return rhs
