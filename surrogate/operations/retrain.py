"""The nightly retrain: choose FE runs, run them, refit, validate, promote only if not worse.

:func:`retrain` does, holding the model store's lock (:meth:`ModelStore.lock`):

1. **plan** — resume the newest unfinished plan of the same FE settings and simulator, or
   choose new runs where the current surrogate is least certain (:mod:`.active`) within the
   budget; the plan is written to ``ROOT/plans/<PLAN>.json`` before any run starts;
2. **run** — run the plan's pending scenarios with the training-data runner
   (:func:`~ratheal.training_data.runner.run_design`) into ``ROOT/grid`` (one record per run,
   atomic; a killed retrain resumes them next time), stopping before a run that would not fit
   into ``budget_minutes``;
3. **refit** — on the base training table plus every run of every plan (same settings), with
   the current model's estimator, curve-model and regime-classifier settings unless the options
   say otherwise;
4. **validate** — the new and the current model on the held-out validation table;
5. **gate** — promote only if the new model is not worse (:class:`Gates`);
6. **publish** the new model into ``ROOT/models/<ID>`` (always, as a record; a rejected one is
   never current unless someone rolls back to it), **switch** the ``current`` pointer
   atomically if promoted, and append a line to ``ROOT/history.jsonl``.

Training side: imports scikit-learn, SciPy and pandas.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ratheal.fe_core.errors import InputError, RathealError
from ratheal.fe_core.files import atomic_write_text, json_ready
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import ModelSettings, settings_hash, settings_to_dict
from ratheal.surrogate.operations.model_store import ModelRef, ModelStore, utc_now

__all__ = [
    "DEFAULT_BUDGET_RUNS",
    "STAGE_HOOKS",
    "Gates",
    "GateResult",
    "RetrainOptions",
    "RetrainReport",
    "evaluate_gates",
    "plan_size",
    "retrain",
]

#: Runs planned when neither ``budget_runs`` nor a usable ``budget_minutes`` says otherwise.
DEFAULT_BUDGET_RUNS = 8
#: Called with the name of each stage as it is reached (monitoring; tests kill a retrain here):
#: locked, planned, ran, fitted, validated, published, swapping, promoted, recorded.
STAGE_HOOKS: list[Callable[[str], None]] = []


@dataclass(frozen=True)
class Gates:
    """When a retrained model replaces the current one (both on the same validation table).

    The new model is promoted only if every gate passes:

    - ``median_max_error``: median over validation runs of max |ΔKc| ≤ current + 0.25 %;
    - ``p90_max_error``: its 90th percentile ≤ current + 0.5 %;
    - ``median_t_heal_error``: median |Δt_heal| ≤ current + 0.25 days (fails if the new model
      has no value and the current one has);
    - ``band_coverage``: inside [90 %, 99 %], or no farther outside than the current model's;
    - ``heal_mismatches``: runs where exactly one of FE and surrogate heals ≤ current + 0.

    With no current model at all (no store model, no shipped model) the first model is
    promoted.
    """

    median_tolerance_percent: float = 0.25
    p90_tolerance_percent: float = 0.5
    t_heal_tolerance_days: float = 0.25
    coverage_range: tuple[float, float] = (0.90, 0.99)
    heal_mismatch_tolerance: int = 0

    def describe(self) -> dict[str, str]:
        """Each gate's rule in words."""
        lo, hi = self.coverage_range
        return {
            "median_max_error": f"median max |ΔKc| ≤ current + {self.median_tolerance_percent:g} %",
            "p90_max_error": f"p90 max |ΔKc| ≤ current + {self.p90_tolerance_percent:g} %",
            "median_t_heal_error": f"median |Δt_heal| ≤ current + "
                                   f"{self.t_heal_tolerance_days:g} d",
            "band_coverage": f"coverage in [{100 * lo:g}, {100 * hi:g}] % or not farther "
                             "outside than current",
            "heal_mismatches": f"heal mismatches ≤ current + {self.heal_mismatch_tolerance}",
        }


