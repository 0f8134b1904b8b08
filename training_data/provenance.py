"""Run keys, model version, code revision and library versions recorded with every run."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from ratheal.fe_core.provenance import MODEL_VERSION, code_revision, installed_versions
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import ModelSettings, settings_hash

__all__ = [
    "LIBRARIES",
    "run_key",
    "model_version",
    "code_revision",
    "library_versions",
]

#: Distributions whose versions are stored with each run (those not installed are left out).
LIBRARIES = (
    "ratheal",
    "numpy",
    "scipy",
    "scikit-fem",
    "meshio",
    "pypardiso",
    "pyamg",
    "mkl",
    "joblib",
    "threadpoolctl",
    "dask",
    "distributed",
    "pandas",
    "pyarrow",
)


def run_key(
    scenario: Scenario,
    settings: ModelSettings,
    model_version: str,
    simulator: str | None = None,
) -> str:
    """Key of one run: SHA-256 (hex, 20 chars) of scenario, settings hash and model version.

    Parameters
    ----------
    scenario : Scenario
    settings : ModelSettings
    model_version : str
        See :func:`model_version`.
    simulator : str, optional
        Name of a simulator other than the FE simulator (e.g. a test double). It enters the
        key, so runs of different simulators never share a key; ``None`` for the FE simulator.

    Returns
    -------
    str
    """
    payload: dict[str, Any] = {
        "scenario": scenario.to_dict(),
        "settings_hash": settings_hash(settings),
        "model_version": model_version,
    }
    if simulator is not None:
        payload["simulator"] = simulator
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def model_version(settings: ModelSettings | None = None) -> str:
    """Version of the simulation model of runs with ``settings``.

    The named version whose physics ``settings`` has
    (:func:`ratheal.fe_core.model_versions.model_version_of`); without settings, or for other
    physics, the default :data:`ratheal.fe_core.provenance.MODEL_VERSION`.
    """
    if settings is None:
        return MODEL_VERSION
    from ratheal.fe_core.model_versions import model_version_of

    return model_version_of(settings)


def library_versions() -> dict[str, str]:
    """Python and library versions of this process, e.g. ``{"python": "3.11.7", ...}``."""
    return installed_versions(LIBRARIES, python=True)
