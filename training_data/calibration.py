"""Calibration of the four rat thresholds against target Kc values (the paper's Methods).

The paper varied εv,cart,low, εv,cart,high, εd,cart,high and εd,bone,high "in 600 different
combinations (designs) ... using Latin Hypercube Sampling", simulated each design under rigid
and flexible fixation and took the design with the smallest mean difference to the in vivo
callus stiffness [paper: Wehner et al. 2014, PLoS One 9:e115695, Methods]. This module does the
same with any targets file (:mod:`.targets`):

1. :func:`threshold_designs` — a Latin hypercube (``scipy.stats.qmc.LatinHypercube``, fixed
   seed) over the thresholds whose range is not a single value;
2. :func:`run_calibration` — every design × target scenario is one run of the grid machinery
   (run key from scenario + settings hash, where the settings carry the design's thresholds;
   atomic per-run records in a :class:`~.runs.RunStore`; loky or dask workers), so a killed
   calibration resumes where it stopped;
3. :func:`score_curves` — the weighted mean absolute difference between simulated and target
   Kc at the target days, weights 1/SD (:func:`~.targets.target_weights`);
4. the ranking (CSV) and the best design (JSON) are written (:mod:`.calibration_output`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ratheal.fe_core.errors import InputError, RathealError
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import ModelSettings, settings_hash
from ratheal.training_data.calibration_variables import check_rule_order, with_settings
from ratheal.training_data.progress import Progress
from ratheal.training_data.provenance import code_revision, model_version, run_key
from ratheal.training_data.runs import RunStore
from ratheal.training_data.simulators import (
    DEFAULT_SIMULATOR,
    Simulator,
    real_simulator,
    resolve_simulator,
    simulator_name,
)
from ratheal.training_data.targets import TargetSet, target_weights
from ratheal.training_data.worker import DONE, FAILED, RunTask

__all__ = [
    "THRESHOLDS",
    "PAPER_VALUES",
    "SHEEP_VALUES",
    "DEFAULT_RANGES",
    "DEFAULT_SEED",
    "CALIBRATION_STORE_ENV_VAR",
    "DesignScore",
    "CalibrationResult",
    "check_ranges",
    "parse_ranges",
    "threshold_designs",
    "design_settings",
    "design_variables",
    "score_curves",
    "simulated_targets",
    "default_calibration_store",
    "run_calibration",
]

#: The four thresholds the paper calibrated (fields of ``RuleSettings``; strains as fractions).
THRESHOLDS = ("ev_cart_low", "ev_cart_high", "ed_cart_high", "ed_bone_high")
#: The paper's calibrated rat values [paper, Results]: −5.3 %, −1.2 %, 23 %, 29 %.
PAPER_VALUES = {"ev_cart_low": -0.053, "ev_cart_high": -0.012, "ed_cart_high": 0.23,
                "ed_bone_high": 0.29}
#: The sheep/human values of the earlier models [paper, Results]: −5 %, −0.85 %, 16 %, 7 %.
SHEEP_VALUES = {"ev_cart_low": -0.05, "ev_cart_high": -0.0085, "ed_cart_high": 0.16,
                "ed_bone_high": 0.07}
#: Default search ranges (fractions) [assume]: each brackets the paper's rat value and the sheep
#: value and reaches at least 30 % of the outer value beyond each of them. The εv ranges do not
#: overlap, so εv,cart,low < εv,cart,high holds in every design.
DEFAULT_RANGES: dict[str, tuple[float, float]] = {
    "ev_cart_low": (-0.070, -0.035),
    "ev_cart_high": (-0.020, -0.005),
    "ed_cart_high": (0.10, 0.32),
    "ed_bone_high": (0.04, 0.38),
}
#: Seed of the Latin hypercube unless one is given.
DEFAULT_SEED = 20141219
#: Environment variable of the default calibration store folder.
CALIBRATION_STORE_ENV_VAR = "RATHEAL_CALIBRATION_STORE"
#: Digits kept of each sampled threshold (1e-7 = 0.00001 % strain): readable, stable keys.
_DIGITS = 7


def check_ranges(ranges: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Validated ranges for all four thresholds (missing ones take :data:`DEFAULT_RANGES`)
    and for any other calibration variable, named by its dotted settings path
    (:mod:`.calibration_variables`; the path itself is checked against the settings when the
    designs are made).

    Raises
    ------
    InputError
        For an unknown name, a non-finite bound, low > high, or ranges that allow a design the
        rules cannot use: εv,cart,low must stay below εv,cart,high, εv,cart,high below 0 (the
        bone window is εv,cart,high ≤ εv ≤ −εv,cart,high [paper]), εd,cart,high above
        εd,cart,low = 0 and εd,bone,high above εd,bone,low = 1000 µε [paper].
    """
    unknown = sorted(n for n in set(ranges) - set(THRESHOLDS) if "." not in n)
    if unknown:
        raise InputError(f"unknown threshold(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(THRESHOLDS)} (other settings by their path, e.g. "
                         "load.moment_x_bw_mm)")
    out = dict(DEFAULT_RANGES)
    for name, bounds in ranges.items():
        low, high = (float(v) for v in bounds)
        if not (math.isfinite(low) and math.isfinite(high)):
            raise InputError(f"range of {name} must be finite numbers, got {bounds!r}")
        if low > high:
            raise InputError(f"range of {name}: low {low:g} > high {high:g}")
        out[name] = (low, high)
    problems = []
    if out["ev_cart_low"][1] >= out["ev_cart_high"][0]:
        problems.append("ev_cart_low must stay below ev_cart_high (the ranges overlap)")
    if out["ev_cart_high"][1] >= 0:
        problems.append("ev_cart_high must stay < 0")
    if out["ed_cart_high"][0] <= 0:
        problems.append("ed_cart_high must stay > 0 (= ed_cart_low)")
    if out["ed_bone_high"][0] <= 1000e-6:
        problems.append("ed_bone_high must stay > 0.1 % (= ed_bone_low, 1000 µε)")
    if problems:
        raise InputError("invalid threshold ranges: " + "; ".join(problems))
    return out