@dataclass(frozen=True)
class GateResult:
    """One gate: the two values, the limit, and whether the new model passes."""

    name: str
    rule: str
    current: float | None
    candidate: float | None
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"name": self.name, "rule": self.rule, "current": _num(self.current),
                "candidate": _num(self.candidate), "passed": self.passed}


def _num(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _coverage_gap(value: float, low: float, high: float) -> float:
    return max(0.0, low - value, value - high)


def evaluate_gates(
    candidate: dict[str, Any], current: dict[str, Any] | None, gates: Gates = Gates()
) -> tuple[list[GateResult], bool, str]:
    """Apply :class:`Gates` to two validation summaries (:func:`~.fidelity.summarize`).

    Returns
    -------
    results : list of GateResult
    promote : bool
    reason : str
        One sentence: why the new model is promoted or kept out.
    """
    if current is None:
        return [], True, "no current model to compare with: the first model is promoted"
    rules = gates.describe()
    results = []
    c, n = current, candidate

    def add(name: str, cur: Any, new: Any, passed: bool) -> None:
        results.append(GateResult(name, rules[name], _num(cur), _num(new), bool(passed)))

    key = "median_max_abs_error_percent"
    add("median_max_error", c[key], n[key], n[key] <= c[key] + gates.median_tolerance_percent)
    key = "p90_max_abs_error_percent"
    add("p90_max_error", c[key], n[key], n[key] <= c[key] + gates.p90_tolerance_percent)
    key = "median_abs_t_heal_error_days"
    cur_t, new_t = c.get(key), n.get(key)
    if new_t is None:
        passed = cur_t is None
    else:
        passed = cur_t is None or new_t <= cur_t + gates.t_heal_tolerance_days
    add("median_t_heal_error", cur_t, new_t, passed)
    low, high = gates.coverage_range
    cov_c, cov_n = c["band_coverage"], n["band_coverage"]
    add("band_coverage", cov_c, cov_n,
        low <= cov_n <= high or _coverage_gap(cov_n, low, high) <= _coverage_gap(cov_c, low, high))
    key = "heal_mismatch_count"
    add("heal_mismatches", c[key], n[key], n[key] <= c[key] + gates.heal_mismatch_tolerance)
    failed = [r for r in results if not r.passed]
    if not failed:
        return results, True, "every gate passed: the new model is not worse than the current one"
    parts = [f"{r.name} {_fmt(r.candidate)} vs current {_fmt(r.current)} ({r.rule})"
             for r in failed]
    return results, False, "kept the current model: " + "; ".join(parts)


def _fmt(value: float | None) -> str:
    return "none" if value is None else f"{value:.4g}"


def plan_size(budget_runs: int | None, budget_minutes: float | None, jobs: int,
              seconds_per_run: float | None) -> int:
    """Runs to plan: ``budget_runs``, capped by what ``budget_minutes`` allows at the measured
    speed (``jobs`` runs at a time); :data:`DEFAULT_BUDGET_RUNS` if neither decides."""
    fits = None
    if budget_minutes is not None and seconds_per_run and seconds_per_run > 0:
        fits = int(budget_minutes * 60.0 / seconds_per_run) * jobs
    if budget_runs is not None:
        return budget_runs if fits is None else min(budget_runs, fits)
    return fits if fits is not None else DEFAULT_BUDGET_RUNS


@dataclass
class RetrainOptions:
    """Settings of one :func:`retrain`.

    Attributes
    ----------
    budget_runs : int, optional
        Most FE runs to plan (default :data:`DEFAULT_BUDGET_RUNS` unless ``budget_minutes``
        and a measured run time decide).
    budget_minutes : float, optional
        Wall-clock budget of the FE runs; no run starts that is not expected to end inside it
        (the runs left over stay planned and run first next time).
    jobs : int
        FE runs in parallel.
    settings : ModelSettings
        FE settings of the new runs (must match those of the training table).
    simulator : str
        Simulator name (default: the FE model); test doubles for tests.
    data : path or sequence of paths, optional
        Base training table(s), trained on together (default: the shipped training table and,
        if present, the shipped table of active-learning runs).
    validation : path, optional
        Held-out validation table (default: the shipped one; required).
    seed : int, optional
        Seed of the candidate pool (default: derived from the current model's id).
    restarts : int, optional
        Optimiser restarts per GP (default: the current model's setting).
    regime_classifier : bool, optional
        Fit the union/stall regime classifier (docs/SURROGATE.md §4c). Default: the current
        model's setting (``settings.regime_classifier``; a model that does not record it:
        whether it has a classifier), or
        :data:`~ratheal.surrogate.training.train.REGIME_CLASSIFIER` without a current model.
        A setting other than the current model's is a reason to refit even if the training
        data did not change.
    pool_size, min_distance : see :func:`~ratheal.surrogate.operations.active.select_runs`.
    gates : Gates
    progress : bool
        Show the runner's progress bar.
    """

    budget_runs: int | None = None
    budget_minutes: float | None = None
    jobs: int = 1
    settings: ModelSettings = field(default_factory=ModelSettings)
    simulator: str | None = None
    data: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None
    validation: str | os.PathLike[str] | None = None
    seed: int | None = None
    restarts: int | None = None
    regime_classifier: bool | None = None
    pool_size: int | None = None
    min_distance: float | None = None
    gates: Gates = field(default_factory=Gates)
    progress: bool = True

    def check(self) -> None:
        """Raise :class:`InputError` for invalid values."""
        if self.budget_runs is not None and self.budget_runs < 0:
            raise InputError(f"--budget-runs must be >= 0, got {self.budget_runs}")
        if self.budget_minutes is not None and not self.budget_minutes > 0:
            raise InputError(f"--budget-minutes must be > 0, got {self.budget_minutes}")
        if self.jobs < 1:
            raise InputError(f"--jobs must be >= 1, got {self.jobs}")
        if self.restarts is not None and self.restarts < 0:
            raise InputError(f"--restarts must be >= 0, got {self.restarts}")
        if self.pool_size is not None and self.pool_size < 1:
            raise InputError(f"--pool-size must be >= 1, got {self.pool_size}")


@dataclass
class RetrainReport:
    """What one retrain did; :meth:`history_entry` is the line appended to the history."""

    date_utc: str
    store: str
    plan: dict[str, Any]
    runs_added: int
    runs_failed: int
    runs_pending: int
    training: dict[str, Any]
    current: dict[str, Any] | None
    candidate: dict[str, Any] | None
    gates: list[GateResult]
    promoted: bool
    reason: str
    model: str | None
    warnings: list[str]
    seconds: dict[str, float]

    def history_entry(self) -> dict[str, Any]:
        """The history line: no per-run details."""
        plan = {k: v for k, v in self.plan.items() if k in ("id", "based_on", "size", "resumed")}
        return json_ready({
            "event": "retrain",
            "date_utc": self.date_utc,
            "plan": plan,
            "runs_added": self.runs_added,
            "runs_failed": self.runs_failed,
            "runs_pending": self.runs_pending,
            "training_runs": self.training.get("n_used"),
            "based_on": (self.current or {}).get("id"),
            "candidate": (self.candidate or {}).get("id"),
            "promoted": self.promoted,
            "model": self.model,
            "reason": self.reason,
            "metrics": {
                "current": (self.current or {}).get("validation"),
                "candidate": (self.candidate or {}).get("validation"),
            },
            "gates": [g.to_dict() for g in self.gates],
            "seconds": self.seconds,
        })

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready report (the ``ratheal retrain --format json`` output)."""
        return json_ready({
            "date_utc": self.date_utc,
            "store": self.store,
            "plan": self.plan,
            "runs_added": self.runs_added,
            "runs_failed": self.runs_failed,
            "runs_pending": self.runs_pending,
            "training": self.training,
            "current": self.current,
            "candidate": self.candidate,
            "gates": [g.to_dict() for g in self.gates],
            "promoted": self.promoted,
            "reason": self.reason,
            "model": self.model,
            "warnings": self.warnings,
            "seconds": self.seconds,
        })


#: Validation figures kept in reports and the history.
_SUMMARY_KEYS = ("n_scenarios", "median_max_abs_error_percent", "p90_max_abs_error_percent",
                 "median_abs_t_heal_error_days", "band_coverage", "heal_mismatch_count")


def _summary(result: dict[str, Any]) -> dict[str, Any]:
    return {k: result["summary"].get(k) for k in _SUMMARY_KEYS}


# -- plans --------------------------------------------------------------------------------------


def _plan_path(store: ModelStore, plan_id: str) -> Path:
    return store.plans_dir / f"{plan_id}.json"


def _plans(store: ModelStore, settings_key: str, simulator: str) -> list[dict[str, Any]]:
    """Plans of these settings and simulator, oldest first."""
    if not store.plans_dir.is_dir():
        return []
    plans = []
    for path in sorted(store.plans_dir.glob("*.json")):
        try:
            plan = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if plan.get("settings_hash") == settings_key and plan.get("simulator") == simulator:
            plans.append(plan)
    return plans


def _write_plan(store: ModelStore, plan: dict[str, Any]) -> None:
    atomic_write_text(_plan_path(store, plan["id"]), json.dumps(json_ready(plan), indent=1) + "\n")


def _scenario(d: dict[str, Any]) -> Scenario:
    return Scenario(d["bodyweight_g"], d["kax_n_per_mm"], d["gap_mm"])


# -- the retrain --------------------------------------------------------------------------------


def _stage(name: str, progress: Callable[[str], None] | None, message: str | None = None) -> None:
    if progress is not None and message:
        progress(message)
    for hook in list(STAGE_HOOKS):
        hook(name)


def _curve_params(current: Any) -> dict[str, Any]:
    """The current model's curve-model and kernel-selection settings (the defaults for a
    model without them)."""
    settings = (current.metadata.get("settings") or {}) if current is not None else {}
    params = {key: settings[key] for key in ("curve_components", "curve_selection")
              if key in settings}
    if settings.get("kernel_candidates"):  # a model whose kernel was chosen: choose again
        params["kernels"] = list(settings["kernel_candidates"])
    return params


def _regime_setting(current: Any) -> bool | None:
    """Whether ``current`` was trained with the regime classifier (None: no current model)."""
    if current is None:
        return None
    settings = current.metadata.get("settings") or {}
    if "regime_classifier" in settings:
        return bool(settings["regime_classifier"])
    return current.regime is not None


def _regime_choice(options: RetrainOptions, current: Any) -> bool:
    """The retrain's regime-classifier setting: the option, else the current model's, else the
    training default."""
    from ratheal.surrogate.training.train import REGIME_CLASSIFIER

    if options.regime_classifier is not None:
        return bool(options.regime_classifier)
    kept = _regime_setting(current)
    return REGIME_CLASSIFIER if kept is None else kept


def _seconds_per_run(records: list[dict[str, Any]]) -> float | None:
    times = [float(r["wall_seconds"]) for r in records
             if r.get("status") == "done" and isinstance(r.get("wall_seconds"), (int, float))]
    return float(np.median(times)) if times else None


def retrain(
    options: RetrainOptions | None = None,
    store: ModelStore | None = None,
    progress: Callable[[str], None] | None = None,
) -> RetrainReport:
    """Run one retrain (see the module docstring).

    Parameters
    ----------
    options : RetrainOptions, optional
    store : ModelStore, optional
        Default: the store at :func:`~ratheal.surrogate.operations.model_store.default_root`.
    progress : callable, optional
        Receives one human-readable line per step (the CLI prints them on stderr).

    Returns
    -------
    RetrainReport

    Raises
    ------
    StoreBusyError
        If another retrain holds the store's lock.
    InputError
        For invalid options.
    RathealError
        If the validation table is missing, the training runs are too few, or a run fails
        to load; the current model is untouched.
    """
    options = options or RetrainOptions()
    options.check()
    store = store or ModelStore()
    with store.lock("retrain"):
        _stage("locked", progress)
        return _retrain_locked(options, store, progress)


def _validation_table(options: RetrainOptions) -> tuple[Path, Any]:
    """The held-out validation table's path and its usable runs (a CurveTable)."""
    from ratheal.surrogate.training.table import DEFAULT_VALIDATION_TABLE, curve_table, load_table

    validation_path = Path(options.validation) if options.validation is not None \
        else DEFAULT_VALIDATION_TABLE
    if not validation_path.is_file():
        raise RathealError(
            f"no held-out validation table at {validation_path}: pass --validation TABLE, or "
            "produce the shipped one with `ratheal grid run --design validation`; nothing was run"
        )
    validation = curve_table(load_table(validation_path), require_fit=False)
    if len(validation) == 0:
        raise RathealError(f"validation table {validation_path} has no usable FE runs")
    return validation_path, validation


