"""ratheal.fe_core — the 3D finite-element healing simulator (Wehner et al. 2014).

The public entry points are imported lazily, so that ``import ratheal.fe_core.errors`` (used
by the instant ``ratheal predict``) does not pull in scipy.
"""

from __future__ import annotations

from ratheal.fe_core.lazy import lazy_exports

__all__ = ["simulate", "Scenario", "ModelSettings", "HealingResult", "run_bending_test"]

_LAZY = {
    "simulate": "ratheal.fe_core.healing_loop",
    "Scenario": "ratheal.fe_core.scenario",
    "ModelSettings": "ratheal.fe_core.settings",
    "HealingResult": "ratheal.fe_core.result",
    "run_bending_test": "ratheal.fe_core.models",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, __all__)