def parse_ranges(text: str | Sequence[str] | None) -> dict[str, tuple[float, float]]:
    """Parse ``--ranges``: ``name=low:high`` or ``name=value`` (fixed), comma-separated, **in
    percent** of strain (as the paper writes them), e.g. ``"ev_cart_high=-2:-0.5,ed_cart_high=23"``.

    Returns
    -------
    dict
        Ranges in fractions, validated with :func:`check_ranges` (defaults for the others).
    """
    parts: list[str] = []
    for chunk in ([text] if isinstance(text, str) else list(text or [])):
        parts.extend(p.strip() for p in chunk.split(",") if p.strip())
    ranges: dict[str, tuple[float, float]] = {}
    for part in parts:
        name, sep, value = part.partition("=")
        name = name.strip()
        try:
            if not sep:
                raise ValueError
            bits = [float(b) for b in value.split(":")]
            if len(bits) not in (1, 2):
                raise ValueError
        except ValueError:
            raise InputError(f"--ranges: cannot read {part!r} (use name=low:high or name=value, "
                             "in %, e.g. ev_cart_high=-2:-0.5)") from None
        if name in ranges:
            raise InputError(f"--ranges: {name} given twice")
        low, high = bits[0], bits[-1]
        if low > high:
            raise InputError(f"--ranges: {name}: low {low:g} % > high {high:g} %")
        ranges[name] = (low / 100.0, high / 100.0)
    return check_ranges(ranges)


def threshold_designs(
    n_designs: int,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    seed: int = DEFAULT_SEED,
) -> list[dict[str, float]]:
    """A Latin hypercube of ``n_designs`` designs of the calibration variables.

    The variables are the four thresholds and any other setting named in ``ranges`` by its
    dotted path. Only variables whose range has two different bounds are sampled (the
    hypercube's dimension is their number); the others are fixed at their single value.
    ``scipy.stats.qmc.LatinHypercube(d, seed=seed)``: each free variable takes exactly one
    value in each of ``n_designs`` equal strata of its range.

    Returns
    -------
    list of dict
        ``{name: value}`` for the four thresholds (fractions), then the other variables in
        the order of ``ranges``, rounded to 7 decimals.

    Raises
    ------
    InputError
        If ``n_designs < 1`` or no variable has a range.
    """
    from scipy.stats import qmc

    if not isinstance(n_designs, int) or isinstance(n_designs, bool) or n_designs < 1:
        raise InputError(f"the number of designs must be an integer >= 1, got {n_designs!r}")
    bounds = check_ranges(ranges or {})
    names = design_variables(bounds)
    free = [name for name in names if bounds[name][0] < bounds[name][1]]
    if not free:
        raise InputError("every threshold is fixed and no other variable varies: give at "
                         "least one a range low:high")
    unit = qmc.LatinHypercube(d=len(free), seed=seed).random(n_designs)
    designs = []
    for row in unit:
        values = {name: bounds[name][0] for name in names}
        for name, u in zip(free, row, strict=True):
            low, high = bounds[name]
            values[name] = low + float(u) * (high - low)
        designs.append({k: round(v, _DIGITS) for k, v in values.items()})
    return designs