def _base_table(options: RetrainOptions, s_hash: str,
                warn: Callable[[str], None]) -> tuple[list[Path] | None, Any]:
    """The base training tables (paths, or None for none) and their rows (a DataFrame)."""
    from ratheal.surrogate.training.table import (
        DEFAULT_TRAINING_TABLE,
        default_training_tables,
        load_table,
    )

    if options.data is not None:
        base_path: list[Path] | None = ([Path(options.data)]
                                        if isinstance(options.data, (str, os.PathLike))
                                        else [Path(p) for p in options.data])
        for path in base_path:
            if not path.is_file():
                raise InputError(f"no training table at {path}")
    elif DEFAULT_TRAINING_TABLE.is_file():
        base_path = default_training_tables()
    else:
        base_path = None
        warn(f"no base training table ({DEFAULT_TRAINING_TABLE} is missing): training on the "
             "runs of the model store only")
    base_frame = load_table(base_path) if base_path is not None else None
    if base_frame is not None and "settings_hash" in base_frame.columns:
        hashes = sorted({str(h) for h in base_frame["settings_hash"].dropna().unique()})
        if hashes and s_hash not in hashes:
            warn(f"the new runs use FE settings {s_hash}, the base training table "
                 f"{', '.join(hashes)}: check --resolution and --days")
    return base_path, base_frame


