"""The trends of the paper's Fig. 6 in a table of stored runs.

Wehner et al. (2014), Fig. 6: healing takes longer for a larger gap, a less stiff fixator and a
heavier rat. :func:`heal_trends` checks each of the three over the neighbouring levels of one
input, the other two held at equal levels (a grid design has such pairs; a Latin hypercube has
none): a pair *follows* the trend when the harder condition heals no earlier than the easier
one, and is *reversed* when it heals earlier. A run whose fitted plateau stays at or below 90 %
of intact ("never") counts as later than any day; two such runs are a tie that follows.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ratheal.fe_core.files import json_ready
from ratheal.training_data.designs import DESIGN_COLUMNS
from ratheal.training_data.worker import DONE

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["TREND_INPUTS", "TrendCheck", "heal_trends", "format_trends"]

#: The three trends: (column, what is harder, unit, whether the harder condition is the higher
#: level). Harder = the paper's later healing: a larger gap, a lower Kax, a heavier rat
#: [paper, Fig. 6].
TREND_INPUTS = (
    ("gap_mm", "larger gap", "mm", True),
    ("kax_n_per_mm", "lower Kax", "N/mm", False),
    ("bodyweight_g", "heavier rat", "g", True),
)
_UNITS = {column: unit for column, _, unit, _ in TREND_INPUTS}


@dataclass(frozen=True)
class TrendCheck:
    """One trend over the neighbouring level pairs of one input.

    Attributes
    ----------
    column : str
        The input varied (``gap_mm``, ``kax_n_per_mm`` or ``bodyweight_g``).
    harder : str
        The condition expected to heal later, e.g. ``"lower Kax"``.
    pairs : int
        Neighbouring pairs with both runs done.
    reversed : int
        Pairs where the harder condition heals earlier.
    both_never : int
        Pairs where neither run reaches 90 % of intact (counted as following).
    largest_reversal_days : float
        The largest reversal (days; ``inf`` when the easier run never heals), 0 if none.
    largest_reversal : str
        That pair, e.g. ``"400 g, 1 mm: 22.8 N/mm 52.6 d, 28.06 N/mm 53.9 d"``; empty if none.
    """

    column: str
    harder: str
    pairs: int
    reversed: int
    both_never: int
    largest_reversal_days: float
    largest_reversal: str

    @property
    def following(self) -> int:
        """Pairs that follow the trend (ties included)."""
        return self.pairs - self.reversed

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (an infinite reversal as ``None``) plus ``following``."""
        return json_ready({**asdict(self), "following": self.following})


def _days_label(days: float) -> str:
    return "never" if math.isinf(days) else f"{days:.1f} d"


def _level(column: str, value: float) -> str:
    return f"{value:g} {_UNITS[column]}"


def _check(done: pd.DataFrame, column: str, harder: str, harder_is_higher: bool) -> TrendCheck:
    others = [c for c in DESIGN_COLUMNS if c != column]
    pairs = reversed_count = both_never = 0
    worst_days, worst = 0.0, ""
    for keys, group in done.groupby(others, sort=True):
        ordered = group.sort_values(column)
        levels = ordered[column].to_numpy(float)
        days = ordered["days_to_heal"].to_numpy(float)
        for i in range(levels.size - 1):
            low, high = i, i + 1
            easy, hard = (low, high) if harder_is_higher else (high, low)
            pairs += 1
            if math.isinf(days[easy]) and math.isinf(days[hard]):
                both_never += 1
                continue
            if days[hard] >= days[easy]:
                continue
            reversed_count += 1
            by = days[easy] - days[hard]
            if by > worst_days or not worst:
                fixed = ", ".join(_level(c, v) for c, v in zip(others, keys, strict=True))
                worst_days = by
                worst = (f"{fixed}: {_level(column, levels[low])} {_days_label(days[low])}, "
                         f"{_level(column, levels[high])} {_days_label(days[high])}")
    return TrendCheck(column, harder, pairs, reversed_count, both_never, worst_days, worst)


def heal_trends(frame: pd.DataFrame) -> list[TrendCheck]:
    """Check the three trends of Fig. 6 over the done runs of a table.

    Parameters
    ----------
    frame : DataFrame
        A training table (``status``, ``bodyweight_g``, ``kax_n_per_mm``, ``gap_mm``,
        ``t_heal_days``; NaN t_heal = never reaches 90 % of intact).

    Returns
    -------
    list of TrendCheck
        Gap, Kax and bodyweight, in that order.
    """
    done = frame[frame["status"] == DONE].copy()
    t_heal = done["t_heal_days"].astype(float).to_numpy()
    done["days_to_heal"] = np.where(np.isfinite(t_heal), t_heal, np.inf)
    return [_check(done, column, harder, higher) for column, harder, _, higher in TREND_INPUTS]


def format_trends(checks: list[TrendCheck]) -> list[str]:
    """Report lines: one per trend."""
    lines = ["trends of Fig. 6 (neighbouring levels, the other inputs equal; "
             "'never' is later than any day):"]
    for check in checks:
        if check.pairs == 0:
            lines.append(f"  {check.harder}, later healing: no neighbouring pairs")
            continue
        text = (f"  {check.harder}, later healing: {check.following} of {check.pairs} pairs"
                + (f" ({check.both_never} never heal)" if check.both_never else ""))
        if check.reversed:
            largest = (f"by {check.largest_reversal_days:.1f} d"
                       if math.isfinite(check.largest_reversal_days)
                       else "where the easier condition never heals")
            text += f"; {check.reversed} reversed, the largest {largest} ({check.largest_reversal})"
        lines.append(text)
    return lines
