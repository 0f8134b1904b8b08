"""Ranking of threshold designs and the calibration's files (``ranking.csv``, ``best.json``).

Files written by :func:`write_outputs` into the calibration's folder:

- ``designs.csv`` — every design of the hypercube: ``design`` (0-based index) and the four
  thresholds in % of strain;
- ``ranking.csv`` — one row per design, best first: ``rank`` (empty for designs not scored),
  ``design``, the thresholds in %, ``status``, ``score`` (weighted mean |ΔKc|, % of intact),
  ``mad_percent``, ``max_abs_percent``, ``mean_abs_z``, ``error``;
- ``best.json`` — the best design (thresholds as fractions, the ``RuleSettings`` field names,
  and in %), its scores, a per-target table (scenario, day, target, SD, simulated, difference),
  the runner-up designs, the targets file, the search set-up and provenance.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ratheal.fe_core.settings import settings_hash, settings_to_dict
from ratheal.training_data.runs import atomic_write_bytes
from ratheal.training_data.targets import TargetSet
from ratheal.training_data.worker import DONE, FAILED

if TYPE_CHECKING:  # pragma: no cover
    from ratheal.training_data.calibration import CalibrationResult, DesignScore

__all__ = ["rank", "write_outputs", "ranking_rows", "RUNNERS_UP"]

#: Designs after the best one listed in ``best.json``.
RUNNERS_UP = 5


def rank(
    targets: TargetSet,
    designs: Sequence[Mapping[str, float]],
    keys: Sequence[Sequence[str]],
    records: Mapping[str, dict[str, Any]],
) -> list[DesignScore]:
    """Score every design whose runs are all stored and done; best (lowest score) first.

    Designs with a failed run come next, then designs with runs still missing (by index).
    """
    from ratheal.training_data.calibration import DesignScore, score_curves

    scored, failed, pending = [], [], []
    for index, (thresholds, row) in enumerate(zip(designs, keys, strict=True)):
        found = [records.get(k) for k in row]
        common = {"index": index, "thresholds": dict(thresholds), "run_keys": list(row)}
        bad = [r for r in found if r is not None and r["status"] != DONE]
        if bad:
            failed.append(DesignScore(status=FAILED, error=str(bad[0].get("error")), **common))
        elif any(r is None for r in found):
            pending.append(DesignScore(status="pending", **common))
        else:
            curves = {s: (r["result"]["days"], r["result"]["kc_percent"])
                      for s, r in zip(targets.scenarios, found, strict=True)}
            gaps = {s: r["result"]["fractions"]["gap"]
                    for s, r in zip(targets.scenarios, found, strict=True)
                    if "gap" in r["result"].get("fractions", {})}
            scored.append(DesignScore(status=DONE, **common,
                                      **score_curves(targets, curves, gaps)))
    scored.sort(key=lambda d: (d.score, d.index))
    return scored + failed + pending


def _pct(value: float) -> str:
    return f"{100.0 * value:.5g}"


def _num(value: float, spec: str = ".4f") -> str:
    return "" if value is None or not math.isfinite(value) else format(value, spec)


def _variable_columns(ranking: Sequence[DesignScore]) -> tuple[list[str], list[str]]:
    """The design variables and their column names: thresholds in %, others in their units."""
    from ratheal.training_data.calibration import THRESHOLDS, design_variables

    names = design_variables(ranking[0].thresholds) if ranking else list(THRESHOLDS)
    return names, [f"{n}_percent" if n in THRESHOLDS else n for n in names]


def _variable_cells(d: DesignScore, names: Sequence[str]) -> list[str]:
    from ratheal.training_data.calibration import THRESHOLDS

    return [_pct(d.thresholds[n]) if n in THRESHOLDS else f"{d.thresholds[n]:.7g}"
            for n in names]


def ranking_rows(ranking: Sequence[DesignScore]) -> list[list[str]]:
    """Rows of ``ranking.csv`` (header first)."""
    names, columns = _variable_columns(ranking)
    rows = [["rank", "design", *columns, "status", "score", "mad_percent", "max_abs_percent",
             "mean_abs_z", "criteria_met", "error"]]
    for position, d in enumerate(ranking, start=1):
        rows.append([str(position) if d.status == DONE else "", str(d.index),
                     *_variable_cells(d, names), d.status, _num(d.score),
                     _num(d.mad_percent), _num(d.max_abs_percent), _num(d.mean_abs_z),
                     ("yes" if d.criteria_met else "no") if d.status == DONE else "",
                     d.error.splitlines()[0][:200] if d.error else ""])
    return rows


def _csv_bytes(rows: list[list[str]]) -> bytes:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    return buffer.getvalue().encode()


def _design_summary(d: DesignScore) -> dict[str, Any]:
    from ratheal.training_data.calibration import THRESHOLDS

    return {"design": d.index, "thresholds": d.thresholds,
            "thresholds_percent": {k: 100.0 * v for k, v in d.thresholds.items()
                                   if k in THRESHOLDS},
            "criteria_met": d.criteria_met, "checks": d.checks,
            "score": d.score, "mad_percent": d.mad_percent,
            "max_abs_percent": d.max_abs_percent,
            "mean_abs_z": None if math.isnan(d.mean_abs_z) else d.mean_abs_z}


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def best_document(result: CalibrationResult) -> dict[str, Any]:
    """The content of ``best.json``."""
    from ratheal.training_data.calibration import design_settings

    targets = result.targets
    best = result.best
    doc: dict[str, Any] = {
        "best": None,
        "targets_file": targets.path,
        "targets_sha256": targets.sha256,
        "n_targets": len(targets),
        "designs_scored": sum(1 for d in result.ranking if d.status == DONE),
        "designs_failed": sum(1 for d in result.ranking if d.status == FAILED),
        "designs_pending": sum(1 for d in result.ranking if d.status == "pending"),
        "search": result.info,
        "base_settings_hash": settings_hash(result.settings),
        "base_settings": settings_to_dict(result.settings),
    }
    if best is not None:
        per_target = [
            {"bodyweight_g": t.scenario.bodyweight_g, "kax_n_per_mm": t.scenario.kax_n_per_mm,
             "gap_mm": t.scenario.gap_mm, "day": t.day, "kc_target": t.kc_mean,
             "kc_min": t.kc_min, "kc_max": t.kc_max,
             "kc_sd": t.kc_sd, "kc_sim": sim, "diff": diff, "data_row": t.data_row}
            for t, sim, diff in zip(targets.targets, best.kc_sim, best.diff, strict=True)
        ]
        doc["best"] = {**_design_summary(best), "targets": per_target,
                       "settings_hash": settings_hash(design_settings(result.settings,
                                                                       best.thresholds)),
                       "run_keys": best.run_keys}
        doc["runners_up"] = [_design_summary(d) for d in result.ranking[1:1 + RUNNERS_UP]
                             if d.status == DONE]
    return _clean(doc)


def write_outputs(result: CalibrationResult, folder: Path) -> dict[str, Path]:
    """Write ``designs.csv``, ``ranking.csv`` and ``best.json`` atomically; return their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    by_index = sorted(result.ranking, key=lambda d: d.index)
    names, columns = _variable_columns(by_index)
    designs = [["design", *columns]]
    designs += [[str(d.index), *_variable_cells(d, names)] for d in by_index]
    files = {"designs": folder / "designs.csv", "ranking": folder / "ranking.csv",
             "best": folder / "best.json"}
    atomic_write_bytes(files["designs"], _csv_bytes(designs))
    atomic_write_bytes(files["ranking"], _csv_bytes(ranking_rows(result.ranking)))
    text = json.dumps(best_document(result), indent=1, allow_nan=False) + "\n"
    atomic_write_bytes(files["best"], text.encode())
    return files
