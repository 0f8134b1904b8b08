"""Named versions of the FE model: the settings that define each, and which one a run used.

A model version is a set of physics settings (materials, geometry, fixator, load, tissue
rules); the mesh, the number of days and the solver numerics are chosen per run and are not
part of it. :data:`MODEL_VERSIONS` spells every version out, so a later change of the
defaults (``ModelSettings()``) cannot move an earlier version: ``--model-version 3`` keeps
reproducing the runs of model version 3. The default version is
:data:`ratheal.fe_core.provenance.MODEL_VERSION`; docs/MODEL.md §12 lists what each changed.

The version enters every run key (``training_data.provenance.run_key``) through
:func:`model_version_of`, so runs of two versions never share a key.
"""

from __future__ import annotations

import dataclasses
import functools

from ratheal.fe_core.errors import InputError
from ratheal.fe_core.provenance import MODEL_VERSION
from ratheal.fe_core.settings import (
    MeshSettings,
    ModelSettings,
    NumericsSettings,
    TissueProperties,
    settings_hash,
)

__all__ = ["MODEL_VERSIONS", "model_version_settings", "model_version_of", "physics_hash"]

#: Model version 3: all-or-nothing 7 %/day updates ("absolute" rates) with ratheal's
#: calibrated rat thresholds, the six-component load case and one tied node layer per pin
#: (docs/MODEL.md, docs/CALIBRATION.md §1).
VERSION_3 = ModelSettings()

#: Model version 4, a candidate that is not the default [assume: ratheal's calibration of
#: proportional rates against the paper's calibration outcomes, docs/CALIBRATION.md §3 row 18;
#: it misses the mesh check there]: 7 % a day of the room left or
#: of the tissue present ("proportional" rates) with graded rates (ramp fraction 0.174), its own
#: four thresholds, a larger moment normal to the fixator plane, a longer healing region and a
#: softer initial connective tissue. Built from version 3, so every other setting is version
#: 3's; the values are those of the calibration design as run (seven significant digits).
VERSION_4 = dataclasses.replace(
    VERSION_3,
    rules=dataclasses.replace(
        VERSION_3.rules, rate_scaling="proportional", rate_ramp_fraction=0.1737041,
        ev_cart_low=-0.1156699, ev_cart_high=-0.0156852, ed_cart_high=0.3004691,
        ed_bone_high=0.1963416),
    load=dataclasses.replace(VERSION_3.load, moment_x_bw_mm=37.7123879),
    geometry=dataclasses.replace(VERSION_3.geometry, healing_semi_axis_base_mm=5.6601264),
    materials=dataclasses.replace(VERSION_3.materials,
                                  healing_connective=TissueProperties(0.0203324, 0.30)),
)

#: The named model versions ("3", …) → their settings (default mesh, 84 days).
MODEL_VERSIONS: dict[str, ModelSettings] = {"3": VERSION_3, "4": VERSION_4}


def _physics(settings: ModelSettings) -> ModelSettings:
    """``settings`` with the per-run choices (mesh, days, numerics) set to their defaults."""
    return dataclasses.replace(settings, mesh=MeshSettings(), numerics=NumericsSettings(),
                               days=ModelSettings().days)


def physics_hash(settings: ModelSettings) -> str:
    """Settings hash of the physics of ``settings`` (mesh, days and numerics left out)."""
    return settings_hash(_physics(settings))


def model_version_settings(version: str | None = None) -> ModelSettings:
    """The settings of a named model version (default: :data:`MODEL_VERSION`).

    Raises
    ------
    InputError
        For a version that is not in :data:`MODEL_VERSIONS`.
    """
    name = MODEL_VERSION if version is None else str(version)
    if name not in MODEL_VERSIONS:
        raise InputError(f"unknown model version {name!r}; choose "
                         + ", ".join(MODEL_VERSIONS))
    return MODEL_VERSIONS[name]


def model_version_of(settings: ModelSettings) -> str:
    """The model version whose physics ``settings`` has, else :data:`MODEL_VERSION`.

    Runs of a named version at any mesh, horizon or solver tolerance carry that version;
    runs of other physics (a calibration design, a threshold preset) carry the default
    version, and their settings hash tells them apart.
    """
    return _versions_by_physics().get(physics_hash(settings), MODEL_VERSION)


@functools.cache
def _versions_by_physics() -> dict[str, str]:
    """Physics hash of each named version → the version (hashed once a process)."""
    return {physics_hash(preset): version for version, preset in MODEL_VERSIONS.items()}
