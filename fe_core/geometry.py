"""Parametric osteotomy geometries: the intact tube, the callus models and the healing model.

A geometry is plain data; :mod:`ratheal.fe_core.mesh` turns any of them into a mesh. The bone
axis is z, the osteotomy is centred at z = 0, the distal end is at z = −length/2 and the
proximal end at z = +length/2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ratheal.fe_core.errors import InputError, require_finite, require_positive
from ratheal.fe_core.settings import GeometrySettings

__all__ = [
    "OsteotomyGeometry",
    "intact_geometry",
    "callus_geometry",
    "healing_geometry",
    "MATERIAL_MODELS",
]

#: Names of the material-verification models of docs/MODEL.md §2.
MATERIAL_MODELS = ("intact", "woven-callus", "flexible-callus")


@dataclass(frozen=True)
class OsteotomyGeometry:
    """Axisymmetric geometry of a transverse osteotomy with an optional ellipsoidal callus.

    Parameters
    ----------
    length_mm : float
        Total free length (distal clamp to proximal coupling).
    cortex_inner_radius_mm, cortex_outer_radius_mm : float
        Radii of the cortical tube.
    gap_mm : float
        Osteotomy gap; 0 for the intact bone.
    callus_radius_mm : float or None
        Outer (equatorial) radius of the callus ellipsoid; None for no callus.
    callus_semi_axis_mm : float
        Axial semi-axis of the callus ellipsoid.
    endosteal : bool
        Whether the medullary canal inside the ellipsoid belongs to the callus.
    """

    length_mm: float
    cortex_inner_radius_mm: float
    cortex_outer_radius_mm: float
    gap_mm: float = 0.0
    callus_radius_mm: float | None = None
    callus_semi_axis_mm: float = 0.0
    endosteal: bool = False

    def __post_init__(self) -> None:
        require_positive("length_mm", self.length_mm)
        r_in = require_positive("cortex_inner_radius_mm", self.cortex_inner_radius_mm)
        r_out = require_positive("cortex_outer_radius_mm", self.cortex_outer_radius_mm)
        gap = require_finite("gap_mm", self.gap_mm)
        if r_out <= r_in:
            raise InputError("cortex_outer_radius_mm must be larger than cortex_inner_radius_mm")
        if gap < 0:
            raise InputError(f"gap_mm must be >= 0, got {self.gap_mm!r}")
        if self.callus_radius_mm is not None:
            radius = require_positive("callus_radius_mm", self.callus_radius_mm)
            if radius <= r_out:
                raise InputError("callus_radius_mm must exceed the cortex outer radius")
            semi = require_positive("callus_semi_axis_mm", self.callus_semi_axis_mm)
            if semi <= gap / 2:
                raise InputError("callus_semi_axis_mm must exceed half the gap")
            if self.periosteal_tip_z_mm <= gap / 2:
                raise InputError("the callus ellipsoid must cover the gap on the cortex surface")
            if self.endosteal_end_z_mm >= self.length_mm / 2:
                raise InputError("the callus ellipsoid is longer than the model")
        elif gap > 0:
            raise InputError("a gap needs a callus (healing region) around it")
        if gap >= self.length_mm / 2:
            raise InputError("gap_mm must be smaller than half the model length")

    @property
    def has_callus(self) -> bool:
        """True when there is a callus (healing region)."""
        return self.callus_radius_mm is not None

    def callus_radius_at(self, z_mm: float) -> float:
        """Outer radius of the callus ellipsoid at axial position ``z_mm`` (0 outside)."""
        if self.callus_radius_mm is None:
            return 0.0
        ratio = 1.0 - (z_mm / self.callus_semi_axis_mm) ** 2
        return self.callus_radius_mm * math.sqrt(ratio) if ratio > 0 else 0.0

    def _ellipse_z_at_radius(self, radius_mm: float) -> float:
        assert self.callus_radius_mm is not None
        ratio = 1.0 - (radius_mm / self.callus_radius_mm) ** 2
        return self.callus_semi_axis_mm * math.sqrt(ratio)

    @property
    def periosteal_tip_z_mm(self) -> float:
        """Axial position where the ellipsoid meets the cortex outer surface."""
        return self._ellipse_z_at_radius(self.cortex_outer_radius_mm)

    @property
    def endosteal_end_z_mm(self) -> float:
        """Axial end of the endosteal callus: where the ellipsoid meets the inner cortex radius.

        The endosteal callus is the canal for |z| below this value (a flat end) [assume].
        """
        return self._ellipse_z_at_radius(self.cortex_inner_radius_mm)

    @property
    def callus_index(self) -> float:
        """Outer callus diameter / outer cortex diameter (1 without callus)."""
        if self.callus_radius_mm is None:
            return 1.0
        return self.callus_radius_mm / self.cortex_outer_radius_mm

    def with_gap(self, gap_mm: float) -> OsteotomyGeometry:
        """Same geometry with another gap (used for gap-independent mesh topology)."""
        semi = self.callus_semi_axis_mm - self.gap_mm / 2 + gap_mm / 2
        return OsteotomyGeometry(
            self.length_mm,
            self.cortex_inner_radius_mm,
            self.cortex_outer_radius_mm,
            gap_mm,
            self.callus_radius_mm,
            semi,
            self.endosteal,
        )


def intact_geometry(settings: GeometrySettings | None = None) -> OsteotomyGeometry:
    """Model 1 of docs/MODEL.md §2: the intact cortical tube, l = 24 mm, Ø 2/4 mm [paper]."""
    s = settings or GeometrySettings()
    return OsteotomyGeometry(s.length_mm, s.cortex_inner_radius_mm, s.cortex_outer_radius_mm)


def callus_geometry(
    callus_index: float, gap_mm: float = 1.0, settings: GeometrySettings | None = None
) -> OsteotomyGeometry:
    """Models 2 and 3 of docs/MODEL.md §2: osteotomy with an ellipsoidal callus.

    The callus outline (an ellipsoid of revolution with axial semi-axis
    ``settings.callus_semi_axis_mm``) is [assume]; the paper only gives the callus index.
    """
    s = settings or GeometrySettings()
    radius = require_positive("callus_index", callus_index) * s.cortex_outer_radius_mm
    return OsteotomyGeometry(
        s.length_mm,
        s.cortex_inner_radius_mm,
        s.cortex_outer_radius_mm,
        require_positive("gap_mm", gap_mm),
        radius,
        s.callus_semi_axis_mm,
        True,
    )


def healing_geometry(gap_mm: float, settings: GeometrySettings | None = None) -> OsteotomyGeometry:
    """Healing model of docs/MODEL.md §2: ellipsoidal healing region, outer Ø 10 mm [paper].

    Axial semi-axis = ``healing_semi_axis_base_mm`` + gap/2 [assume].
    """
    s = settings or GeometrySettings()
    gap = require_positive("gap_mm", gap_mm)
    return OsteotomyGeometry(
        s.length_mm,
        s.cortex_inner_radius_mm,
        s.cortex_outer_radius_mm,
        gap,
        s.healing_outer_radius_mm,
        s.healing_semi_axis_base_mm + gap / 2,
        True,
    )