def _training_summary(data: Any, records: dict[str, dict[str, Any]],
                      base_path: list[Path] | None, validation_path: Path) -> dict[str, Any]:
    """What the retrain trained on, for the report."""
    from ratheal.surrogate.training.table import source_name

    training = {k: v for k, v in data.summary().items() if k != "provenance"}
    training["store_runs"] = sum(1 for r in records.values() if r["status"] == "done")
    training["base_table"] = None if base_path is None else source_name(base_path)
    training["validation_table"] = str(validation_path)
    return training


def _plan_counts(store: ModelStore, plan: dict[str, Any]) -> tuple[int, int, int]:
    """Runs of ``plan`` stored as done, stored as failed, and not stored yet."""
    records = _plan_records(store, [plan])
    status = [records[k]["status"] if k in records else "pending" for k in plan["run_keys"]]
    return status.count("done"), status.count("failed"), status.count("pending")


def _retrain_locked(options: RetrainOptions, store: ModelStore,
                    progress: Callable[[str], None] | None) -> RetrainReport:
    from ratheal.surrogate.query.artifact import load_model
    from ratheal.training_data.simulators import DEFAULT_SIMULATOR, simulator_name

    t_start = time.perf_counter()
    seconds: dict[str, float] = {}
    warnings: list[str] = []

    def warn(message: str) -> None:
        warnings.append(message)
        if progress is not None:
            progress(f"warning: {message}")

    store.remove_incoming()
    date = utc_now()
    sim = simulator_name(options.simulator or DEFAULT_SIMULATOR)
    s_hash = settings_hash(options.settings)

    validation_path, validation = _validation_table(options)
    base_path, base_frame = _base_table(options, s_hash, warn)

    current_ref = store.current_or_none()
    current = load_model(current_ref.stem) if current_ref is not None else None

    plan, resumed = _plan(store, options, current, current_ref, base_frame, validation, s_hash,
                          sim, progress)
    seconds["plan"] = time.perf_counter() - t_start
    _stage("planned", progress, _plan_message(plan, resumed))

    t0 = time.perf_counter()
    _run_plan(store, options, plan, progress)
    seconds["runs"] = time.perf_counter() - t0
    runs_added, runs_failed, runs_pending = _plan_counts(store, plan)
    plan["status"] = "done" if runs_pending == 0 else "pending"
    _write_plan(store, plan)
    _stage("ran", progress, f"FE runs of plan {plan['id']}: {runs_added} done, {runs_failed} "
                            f"failed, {runs_pending} left for the next retrain")

    t0 = time.perf_counter()
    all_records = _plan_records(store, _plans(store, s_hash, sim))
    data = _training_table(base_frame, all_records, validation, base_path)
    training = _training_summary(data, all_records, base_path, validation_path)

    current_info = None
    if current is not None:
        cur_val = _validate(current, validation)
        current_info = {**current_ref.to_dict(), "validation": _summary(cur_val)}

    def finish(candidate_info: dict[str, Any] | None, gates: list[GateResult], promoted: bool,
               reason: str, model_id: str | None) -> RetrainReport:
        seconds["total"] = time.perf_counter() - t_start
        report = RetrainReport(
            date_utc=date, store=str(store.root),
            plan={k: plan[k] for k in ("id", "based_on", "created_utc", "size", "selection",
                                       "settings_hash", "simulator")} | {"resumed": resumed},
            runs_added=runs_added, runs_failed=runs_failed, runs_pending=runs_pending,
            training=training, current=current_info, candidate=candidate_info, gates=gates,
            promoted=promoted, reason=reason, model=model_id, warnings=warnings,
            seconds={k: round(v, 3) for k, v in seconds.items()},
        )
        store.append_history(report.history_entry())
        _stage("recorded", progress)
        return report

    current_id = None if current_ref is None else current_ref.id
    regime_classifier = _regime_choice(options, current)
    if current is not None and data.sha256() == current.metadata.get("training_data", {}).get(
            "sha256") and regime_classifier == _regime_setting(current):
        return finish(None, [], False, "kept the current model: the training data did not "
                      "change since it was trained", current_id)

    from ratheal.surrogate.training.estimator import GPSurrogate
    from ratheal.surrogate.training.train import train_surrogate

    if len(data) < 5:
        raise RathealError(f"only {len(data)} usable training runs (base table + model store): "
                           "at least 5 are needed; nothing was promoted")
    restarts = {} if options.restarts is None else {"n_restarts_optimizer": options.restarts}
    settings = None if current is None else current.metadata.get("settings")
    candidate = train_surrogate(data, estimator=GPSurrogate.from_settings(settings, **restarts),
                                **_curve_params(current), regime_classifier=regime_classifier)
    seconds["fit"] = time.perf_counter() - t0
    _stage("fitted", progress, f"refitted on {len(data)} runs ({seconds['fit']:.1f} s)")

    cand_val = _validate(candidate, validation)
    candidate.metadata["metrics"]["validation"] = cand_val
    gate_results, promoted, reason = evaluate_gates(
        cand_val["summary"], None if current_info is None else cur_val["summary"], options.gates)
    _stage("validated", progress, f"validated on {len(validation)} held-out runs: "
                                  + ("promote" if promoted else "keep the current model"))

    candidate.metadata["retrain"] = json_ready({
        "date_utc": date, "based_on": current_id, "plan": plan["id"],
        "runs_added": runs_added, "store_runs": training["store_runs"],
        "base_table": training["base_table"], "validation_table": str(validation_path),
        "fe_settings_hash": s_hash, "simulator": sim,
        "promoted": promoted, "reason": reason, "gates": [g.to_dict() for g in gate_results],
    })
    candidate_info, model_id = _publish(store, candidate, cand_val, promoted, current_id,
                                        progress)
    return finish(candidate_info, gate_results, promoted, reason, model_id)