def design_variables(ranges: Mapping[str, Any]) -> list[str]:
    """Names of the calibration variables: the four thresholds, then the others in order."""
    return [*THRESHOLDS, *(n for n in ranges if n not in THRESHOLDS)]


def design_settings(base: ModelSettings, design: Mapping[str, float]) -> ModelSettings:
    """``base`` with the design's values (thresholds by name, other settings by their dotted
    path) replaced, every other setting kept.

    Raises
    ------
    InputError
        For an unknown setting path, or rule windows that cannot be used
        (:func:`~.calibration_variables.check_rule_order`).
    """
    settings = with_settings(base, design)
    check_rule_order(settings)
    return settings


def score_curves(
    targets: TargetSet,
    curves: Mapping[Any, tuple[Sequence[float], Sequence[float]]],
    gap_fractions: Mapping[Any, Mapping[str, Sequence[float]]] | None = None,
) -> dict[str, Any]:
    """Score one design: how far its simulated Kc is from the targets.

    Parameters
    ----------
    targets : TargetSet
    curves : mapping
        ``{scenario: (days, kc_percent)}`` of the design's runs; Kc on a target day between
        simulated days is interpolated linearly.
    gap_fractions : mapping, optional
        ``{scenario: {tissue: daily gap volume fractions}}``, needed for targets with tissue
        criteria (interpolated like Kc).

    Returns
    -------
    dict
        ``score`` Σ wᵢ|Δᵢ| / Σ wᵢ with wᵢ = 1/SD (% of intact; the plain mean absolute
        difference when no SD is given), where Δᵢ is sim − mean for a mean target and the
        shortfall outside the band for an interval target (the paper's "mean shortfall");
        ``mad_percent`` (unweighted mean |Δ|); ``max_abs_percent``; ``mean_abs_z`` (mean |Δ|/SD
        over targets with an SD, NaN if none); ``kc_sim`` and ``diff`` (Δ) per target;
        ``criteria_met`` (every band holds and every tissue criterion is met) and ``checks``
        (one per interval bound and tissue criterion: what, required, simulated, met).
    """
    weights = target_weights(targets)
    sim = np.empty(len(targets))
    checks: list[dict[str, Any]] = []
    for i, target in enumerate(targets.targets):
        days, kc = curves[target.scenario]
        days_arr = np.asarray(days, dtype=float)
        if target.day > days_arr[-1] + 1e-9:
            raise RathealError(f"target day {target.day:g} lies after the simulated "
                               f"{days_arr[-1]:g} days")
        sim[i] = float(np.interp(target.day, days_arr, np.asarray(kc, dtype=float)))
        checks.extend(_target_checks(target, sim[i], days_arr, gap_fractions))
    diff = np.array([t.miss(k) for t, k in zip(targets.targets, sim, strict=True)])
    sds = np.array([np.nan if t.kc_sd is None else t.kc_sd for t in targets.targets])
    with np.errstate(invalid="ignore"):
        z = np.abs(diff) / sds
    return {
        "score": float(np.sum(weights * np.abs(diff)) / np.sum(weights)),
        "mad_percent": float(np.mean(np.abs(diff))),
        "max_abs_percent": float(np.max(np.abs(diff))),
        "mean_abs_z": float(np.nanmean(z)) if np.isfinite(z).any() else math.nan,
        "kc_sim": sim.tolist(),
        "diff": diff.tolist(),
        "criteria_met": all(c["met"] for c in checks),
        "checks": checks,
    }


