"""ratheal.fe_core — the 3D finite-element healing simulator (Wehner et al. 2014).

The public entry points are imported lazily, so that ``import ratheal.fe_core.errors`` (used
by the instant ``ratheal predict``) does not pull in scipy.
"""

from __future__ import annotations

from typing import Any

__all__ = ["simulate", "Scenario", "ModelSettings", "HealingResult", "run_bending_test"]

_LAZY = {
    "simulate": "ratheal.fe_core.healing_loop",
    "Scenario": "ratheal.fe_core.scenario",
    "ModelSettings": "ratheal.fe_core.settings",
    "HealingResult": "ratheal.fe_core.result",
    "run_bending_test": "ratheal.fe_core.models",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ratheal.fe_core' has no attribute {name!r}")
