"""Plain-data result of one healing simulation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from ratheal.fe_core.curves import HEALED_LEVEL_PERCENT, first_crossing
from ratheal.fe_core.files import json_ready
from ratheal.fe_core.scenario import Scenario

__all__ = ["HealingResult", "REGIONS", "TISSUES"]

#: Healing-region parts, as tagged by the mesher.
REGIONS = ("periosteal", "gap", "endosteal")
#: Tissues tracked by the rules (connective = 1 − bone − cartilage).
TISSUES = ("bone", "cartilage", "connective")


@dataclass
class HealingResult:
    """Daily course of one simulation.

    Attributes
    ----------
    scenario : Scenario
        The simulated scenario (a dict of ``bodyweight_g``, ``kax_n_per_mm``, ``gap_mm`` is
        accepted and turned into a :class:`~ratheal.fe_core.scenario.Scenario`; :meth:`to_dict`
        gives it as that dict).
    days : list of int
        Day of each entry; day 0 is the initial state (all connective tissue).
    kc_percent : list of float
        Callus stiffness Kc in % of intact, mean of the two bending axes.
    kc_by_axis : dict of str to list of float
        Kc per bending axis (``"x"``, ``"y"``).
    fractions : dict
        ``fractions[region][tissue]`` → list of volume fractions per day.
    ifm_mm : list of float
        Axial interfragmentary movement under the physiological load, per day (mm).
    initial_ifm_mm, initial_ifs : float
        FE day-0 IFM (mm) and IFS = IFM / gap.
    in_validity_range : bool
        Whether the scenario lies in the paper's validity range.
    warnings : list of str
        Human-readable warnings (e.g. extrapolation).
    settings : dict
        All model settings used.
    provenance : dict
        Versions, code revision, settings hash, wall time, mesh size.
    """

    scenario: Scenario
    days: list[int]
    kc_percent: list[float]
    kc_by_axis: dict[str, list[float]]
    fractions: dict[str, dict[str, list[float]]]
    ifm_mm: list[float]
    initial_ifm_mm: float
    initial_ifs: float
    in_validity_range: bool
    warnings: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.scenario, dict):
            self.scenario = Scenario(**self.scenario)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (numpy scalars turned into Python numbers)."""
        return json_ready(asdict(self), nonfinite_to_none=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HealingResult:
        """Inverse of :meth:`to_dict`."""
        return cls(**data)

    def day_of_kc(self, level_percent: float = HEALED_LEVEL_PERCENT) -> float | None:
        """First day on which Kc reaches ``level_percent`` (linear interpolation), or None."""
        day = float(first_crossing(self.days, self.kc_percent, level_percent))
        return None if math.isnan(day) else day


