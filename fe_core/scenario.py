"""The three inputs a researcher controls, validated, with the paper's validity range."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ratheal.fe_core.errors import require_positive
from ratheal.fe_core.settings import bodyweight_newton

__all__ = ["Scenario", "VALIDITY_RANGE"]

#: The paper's validity range [paper, Conclusion]: (low, high) per input.
VALIDITY_RANGE: dict[str, tuple[float, float]] = {
    "bodyweight_g": (250.0, 550.0),
    "kax_n_per_mm": (10.0, 119.0),
    "gap_mm": (0.5, 2.0),
}


@dataclass(frozen=True)
class Scenario:
    """One healing scenario: bodyweight (g), fixator axial stiffness (N/mm), gap (mm).

    Raises :class:`~ratheal.fe_core.errors.InputError` for values that are not finite and > 0.
    """

    bodyweight_g: float
    kax_n_per_mm: float
    gap_mm: float

    def __post_init__(self) -> None:
        for name in ("bodyweight_g", "kax_n_per_mm", "gap_mm"):
            object.__setattr__(self, name, require_positive(name, getattr(self, name)))

    @property
    def bodyweight_n(self) -> float:
        """Bodyweight in newtons."""
        return bodyweight_newton(self.bodyweight_g)

    @property
    def axial_load_n(self) -> float:
        """Peak axial load 6 × BW in N [paper: Wehner 2010] (the default load multiple)."""
        return 6.0 * self.bodyweight_n

    @property
    def initial_ifm_mm(self) -> float:
        """Initial interfragmentary movement IFM = 6·BW / Kax in mm [paper]."""
        return self.axial_load_n / self.kax_n_per_mm

    @property
    def initial_ifs(self) -> float:
        """Initial interfragmentary strain IFS = IFM / gap (dimensionless) [paper]."""
        return self.initial_ifm_mm / self.gap_mm

    def out_of_range(self) -> list[str]:
        """Names and values of inputs outside the paper's validity range (empty if inside)."""
        problems = []
        for name, (low, high) in VALIDITY_RANGE.items():
            value = getattr(self, name)
            if not low <= value <= high:
                problems.append(f"{name}={value:g} outside [{low:g}, {high:g}]")
        return problems

    @property
    def in_validity_range(self) -> bool:
        """True if all three inputs lie in the paper's validity range."""
        return not self.out_of_range()

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the three inputs."""
        return asdict(self)