def _publish(store: ModelStore, candidate: Any, validation: dict[str, Any], promoted: bool,
             current_id: str | None, progress: Callable[[str], None] | None
             ) -> tuple[dict[str, Any], str | None]:
    """Publish the candidate into the store and, if promoted, make it current; return its
    report entry and the id of the current model afterwards."""
    ref = store.publish(candidate)
    _stage("published", progress, f"wrote model {ref.id} into {store.models_dir}")
    candidate_info = {**ref.to_dict(), "validation": _summary(validation)}
    if not promoted:
        return candidate_info, current_id
    _stage("swapping", progress)
    store.switch(ref.id)
    _stage("promoted", progress, f"promoted {ref.id} (was {current_id or 'none'})")
    return candidate_info, ref.id


def _validate(model: Any, validation: Any) -> dict[str, Any]:
    from ratheal.surrogate.training.fidelity import validate

    return validate(model, validation)


def _plan_message(plan: dict[str, Any], resumed: bool) -> str:
    verb = "resumed" if resumed else "planned"
    return (f"{verb} plan {plan['id']}: {plan['size']} FE runs "
            f"({plan['selection'].get('method', '')})")


def _plan(store, options, current, current_ref: ModelRef | None, base_frame, validation,
          s_hash: str, sim: str, progress) -> tuple[dict[str, Any], bool]:
    """The newest unfinished plan of these settings, or a new one."""
    from ratheal.surrogate.operations.active import MIN_DISTANCE, POOL_SIZE, select_runs
    from ratheal.training_data.designs import Design
    from ratheal.training_data.runner import design_keys

    plans = _plans(store, s_hash, sim)
    for plan in reversed(plans):
        if plan.get("status") != "done":
            return plan, True

    known = [np.asarray(validation.inputs, dtype=float).reshape(-1, 3)]
    if base_frame is not None and len(base_frame):
        cols = ["bodyweight_g", "kax_n_per_mm", "gap_mm"]
        known.append(base_frame[cols].to_numpy(dtype=float))
    for plan in plans:
        known.append(np.array([[s["bodyweight_g"], s["kax_n_per_mm"], s["gap_mm"]]
                               for s in plan["scenarios"]], dtype=float).reshape(-1, 3))
    existing = np.concatenate(known)
    records = _plan_records(store, plans)
    observed = [np.asarray(validation.inputs, dtype=float)[:0]]
    if base_frame is not None and len(base_frame):
        done = base_frame[base_frame["status"] == "done"]
        observed.append(done[["bodyweight_g", "kax_n_per_mm", "gap_mm"]].to_numpy(dtype=float))
    observed.append(np.array([[r["scenario"][k] for k in ("bodyweight_g", "kax_n_per_mm",
                                                          "gap_mm")]
                              for r in records.values() if r["status"] == "done"],
                             dtype=float).reshape(-1, 3))
    count = plan_size(options.budget_runs, options.budget_minutes, options.jobs,
                      _seconds_per_run(list(records.values())))
    based_on = None if current_ref is None else current_ref.id
    seed = options.seed if options.seed is not None else int(
        hashlib.sha256(f"{based_on}:{len(plans)}".encode()).hexdigest()[:8], 16)
    selection = select_runs(
        current, count, existing=existing, observed=np.concatenate(observed), seed=seed,
        pool_size=options.pool_size or POOL_SIZE,
        min_distance=options.min_distance if options.min_distance is not None else MIN_DISTANCE,
    )
    created = utc_now()
    keys = design_keys(Design.from_scenarios("retrain", selection.scenarios), options.settings,
                       sim) if selection.scenarios else []
    digest = hashlib.sha256(("\n".join(keys) + created).encode()).hexdigest()[:8]
    plan = {
        "id": f"{created.replace('-', '').replace(':', '')}-{digest}",
        "created_utc": created,
        "based_on": based_on,
        "size": len(selection.scenarios),
        "settings_hash": s_hash,
        "settings": settings_to_dict(options.settings),
        "simulator": sim,
        "selection": selection.to_dict(),
        "scenarios": [s.to_dict() for s in selection.scenarios],
        "run_keys": keys,
        "status": "pending",
    }
    _write_plan(store, plan)
    return plan, False


