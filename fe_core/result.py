"""Plain-data result of one healing simulation."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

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
    scenario : dict
        ``bodyweight_g``, ``kax_n_per_mm``, ``gap_mm``.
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

    scenario: dict[str, float]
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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (numpy scalars turned into Python numbers)."""
        return _plain(asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HealingResult:
        """Inverse of :meth:`to_dict`."""
        return cls(**data)

    def day_of_kc(self, level_percent: float = 90.0) -> float | None:
        """First day on which Kc reaches ``level_percent`` (linear interpolation), or None."""
        kc = np.asarray(self.kc_percent, dtype=float)
        days = np.asarray(self.days, dtype=float)
        above = np.nonzero(kc >= level_percent)[0]
        if above.size == 0:
            return None
        i = int(above[0])
        if i == 0:
            return float(days[0])
        k0, k1 = kc[i - 1], kc[i]
        return float(days[i - 1] + (level_percent - k0) / (k1 - k0) * (days[i] - days[i - 1]))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value
