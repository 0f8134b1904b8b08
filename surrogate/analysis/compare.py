"""Published in vivo results beside the mechanically expected Kc (the paper's Table 1 / Fig. 5).

The paper simulated "21 in vivo scenarios from 9 different experimental rat fracture healing
studies", compared the simulated with the ex vivo callus stiffness, and judged agreement "taking
the variations of the ex vivo measured callus stiffness into account" together with the
simulations' own uncertainty from experimental scatter, ±14 % of intact (the dashed lines of
Fig. 5) [paper: Wehner et al. 2014, PLoS One 9:e115695, Results and Discussion].
:func:`compare_studies` does the same through the surrogate; the verdict rule is defined in
:func:`verdict` and docs/SURROGATE.md §11.

Studies file (CSV): ``study, bodyweight_g, kax_n_per_mm, gap_mm, day`` and per row either
``kc_mean`` + ``kc_sd`` or ``kc_median`` + ``kc_q1`` + ``kc_q3`` (% of intact); optional
``kc_sim_paper`` (the paper's own simulated value, for reference) and ``note``; other columns
are ignored.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ratheal.fe_core.csv_rows import CsvRow, read_csv_rows
from ratheal.fe_core.errors import InputError

__all__ = [
    "STUDY_COLUMNS",
    "MEAN_COLUMNS",
    "MEDIAN_COLUMNS",
    "PAPER_SCATTER_PERCENT",
    "VERDICTS",
    "StudyResult",
    "Comparison",
    "ComparisonSet",
    "read_studies",
    "verdict",
    "compare_studies",
]

#: Required columns of a studies file.
STUDY_COLUMNS = ("study", "bodyweight_g", "kax_n_per_mm", "gap_mm", "day")
#: The two ways of giving the ex vivo result.
MEAN_COLUMNS = ("kc_mean", "kc_sd")
MEDIAN_COLUMNS = ("kc_median", "kc_q1", "kc_q3")
#: Uncertainty of a simulation from experimental scatter, ±14 % of intact [paper, Fig. 5].
PAPER_SCATTER_PERCENT = 14.0
#: Verdicts of :func:`verdict`, from best to worst.
VERDICTS = ("agree", "agree within scatter", "mismatch")


@dataclass(frozen=True)
class StudyResult:
    """One published in vivo result (one row of a studies file).

    Attributes
    ----------
    study : str
        Who measured it (the ``study`` column, e.g. an author and year).
    bodyweight_g, kax_n_per_mm, gap_mm, day : float
        The scenario and the healing day of the measurement.
    statistic : {"mean_sd", "median_iqr"}
        How the result is given: mean ± SD, or median and quartiles.
    center : float
        Mean or median Kc, % of intact.
    low, high : float
        Mean ∓ SD, or the quartiles Q1 and Q3.
    spread : float
        SD, or the IQR Q3 − Q1.
    kc_sim_paper : float or None
        The paper's simulated Kc for this row, if given.
    note : str
    data_row : int
    """

    study: str
    bodyweight_g: float
    kax_n_per_mm: float
    gap_mm: float
    day: float
    statistic: str
    center: float
    low: float
    high: float
    spread: float
    kc_sim_paper: float | None = None
    note: str = ""
    data_row: int = 0


def _parse_row(row: CsvRow) -> StudyResult:
    study = row.cell("study")
    if not study:
        raise InputError(f"{row.where}, column study: missing value")
    scenario = {name: row.number(name, positive=True)
                for name in ("bodyweight_g", "kax_n_per_mm", "gap_mm")}
    day = row.number("day", non_negative=True)
    has_mean = any(row.cell(c) for c in MEAN_COLUMNS)
    has_median = any(row.cell(c) for c in MEDIAN_COLUMNS)
    if has_mean and has_median:
        raise InputError(f"{row.where}: give either kc_mean + kc_sd or kc_median + kc_q1 + "
                         "kc_q3, not both")
    if has_mean:
        mean = row.number("kc_mean", non_negative=True)
        sd = row.number("kc_sd", non_negative=True)
        stats = ("mean_sd", mean, mean - sd, mean + sd, sd)
    elif has_median:
        median = row.number("kc_median", non_negative=True)
        q1 = row.number("kc_q1", non_negative=True)
        q3 = row.number("kc_q3", non_negative=True)
        if not q1 <= median <= q3:
            raise InputError(f"{row.where}, columns kc_q1/kc_median/kc_q3: need q1 <= median "
                             f"<= q3, got {q1:g}, {median:g}, {q3:g}")
        stats = ("median_iqr", median, q1, q3, q3 - q1)
    else:
        column = "kc_mean" if "kc_mean" in row.cells else "kc_median"
        raise InputError(f"{row.where}, column {column}: missing value (a row needs kc_mean + "
                         "kc_sd or kc_median + kc_q1 + kc_q3)")
    return StudyResult(study, scenario["bodyweight_g"], scenario["kax_n_per_mm"],
                       scenario["gap_mm"], day, *stats,
                       kc_sim_paper=row.optional_number("kc_sim_paper", non_negative=True),
                       note=row.cell("note"), data_row=row.data_row)


def read_studies(path: str | os.PathLike[str]) -> list[StudyResult]:
    """Read and validate a studies CSV (format: module docstring).

    Raises
    ------
    InputError
        One message naming the data row (1-based), the file line and the column, for a missing
        or non-numeric value, a value out of range (BW, Kax, gap > 0; day, Kc ≥ 0), quartiles out
        of order, or a row with both or neither of the two result forms.
    """
    table = read_csv_rows(Path(path), STUDY_COLUMNS, what="studies file",
                          alternatives=(MEAN_COLUMNS, MEDIAN_COLUMNS))
    return [_parse_row(row) for row in table.rows]


def verdict(
    study: StudyResult, kc_model: float, model_low: float, model_high: float,
    scatter_percent: float = PAPER_SCATTER_PERCENT,
) -> tuple[str, float]:
    """Agreement of one in vivo result with the model's expectation.

    - ``"agree"``: the model's Kc lies within the in vivo scatter — within 1 SD of the mean,
      or inside the interquartile range;
    - ``"agree within scatter"``: not that, but the in vivo interval (mean ± SD, or Q1–Q3)
      overlaps the model's interval, i.e. the surrogate's 95 % band widened on both sides by
      ``scatter_percent`` (the simulations' spread from experimental scatter, ±14 % of intact
      [paper, Fig. 5]);
    - ``"mismatch"``: the two intervals are apart.

    Returns
    -------
    verdict : str
    separation : float
        Distance between the two intervals (% of intact; 0 when they overlap).
    """
    lo = model_low - scatter_percent
    hi = model_high + scatter_percent
    separation = max(0.0, study.low - hi, lo - study.high)
    if study.low <= kc_model <= study.high:
        return VERDICTS[0], separation
    return (VERDICTS[1] if separation == 0.0 else VERDICTS[2]), separation


@dataclass
class Comparison:
    """One study row and the model's expectation for it.

    Attributes
    ----------
    study : StudyResult
    kc_model, kc_model_lower, kc_model_upper : float
        Surrogate mean and 95 % band at the row's day.
    difference : float
        ``kc_model − center`` (% of intact; > 0: the model expects a stiffer callus).
    verdict : str
    separation : float
    in_validity_range : bool
    beyond_simulated_days : bool
        The day lies after the simulated days (the sigmoid's extrapolation).
    """

    study: StudyResult
    kc_model: float
    kc_model_lower: float
    kc_model_upper: float
    difference: float
    verdict: str
    separation: float
    in_validity_range: bool
    beyond_simulated_days: bool

    def to_dict(self) -> dict[str, Any]:
        """Flat JSON-ready dict."""
        out = {k: v for k, v in asdict(self.study).items()}
        out.update({k: getattr(self, k) for k in ("kc_model", "kc_model_lower",
                                                   "kc_model_upper", "difference", "verdict",
                                                   "separation", "in_validity_range",
                                                   "beyond_simulated_days")})
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in out.items()}


@dataclass
class ComparisonSet:
    """All rows of a comparison, the rule's parameter and the model used."""

    rows: list[Comparison]
    scatter_percent: float
    model: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        """Rows per verdict."""
        return {v: sum(1 for r in self.rows if r.verdict == v) for v in VERDICTS}


def compare_studies(
    studies: list[StudyResult],
    model: Any = None,
    scatter_percent: float = PAPER_SCATTER_PERCENT,
) -> ComparisonSet:
    """The surrogate's expectation for every study row, the difference and the verdict.

    Parameters
    ----------
    studies : list of StudyResult
        The published results, e.g. from :func:`read_studies`.
    model : SurrogateModel or path, optional
        Default: the shipped model.
    scatter_percent : float
        Half-width added to the model band for the verdict (default ±14 % [paper, Fig. 5]).
    """
    from ratheal.surrogate.query.prediction import predict, resolve_model

    if not studies:
        raise InputError("no study rows")
    if not (math.isfinite(scatter_percent) and scatter_percent >= 0):
        raise InputError(f"scatter must be a number >= 0, got {scatter_percent!r}")
    surrogate = resolve_model(model)
    bw = np.array([s.bodyweight_g for s in studies])
    kax = np.array([s.kax_n_per_mm for s in studies])
    gap = np.array([s.gap_mm for s in studies])
    days = np.array(sorted({s.day for s in studies}))
    pred = predict(bw, kax, gap, days, model=surrogate)
    rows = []
    for i, study in enumerate(studies):
        j = int(np.searchsorted(days, study.day))
        mean = float(pred.kc_mean[i, j])
        low, high = float(pred.kc_lower[i, j]), float(pred.kc_upper[i, j])
        word, separation = verdict(study, mean, low, high, scatter_percent)
        rows.append(Comparison(study, mean, low, high, mean - study.center, word, separation,
                               bool(pred.in_validity_range[i]),
                               study.day > surrogate.horizon_days))
    warnings = []
    outside = [r.study.data_row for r in rows if not r.in_validity_range]
    if outside:
        warnings.append("data row(s) " + ", ".join(map(str, outside)) + " lie outside the "
                        "paper's validity range: their expectation is an extrapolation")
    late = [r.study.data_row for r in rows if r.beyond_simulated_days]
    if late:
        warnings.append("data row(s) " + ", ".join(map(str, late)) + " lie after the simulated "
                        f"{surrogate.horizon_days:g} days: the sigmoid's extrapolation")
    return ComparisonSet(rows, scatter_percent, pred.model, warnings)
