"""Time to heal over bodyweight × fixator stiffness for given gaps, from the surrogate.

The paper's Fig. 6 shows "time to heal ... in relation to bodyweight of the rats and axial
stiffness (Kax) of the external fixator at a fracture gap size of 1 mm (left) and 2 mm (right)"
[paper: Wehner et al. 2014, PLoS One 9:e115695]. :func:`heal_map` evaluates the surrogate on two
grids per gap: a coarse one for the table (the levels of :data:`TABLE_BODYWEIGHTS_G` and
:data:`TABLE_KAX_N_PER_MM`) and a fine one for the contour plot
(:func:`~ratheal.surrogate.analysis.plots.plot_heal_map`), both inside the validity range
(BW 250–550 g, Kax 10–119 N/mm [paper]). ``ratheal grid report`` draws the same map from stored
FE runs instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ratheal.fe_core.errors import InputError, require_positive
from ratheal.fe_core.scenario import VALIDITY_RANGE

__all__ = ["DEFAULT_GAPS_MM", "TABLE_BODYWEIGHTS_G", "TABLE_KAX_N_PER_MM", "HealPanel",
           "HealMap", "heal_map"]

#: Gaps of the paper's Fig. 6.
DEFAULT_GAPS_MM = (1.0, 2.0)
#: Rows of the table: bodyweight levels (g) across the validity range.
TABLE_BODYWEIGHTS_G = (250.0, 300.0, 350.0, 400.0, 450.0, 500.0, 550.0)
#: Columns of the table: Kax levels (N/mm) across the validity range (about log-spaced).
TABLE_KAX_N_PER_MM = (10.0, 15.0, 20.0, 30.0, 50.0, 80.0, 102.0, 119.0)
#: Points per axis of the plot grid.
FINE_POINTS = 41


@dataclass(frozen=True)
class HealPanel:
    """t_heal (days) of one gap on a BW × Kax grid (rows BW, columns Kax); NaN: never heals."""

    gap_mm: float
    bodyweights_g: np.ndarray
    kax_n_per_mm: np.ndarray
    t_heal: np.ndarray
    t_heal_lower: np.ndarray
    t_heal_upper: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        from ratheal.surrogate.query.prediction import json_ready

        return json_ready({"gap_mm": self.gap_mm, "bodyweights_g": self.bodyweights_g,
                           "kax_n_per_mm": self.kax_n_per_mm, "t_heal_days": self.t_heal,
                           "t_heal_lower_days": self.t_heal_lower,
                           "t_heal_upper_days": self.t_heal_upper})


@dataclass(frozen=True)
class HealMap:
    """Tables (coarse grid) and plot grids (fine) of t_heal for several gaps."""

    table: list[HealPanel]
    fine: list[HealPanel]
    simulated_days: float
    model: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def _panel(surrogate: Any, gap: float, bws: np.ndarray, kaxs: np.ndarray) -> HealPanel:
    from ratheal.surrogate.query.prediction import predict

    bb, kk = np.meshgrid(bws, kaxs, indexing="ij")
    pred = predict(bb.ravel(), kk.ravel(), np.full(bb.size, gap), [0.0], model=surrogate)
    shape = bb.shape
    return HealPanel(gap, bws, kaxs, np.asarray(pred.t_heal_days).reshape(shape),
                     np.asarray(pred.t_heal_lower_days).reshape(shape),
                     np.asarray(pred.t_heal_upper_days).reshape(shape))


def heal_map(
    gaps_mm: Sequence[float] = DEFAULT_GAPS_MM,
    model: Any = None,
    bodyweights_g: Sequence[float] = TABLE_BODYWEIGHTS_G,
    kax_n_per_mm: Sequence[float] = TABLE_KAX_N_PER_MM,
    fine_points: int = FINE_POINTS,
) -> HealMap:
    """Time to heal from the surrogate over BW × Kax for each gap.

    Parameters
    ----------
    gaps_mm : sequence of float
        One panel per gap (default 1 and 2 mm, as the paper's Fig. 6).
    model : SurrogateModel or path, optional
        Default: the shipped model.
    bodyweights_g, kax_n_per_mm : sequence of float
        Levels of the table.
    fine_points : int
        Points per axis of the plot grid (BW linear, Kax log-spaced over the validity range).

    Returns
    -------
    HealMap
    """
    from ratheal.surrogate.query.prediction import resolve_model

    gaps = [require_positive("gap", g) for g in gaps_mm]
    if not gaps:
        raise InputError("give at least one gap")
    if fine_points < 2:
        raise InputError(f"fine_points must be >= 2, got {fine_points}")
    surrogate = resolve_model(model)
    bws = np.array([require_positive("bodyweight", b) for b in bodyweights_g])
    kaxs = np.array([require_positive("kax", k) for k in kax_n_per_mm])
    fine_bw = np.linspace(*VALIDITY_RANGE["bodyweight_g"], fine_points)
    fine_kax = np.geomspace(*VALIDITY_RANGE["kax_n_per_mm"], fine_points)
    table = [_panel(surrogate, g, bws, kaxs) for g in gaps]
    fine = [_panel(surrogate, g, fine_bw, fine_kax) for g in gaps]
    warnings = []
    low, high = VALIDITY_RANGE["gap_mm"]
    outside = [g for g in gaps if not low <= g <= high]
    if outside:
        warnings.append(f"gap(s) {', '.join(f'{g:g}' for g in outside)} mm outside the paper's "
                        f"validity range [{low:g}, {high:g}]: extrapolation")
    late = sum(int(np.sum(np.isfinite(p.t_heal) & (p.t_heal > surrogate.horizon_days)))
               for p in table)
    if late:
        warnings.append(f"{late} table cell(s) heal after the simulated "
                        f"{surrogate.horizon_days:g} days: the sigmoid's extrapolation")
    model_info = surrogate.info() if hasattr(surrogate, "info") else {}
    return HealMap(table, fine, float(surrogate.horizon_days), model_info, warnings)
