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
    FixatorSettings,
    GeometrySettings,
    LoadSettings,
    MaterialSettings,
    MeshSettings,
    ModelSettings,
    NumericsSettings,
    RuleSettings,
    TissueProperties,
    settings_hash,
)

__all__ = ["MODEL_VERSIONS", "model_version_settings", "model_version_of", "physics_hash"]

#: Model version 3: all-or-nothing 7 %/day updates ("absolute" rates) with ratheal's
#: calibrated rat thresholds, the six-component load case and one tied node layer per pin
#: (docs/MODEL.md, docs/CALIBRATION.md §1). Every physics field is spelled out, so a change
#: of a settings default cannot move it; the sources of the values are given where the
#: fields are defined (``fe_core.settings``).
VERSION_3 = ModelSettings(
    materials=MaterialSettings(
        cortical=TissueProperties(15_750.0, 0.30), woven_bone=TissueProperties(1_000.0, 0.30),
        cartilage=TissueProperties(5.0, 0.49), connective=TissueProperties(1.0, 0.30),
        healing_connective=TissueProperties(0.0358, 0.30), modulus_rule="cubic"),
    geometry=GeometrySettings(
        cortex_inner_radius_mm=1.0, cortex_outer_radius_mm=2.0, length_mm=24.0,
        healing_outer_radius_mm=5.0, healing_semi_axis_base_mm=5.0, callus_semi_axis_mm=7.0),
    fixator=FixatorSettings(
        pin_diameter_mm=1.2, pin_youngs_modulus_mpa=110_000.0, pin_poissons_ratio=0.3,
        pin_positions_mm=(7.0, 10.0), bar_width_mm=4.0, bar_height_mm=4.0,
        bar_youngs_modulus_mpa=110_000.0, bar_poissons_ratio=0.3, elements_per_pin=4,
        pin_coupling_radius_mm=0.6, pin_tie_layers="nearest_layer",
        offset_bounds_mm=(2.5, 60.0), kax_rel_tol=1e-4, beam_theory="timoshenko",
        kax_fragment_motion="guided"),
    load=LoadSettings(axial_bw=6.0, shear_x_bw=0.0, shear_y_bw=0.0, moment_x_bw_mm=36.5,
                      moment_y_bw_mm=0.0, torque_bw_mm=0.0),
    rules=RuleSettings(
        ev_cart_low=-0.0589, ev_cart_high=-0.0131, ed_cart_high=0.3519, ed_bone_high=0.3734,
        ed_cart_low=0.0, ed_bone_low=1000e-6, rate_per_day=0.07, volumetric_definition="trace",
        distortional_definition="octahedral", competition="bone_replaces_cartilage",
        resorption="outside_own_window", understimulated_bone="resorbed",
        stimulus_radius_mm=0.0, stimulus_average_scope="healing_region",
        rate_ramp_fraction=0.0, progenitor_diffusion_mm2_per_day=0.0, rate_scaling="absolute",
        bone_diffusion_mm2_per_day=0.0, bone_diffusion_gate="everywhere"),
)

#: Model version 4 [assume: ratheal's calibration of proportional rates with bone diffusion
#: against the paper's calibration outcomes at the default mesh, docs/CALIBRATION.md §3 row 23;
#: default against fine mesh within 4.1 % of intact]: 7 % a day of the room left or of the
#: tissue present ("proportional" rates) with graded rates (ramp fraction 0.174), woven bone
#: that spreads by diffusion (0.116 mm²/day), its own four thresholds, a larger moment normal to
#: the fixator plane, a longer healing region and a softer initial connective tissue. Built from
#: version 3, so every other setting is version 3's; the values are those of the calibration
#: design as run (seven significant digits).
VERSION_4 = dataclasses.replace(
    VERSION_3,
    rules=dataclasses.replace(
        VERSION_3.rules, rate_scaling="proportional", rate_ramp_fraction=0.1737041,
        ev_cart_low=-0.1053218, ev_cart_high=-0.0109525, ed_cart_high=0.2314134,
        ed_bone_high=0.1982397, bone_diffusion_mm2_per_day=0.1156386),
    load=dataclasses.replace(VERSION_3.load, moment_x_bw_mm=91.6772877),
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
