"""Figures of a healing simulation (matplotlib, no display needed)."""

from __future__ import annotations

import os
from pathlib import Path

from ratheal.fe_core.errors import InputError
from ratheal.fe_core.result import REGIONS, HealingResult

__all__ = ["plot_healing"]


def plot_healing(result: HealingResult, path: str | os.PathLike) -> Path:
    """Kc(t) (mean and both bending axes) and the tissue fractions per region, to a PNG."""
    target = Path(path)
    if target.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise InputError(f"plot file must end in .png, .pdf or .svg, got {str(target)!r}")
    if not target.parent.exists():
        raise InputError(f"folder {str(target.parent)!r} does not exist")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.scenario
    fig, axes = plt.subplots(1, 1 + len(REGIONS), figsize=(4.2 * (1 + len(REGIONS)), 3.6),
                             constrained_layout=True)
    ax = axes[0]
    ax.plot(result.days, result.kc_percent, color="k", lw=2, label="Kc (mean)")
    for axis, style in zip(("x", "y"), ("--", ":"), strict=True):
        ax.plot(result.days, result.kc_by_axis[axis], style, color="0.4", label=f"Kc, {axis}")
    ax.axhline(90, color="tab:red", lw=0.8, ls="-.", label="90 % (healed)")
    ax.set_xlabel("healing time (days)")
    ax.set_ylabel("callus stiffness Kc (% of intact)")
    ax.set_title(f"BW {s.bodyweight_g:g} g, Kax {s.kax_n_per_mm:g} N/mm, "
                 f"gap {s.gap_mm:g} mm", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    colors = {"bone": "tab:orange", "cartilage": "tab:blue", "connective": "tab:gray"}
    for ax, region in zip(axes[1:], REGIONS, strict=True):
        for tissue, color in colors.items():
            ax.plot(result.days, result.fractions[region][tissue], color=color, label=tissue)
        ax.set_ylim(0, 1)
        ax.set_title(f"{region} callus", fontsize=9)
        ax.set_xlabel("healing time (days)")
        ax.set_ylabel("volume fraction")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.savefig(target, dpi=120)
    plt.close(fig)
    return target