def _plan_records(store: ModelStore, plans: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    from ratheal.training_data.runs import RunStore

    keys = [k for plan in plans for k in plan.get("run_keys", [])]
    return RunStore(store.grid_dir).read_many(dict.fromkeys(keys))


def _run_plan(store: ModelStore, options: RetrainOptions, plan: dict[str, Any],
              progress: Callable[[str], None] | None) -> None:
    """Run the plan's scenarios not stored yet, within the minutes budget."""
    from ratheal.training_data.designs import Design
    from ratheal.training_data.runner import run_design
    from ratheal.training_data.simulators import DEFAULT_SIMULATOR

    simulator = options.simulator or DEFAULT_SIMULATOR
    stored = _plan_records(store, [plan])
    pending = [_scenario(s) for s, k in zip(plan["scenarios"], plan["run_keys"], strict=True)
               if k not in stored]
    if not pending:
        return

    def run(scenarios: list[Scenario]) -> None:
        run_design(Design.from_scenarios(f"retrain-{plan['id']}", scenarios), options.settings,
                   store_dir=store.grid_dir, jobs=min(options.jobs, len(scenarios)),
                   simulator=simulator, progress=options.progress, write_table=False)

    if options.budget_minutes is None:
        run(pending)
        return
    budget = options.budget_minutes * 60.0
    start = time.perf_counter()
    while pending:
        per_run = _seconds_per_run(list(_plan_records(store, _plans(
            store, plan["settings_hash"], plan["simulator"])).values()))
        elapsed = time.perf_counter() - start
        if per_run is not None and elapsed + per_run > budget:
            if progress is not None:
                progress(f"budget: {len(pending)} planned run(s) of ~{per_run:.0f} s do not fit "
                         f"into the {options.budget_minutes:g} min left; they run next time")
            return
        batch, pending = pending[: options.jobs], pending[options.jobs :]
        run(batch)


def _training_table(base_frame, records: dict[str, dict[str, Any]], validation,
                    base_path: list[Path] | None):
    """Base table + the store's runs, without duplicates and without validation runs."""
    import pandas as pd

    from ratheal.surrogate.training.table import curve_table, source_name
    from ratheal.training_data.store import build_table

    frames = []
    if base_frame is not None:
        frames.append(base_frame)
    done = [(i, r) for i, r in enumerate(records.values())]
    if done:
        frames.append(build_table(done))
    if not frames:
        raise RathealError("no training data: no base training table and no runs in the store")
    frame = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    frame = frame.drop_duplicates("run_key", keep="last")
    held_out = set(validation.run_key)
    points = {tuple(np.round(x, 6)) for x in validation.inputs}
    inputs = frame[["bodyweight_g", "kax_n_per_mm", "gap_mm"]].to_numpy(dtype=float)
    on_validation = np.array([tuple(np.round(x, 6)) in points for x in inputs], dtype=bool)
    frame = frame[~frame["run_key"].isin(held_out) & ~on_validation]
    data = curve_table(frame, require_fit=True)
    base = "no base table" if base_path is None else f"base {source_name(base_path)}"
    data.source = f"{base} + {len(records)} model-store run(s)"
    return data