def _target_checks(target: Any, kc_sim: float, days: np.ndarray,
                   gap_fractions: Mapping[Any, Mapping[str, Sequence[float]]] | None
                   ) -> list[dict[str, Any]]:
    """The pass/fail checks of one target: its band and its gap tissue criteria."""
    where = (f"{target.scenario.bodyweight_g:g} g, {target.scenario.kax_n_per_mm:g} N/mm, "
             f"{target.scenario.gap_mm:g} mm, day {target.day:g}")
    checks = []
    if target.is_interval:
        checks.append({"target": where, "what": "Kc %", "required": target.label(),
                       "simulated": float(kc_sim), "met": bool(target.miss(kc_sim) == 0.0)})
    for tissue, least in target.gap_min:
        if gap_fractions is None or target.scenario not in gap_fractions:
            raise RathealError(f"the tissue criterion gap {tissue} of {where} needs the gap "
                               "fractions of the run")
        daily = np.asarray(gap_fractions[target.scenario][tissue], dtype=float)
        value = float(np.interp(target.day, days[:daily.size], daily))
        checks.append({"target": where, "what": f"gap {tissue} fraction",
                       "required": f"≥ {least:g}", "simulated": value, "met": bool(value >= least)})
    return checks


def simulated_targets(
    thresholds: Mapping[str, float],
    scenarios: Sequence[Scenario],
    days: Sequence[float],
    settings: ModelSettings | None = None,
    simulator: str | Simulator = DEFAULT_SIMULATOR,
    kc_sd: float | None = None,
    jobs: int = 1,
) -> TargetSet:
    """Targets produced by the simulator itself with known thresholds (an identifiability check).

    Running :func:`run_calibration` on these targets shows which thresholds a set-up (scenarios,
    days, horizon, mesh) can identify, and how closely, before the real targets are used.

    Parameters
    ----------
    thresholds : mapping
        The "true" thresholds (fractions); missing ones keep ``settings.rules``.
    scenarios : sequence of Scenario
    days : sequence of float
        Target days (each ≤ ``settings.days``).
    settings : ModelSettings, optional
        Base settings (default ``ModelSettings(days=max(days))``).
    simulator : str or callable
        Default: the FE simulator.
    kc_sd : float, optional
        SD written into every target (None: no SD).
    jobs : int
        Scenarios simulated in parallel (loky workers; 1: in this process, one after the
        other). With ``jobs > 1`` the simulator must be importable by name in the workers.

    Returns
    -------
    TargetSet
    """
    from joblib import cpu_count

    from ratheal.training_data.loky_backend import run_loky

    base = settings if settings is not None else ModelSettings(days=int(math.ceil(max(days))))
    if max(days) > base.days:
        raise InputError(f"day {max(days):g} lies after the simulated {base.days} days")
    truth = design_settings(base, thresholds)
    workers = max(1, min(jobs, len(scenarios)))
    if workers == 1:
        simulate = resolve_simulator(simulator)
        curves = [simulate(scenario, truth).to_dict() for scenario in scenarios]
    else:
        name = simulator_name(simulator)
        tasks = [RunTask(str(i), scenario, truth, simulator, name, model_version(),
                         code_revision(), max(1, cpu_count() // workers))
                 for i, scenario in enumerate(scenarios)]
        records = {r["run_key"]: r for r in run_loky(tasks, workers, tasks[0].threads)}
        failed = [r for r in records.values() if r["status"] != DONE]
        if failed:
            raise RathealError(f"a run with the true thresholds failed: {failed[0]['error']}")
        curves = [records[str(i)]["result"] for i in range(len(scenarios))]
    rows = []
    for scenario, curve in zip(scenarios, curves, strict=True):
        for day in days:
            kc = float(np.interp(day, curve["days"], curve["kc_percent"]))
            rows.append({**scenario.to_dict(), "day": float(day), "kc_mean": kc,
                         "kc_sd": kc_sd})
    return TargetSet.from_rows(rows)


def default_calibration_store() -> Path:
    """``$RATHEAL_CALIBRATION_STORE`` if set, else ``./calibration_store`` (current folder)."""
    env = os.environ.get(CALIBRATION_STORE_ENV_VAR)
    return Path(env) if env else Path.cwd() / "calibration_store"


@dataclass(frozen=True)
class DesignScore:
    """One threshold design and how well it fits.

    Attributes
    ----------
    index : int
        0-based position in the Latin hypercube.
    thresholds : dict of str to float
        The four thresholds (fractions).
    status : str
        ``"done"`` (all runs stored and scored), ``"failed"`` (a run failed) or ``"pending"``.
    score, mad_percent, max_abs_percent, mean_abs_z : float
        See :func:`score_curves` (NaN unless ``status == "done"``).
    kc_sim, diff : list of float
        Simulated Kc and difference per target (empty unless done).
    run_keys : list of str
        One per target scenario.
    error : str
        First error of a failed design.
    criteria_met : bool
        Every interval target and tissue criterion holds (False unless done).
    checks : list of dict
        The pass/fail checks of :func:`score_curves`.
    """

    index: int
    thresholds: dict[str, float]
    status: str
    score: float = math.nan
    mad_percent: float = math.nan
    max_abs_percent: float = math.nan
    mean_abs_z: float = math.nan
    kc_sim: list[float] = field(default_factory=list)
    diff: list[float] = field(default_factory=list)
    run_keys: list[str] = field(default_factory=list)
    error: str = ""
    criteria_met: bool = False
    checks: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`run_calibration` found and wrote.

    Attributes
    ----------
    ranking : list of DesignScore
        Scored designs best first, then failed and pending ones (by index).
    targets : TargetSet
    settings : ModelSettings
        The base settings (thresholds of each design replace its four rule fields).
    info : dict
        Seed, ranges, counts, timings and provenance (written into ``best.json``).
    files : dict of str to Path
        ``ranking`` (CSV), ``best`` (JSON), ``designs`` (CSV).
    """

    ranking: list[DesignScore]
    targets: TargetSet
    settings: ModelSettings
    info: dict[str, Any]
    files: dict[str, Path]

    @property
    def best(self) -> DesignScore | None:
        """The best scored design, or None if none is scored."""
        first = self.ranking[0] if self.ranking else None
        return first if first is not None and first.status == DONE else None

    @property
    def failed(self) -> int:
        """Number of designs with a failed run."""
        return sum(1 for d in self.ranking if d.status == FAILED)


def _tag(targets: TargetSet, ranges: dict, n: int, seed: int, settings: ModelSettings,
         sim: str) -> str:
    payload = {"targets": [(t.scenario.to_dict(), t.day, t.kc_mean, t.kc_sd)
                           for t in targets.targets],
               "ranges": ranges, "n": n, "seed": seed, "settings": settings_hash(settings),
               "simulator": sim}
    digest = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:8]
    return f"lhs{n}-seed{seed}-{digest}"


def _check_simulator(simulator: str | Simulator) -> None:
    try:
        if simulator_name(simulator) == DEFAULT_SIMULATOR:
            real_simulator()
        else:
            resolve_simulator(simulator)
    except (ImportError, AttributeError, TypeError) as exc:
        raise RathealError(f"cannot load the simulator {simulator!r}: {exc}; nothing was run"
                           ) from None


def _execute(tasks: list[RunTask], backend: str, jobs: int, threads: int,
             scheduler: str | None) -> Iterator[dict[str, Any]]:
    if backend == "dask":
        from ratheal.training_data.dask_backend import run_dask

        return run_dask(tasks, jobs=jobs, threads=threads, scheduler=scheduler)
    from ratheal.training_data.loky_backend import run_loky

    return run_loky(tasks, jobs=jobs, threads=threads)


def run_calibration(
    targets: TargetSet,
    n_designs: int = 600,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    seed: int = DEFAULT_SEED,
    settings: ModelSettings | None = None,
    store_dir: str | os.PathLike[str] | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    simulator: str | Simulator = DEFAULT_SIMULATOR,
    *,
    retry_failed: bool = False,
    threads_per_worker: int | None = None,
    progress: bool = True,
    designs: Sequence[Mapping[str, float]] | None = None,
) -> CalibrationResult:
    """Simulate every threshold design for the target scenarios, score and rank the designs.

    Parameters
    ----------
    targets : TargetSet
        From :func:`~.targets.read_targets`.
    n_designs : int
        Size of the Latin hypercube (the paper used 600).
    designs : sequence of mapping, keyword-only, optional
        The designs to run instead of the hypercube (``{name: value}`` for every variable of
        ``ranges``), e.g. a hypercube followed by emulator proposals
        (:func:`ratheal.surrogate.calibration_search.run_guided_calibration`).
    ranges : mapping, optional
        ``{name: (low, high)}`` in fractions; missing names take :data:`DEFAULT_RANGES`; a range
        with low == high fixes the threshold.
    seed : int
        Seed of the hypercube.
    settings : ModelSettings, optional
        Base settings (mesh, days, every other rule setting); default ``ModelSettings()`` with
        ``days`` = the last target day. ``settings.days`` must reach the last target day.
    store_dir : path-like, optional
        Run store (``runs/``); default :func:`default_calibration_store`.
    out_dir : path-like, optional
        Where ``ranking.csv``, ``best.json`` and ``designs.csv`` go; default
        ``STORE/calibration/<tag>`` (the tag names size, seed and a hash of targets, ranges and
        settings).
    jobs, backend, scheduler, threads_per_worker, retry_failed, progress
        As for :func:`~.runner.run_design`.
    simulator : str or callable
        ``f(scenario, settings) -> HealingResult``; default the FE simulator.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        For invalid arguments (nothing is run or written).
    RathealError
        If the simulator cannot be loaded, the store is locked, or a worker died (finished runs
        are stored, and the ranking of what is stored is written; run again to resume).
    """
    from joblib import cpu_count

    from ratheal.training_data.calibration_output import rank, write_outputs

    t_start = time.perf_counter()
    if backend not in ("loky", "dask"):
        raise InputError(f"backend must be 'loky' or 'dask', got {backend!r}")
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise InputError(f"jobs must be an integer >= 1, got {jobs!r}")
    if scheduler is not None and backend != "dask":
        raise InputError("a scheduler address needs backend='dask'")
    bounds = check_ranges(ranges or {})
    base = settings if settings is not None else ModelSettings(days=max(1, targets.last_day))
    if base.days < targets.last_day:
        raise InputError(f"the simulations cover {base.days} days, but a target lies on day "
                         f"{targets.last_day}")
    if designs is None:
        designs = threshold_designs(n_designs, bounds, seed)
    designs = [dict(d) for d in designs]
    version = model_version()
    name = simulator_name(simulator)
    key_sim = None if name == DEFAULT_SIMULATOR else name
    scenarios = targets.scenarios
    keys = [[run_key(s, design_settings(base, d), version, key_sim) for s in scenarios]
            for d in designs]
    flat = [k for row in keys for k in row]
    if len(set(flat)) != len(flat):
        raise InputError("two designs are identical (round-off of a very narrow range?); "
                         "widen the ranges or use fewer designs")
    _check_simulator(simulator)
    store = RunStore(store_dir if store_dir is not None else default_calibration_store())
    tag = _tag(targets, bounds, n_designs, seed, base, name)
    if len(designs) != n_designs:
        tag += f"-plus{len(designs) - n_designs}"
    out = Path(out_dir) if out_dir is not None else store.root / "calibration" / tag
    revision = code_revision()
    ran = {DONE: 0, FAILED: 0}
    with store.lock():
        store.remove_stale_temporaries()
        stored = store.read_many(flat)
        todo = [(i, j) for i, row in enumerate(keys) for j, key in enumerate(row)
                if key not in stored or (retry_failed and stored[key]["status"] != DONE)]
        workers = max(1, min(jobs, len(todo)))
        threads = threads_per_worker or (1 if scheduler else max(1, cpu_count() // workers))
        tasks = [RunTask(keys[i][j], scenarios[j], design_settings(base, designs[i]), simulator,
                         name, version, revision, threads) for i, j in todo]
        bar = Progress(len(flat), skipped=len(flat) - len(tasks), label=f"calibrate {tag}",
                       enabled=progress)
        pending = {task.run_key for task in tasks}
        try:
            if tasks:
                with contextlib.closing(_execute(tasks, backend, workers, threads,
                                                 scheduler)) as results:
                    for record in results:
                        if record.get("run_key") not in pending:
                            raise RathealError(f"unexpected record {record.get('run_key')!r}")
                        pending.discard(record["run_key"])
                        store.write(record)
                        ran[DONE if record["status"] == DONE else FAILED] += 1
                        bar.update(record["status"])
        finally:
            bar.close()
            ranking = rank(targets, designs, keys, store.read_many(flat))
            info = {
                "tag": tag, "n_designs": n_designs, "seed": seed,
                "ranges": {k: list(v) for k, v in bounds.items()},
                "free_thresholds": [k for k in THRESHOLDS if bounds[k][0] < bounds[k][1]],
                "free_variables": [k for k in design_variables(bounds)
                                   if bounds[k][0] < bounds[k][1]],
                "designs_run": len(designs),
                "runs_total": len(flat), "runs_ran_done": ran[DONE],
                "runs_ran_failed": ran[FAILED], "runs_skipped": len(flat) - len(tasks),
                "wall_seconds": time.perf_counter() - t_start, "store": str(store.root),
                "simulator": name, "model_version": version, "code_revision": revision,
            }
            result = CalibrationResult(ranking, targets, base, info, {})
            files = write_outputs(result, out)
    return dataclasses.replace(result, files=files)
