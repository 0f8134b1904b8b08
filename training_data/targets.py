"""Calibration targets: in vivo (or simulated) Kc at given days (docs/CALIBRATION.md §5).

A targets file is a CSV with the columns ``bodyweight_g, kax_n_per_mm, gap_mm, day, kc_mean`` and
optionally ``kc_sd`` (a cell may be empty); other columns (``source``, ``note``) are ignored.
Each row is one target: the mean Kc (% of intact) measured on ``day`` for the scenario, and its
SD. Rows of one scenario share the scenario's FE run, so a scenario may have many days.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ratheal.fe_core.csv_rows import read_csv_rows
from ratheal.fe_core.errors import InputError
from ratheal.fe_core.scenario import Scenario

__all__ = [
    "TARGET_COLUMNS",
    "OPTIONAL_TARGET_COLUMNS",
    "Target",
    "TargetSet",
    "read_targets",
    "target_weights",
]

#: Required columns of a targets file.
TARGET_COLUMNS = ("bodyweight_g", "kax_n_per_mm", "gap_mm", "day", "kc_mean")
#: Optional columns that are read (others are ignored).
OPTIONAL_TARGET_COLUMNS = ("kc_sd",)


@dataclass(frozen=True)
class Target:
    """One calibration target.

    Attributes
    ----------
    scenario : Scenario
    day : float
        Healing day of the measurement (≥ 0).
    kc_mean : float
        Target Kc, % of intact (≥ 0).
    kc_sd : float or None
        SD of the target, % of intact (> 0), or None if not given.
    data_row : int
        1-based data row of the file.
    """

    scenario: Scenario
    day: float
    kc_mean: float
    kc_sd: float | None
    data_row: int


@dataclass(frozen=True)
class TargetSet:
    """The targets of one file.

    Attributes
    ----------
    targets : tuple of Target
    path : str or None
    sha256 : str
        Of the file's bytes ("" for targets built in memory).
    """

    targets: tuple[Target, ...]
    path: str | None = None
    sha256: str = ""

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The distinct scenarios, in order of first appearance."""
        seen: dict[Scenario, None] = {}
        for target in self.targets:
            seen.setdefault(target.scenario, None)
        return tuple(seen)

    @property
    def last_day(self) -> int:
        """The last target day, rounded up: the horizon the simulations need."""
        return int(math.ceil(max(t.day for t in self.targets)))

    def __len__(self) -> int:
        return len(self.targets)

    @classmethod
    def from_rows(cls, rows: list[dict[str, float]]) -> TargetSet:
        """Targets from dicts with the targets columns (``kc_sd`` optional), e.g. in tests."""
        targets = []
        for i, row in enumerate(rows, start=1):
            scenario = Scenario(row["bodyweight_g"], row["kax_n_per_mm"], row["gap_mm"])
            sd = row.get("kc_sd")
            targets.append(Target(scenario, float(row["day"]), float(row["kc_mean"]),
                                  None if sd is None else float(sd), i))
        _check_unique(targets, "targets")
        return cls(tuple(targets))


def _check_unique(targets: list[Target], where: str) -> None:
    seen: dict[tuple[Scenario, float], int] = {}
    for target in targets:
        key = (target.scenario, target.day)
        if key in seen:
            raise InputError(f"{where}: data row {target.data_row} repeats the scenario and day "
                             f"of data row {seen[key]}")
        seen[key] = target.data_row
    if not targets:
        raise InputError(f"{where}: no targets")


def read_targets(path: str | os.PathLike[str]) -> TargetSet:
    """Read and validate a targets CSV (format: module docstring, docs/CALIBRATION.md §5).

    Raises
    ------
    InputError
        For a missing or unreadable file, a missing column, a wrong number of fields, a value
        that is missing (``kc_sd`` may be empty), not a number or out of range (BW, Kax, gap
        and kc_sd > 0; day and kc_mean ≥ 0), or a repeated scenario and day. The message names
        the data row (1-based), the file line and the column.
    """
    file = Path(path)
    table = read_csv_rows(file, TARGET_COLUMNS, what="targets file")
    targets = []
    for row in table.rows:
        scenario = Scenario(row.number("bodyweight_g", positive=True),
                            row.number("kax_n_per_mm", positive=True),
                            row.number("gap_mm", positive=True))
        targets.append(Target(scenario, row.number("day", non_negative=True),
                              row.number("kc_mean", non_negative=True),
                              row.optional_number("kc_sd", positive=True), row.data_row))
    _check_unique(targets, str(file))
    return TargetSet(tuple(targets), str(file), table.sha256)


def target_weights(targets: TargetSet) -> np.ndarray:
    """Weight of each target in the score: 1/SD.

    A target without an SD gets the median SD of those that have one (so it counts like a
    typical target), or 1 if no target has an SD (then the score is the plain mean absolute
    difference). The score divides by the sum of the weights, so it stays in % of intact.
    """
    sds = np.array([np.nan if t.kc_sd is None else t.kc_sd for t in targets.targets])
    given = sds[np.isfinite(sds)]
    fill = float(np.median(given)) if given.size else 1.0
    return 1.0 / np.where(np.isfinite(sds), sds, fill)
