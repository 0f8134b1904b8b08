"""Time to heal over bodyweight × Kax for given gaps (the paper's Fig. 6), as text and a plot."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ratheal.training_data.store import fit_summary
from ratheal.training_data.trends import format_trends, heal_trends
from ratheal.training_data.worker import DONE

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["REPORT_GAPS_MM", "HealGrid", "heal_grid", "format_report", "plot_time_to_heal"]

#: Gaps shown by the report, as in the paper's Fig. 6.
REPORT_GAPS_MM = (1.0, 2.0)


@dataclass(frozen=True)
class HealGrid:
    """Time to heal of the stored runs with one gap, on their BW × Kax grid.

    Attributes
    ----------
    gap_mm : float
    bodyweights_g, kax_n_per_mm : ndarray
        Sorted levels present (rows and columns).
    days : ndarray
        Time to heal (days), NaN where there is no finite value.
    labels : ndarray of str
        ``"38.2"``, ``"never"`` (plateau ≤ 90 %), ``"failed"`` or ``"-"`` (no run stored).
    """

    gap_mm: float
    bodyweights_g: np.ndarray
    kax_n_per_mm: np.ndarray
    days: np.ndarray
    labels: np.ndarray

    @property
    def empty(self) -> bool:
        """True if no run has this gap."""
        return self.days.size == 0

    def to_frame(self) -> pd.DataFrame:
        """The labels as a DataFrame (rows BW, columns Kax)."""
        import pandas as pd

        return pd.DataFrame(
            self.labels,
            index=pd.Index([f"{b:g}" for b in self.bodyweights_g], name="BW (g)"),
            columns=[f"{k:g}" for k in self.kax_n_per_mm],
        )


def heal_grid(frame: pd.DataFrame, gap_mm: float) -> HealGrid:
    """Collect the time to heal of the runs of ``frame`` with gap ``gap_mm`` on a BW × Kax grid."""
    rows = frame[(frame["gap_mm"] - gap_mm).abs() < 1e-9]
    bws = np.unique(rows["bodyweight_g"].to_numpy(float))
    kaxs = np.unique(rows["kax_n_per_mm"].to_numpy(float))
    days = np.full((bws.size, kaxs.size), np.nan)
    labels = np.full((bws.size, kaxs.size), "-", dtype=object)
    for row in rows.itertuples():
        i, j = np.searchsorted(bws, row.bodyweight_g), np.searchsorted(kaxs, row.kax_n_per_mm)
        if row.status != DONE:
            labels[i, j] = "failed"
        elif np.isfinite(row.t_heal_days):
            days[i, j] = row.t_heal_days
            labels[i, j] = f"{row.t_heal_days:.1f}"
        else:
            labels[i, j] = "never"
    return HealGrid(float(gap_mm), bws, kaxs, days, labels)


def format_report(
    frame: pd.DataFrame, name: str, gaps: Sequence[float] = REPORT_GAPS_MM
) -> str:
    """A text report: run counts, fit fidelity, the trends of Fig. 6 and a time-to-heal table
    per gap."""
    s = fit_summary(frame)
    failed = int((frame["status"] != DONE).sum())
    lines = [f"design {name}: {len(frame)} stored runs, {s['runs_done']} done, {failed} failed"]
    if s["runs_done"]:
        lines.append(
            f"sigmoid fits, max error per run: median {s['median_max_error']:.3g} %, "
            f"worst {s['worst_max_error']:.3g} % of intact (run {s['worst_run_key']}); "
            f"{s['below_limit']}/{s['runs_done']} below {s['limit_percent']:g} %; "
            f"{s['healed']} reach 90 % of intact"
        )
        lines.extend(format_trends(heal_trends(frame)))
    for gap in gaps:
        grid = heal_grid(frame, gap)
        lines.append("")
        if grid.empty:
            lines.append(f"time to heal (days), gap {gap:g} mm: no runs with this gap")
            continue
        lines.append(f"time to heal (days), gap {gap:g} mm (rows BW in g, columns Kax in N/mm):")
        lines.append(grid.to_frame().to_string())
    return "\n".join(lines)


def plot_time_to_heal(
    frame: pd.DataFrame,
    path: str | os.PathLike[str],
    gaps: Sequence[float] = REPORT_GAPS_MM,
    title: str | None = None,
) -> Path:
    """Save a heat map of time to heal over BW × Kax, one panel per gap (PNG, PDF, SVG...).

    Colour and number give the day Kc reaches 90 % of intact (one colour scale for all
    panels); ``never`` marks runs whose plateau stays at or below 90 %, ``failed`` failed runs.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grids = [heal_grid(frame, gap) for gap in gaps]
    finite = np.concatenate([g.days[np.isfinite(g.days)] for g in grids])
    vmin, vmax = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
    fig, axes = plt.subplots(1, len(grids), figsize=(5.4 * len(grids), 4.6), squeeze=False)
    image = None
    for ax, grid in zip(axes[0], grids, strict=True):
        ax.set_title(f"gap {grid.gap_mm:g} mm")
        if grid.empty:
            ax.text(0.5, 0.5, "no runs with this gap", ha="center", va="center")
            ax.set_axis_off()
            continue
        ax.set_facecolor("0.85")  # cells without a finite time to heal
        image = ax.imshow(
            grid.days, cmap="viridis_r", vmin=vmin, vmax=vmax, origin="lower", aspect="auto"
        )
        for (i, j), label in np.ndenumerate(grid.labels):
            value = grid.days[i, j]
            if np.isfinite(value):  # light cells (short times) get dark text
                text, dark = f"{value:.0f}", (value - vmin) <= 0.5 * (vmax - vmin)
            else:
                text, dark = ("" if label == "-" else label), True
            ax.text(j, i, text, ha="center", va="center", fontsize=8,
                    color="black" if dark else "white")
        ax.set_xticks(range(grid.kax_n_per_mm.size), [f"{k:g}" for k in grid.kax_n_per_mm])
        ax.set_yticks(range(grid.bodyweights_g.size), [f"{b:g}" for b in grid.bodyweights_g])
        ax.set_xlabel("fixator axial stiffness Kax (N/mm)")
        ax.set_ylabel("bodyweight (g)")
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label="time to heal (days)")
    fig.suptitle(title or "time to heal: fitted Kc(t) reaches 90 % of intact")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return target
