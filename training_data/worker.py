"""What a worker process does for one run: pin threads, simulate, time, catch the error.

:func:`execute_task` is the function shipped to loky and dask workers. It never raises for a
failing simulation: the failure comes back as a record with ``status="failed"`` and the error,
so one bad scenario does not stop the grid.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from ratheal.fe_core.result import HealingResult
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import ModelSettings, settings_hash, settings_to_dict
from ratheal.training_data.provenance import library_versions
from ratheal.training_data.simulators import Simulator, resolve_simulator

__all__ = [
    "DONE",
    "FAILED",
    "RECORD_SCHEMA",
    "THREAD_ENV_VARS",
    "RunTask",
    "base_record",
    "execute_task",
    "thread_env",
]

#: Version of the run-record layout (see docs/DATA.md).
RECORD_SCHEMA = 1
#: Status of a run that finished with a result, and of one that raised.
DONE = "done"
FAILED = "failed"
#: Environment variables that cap the math libraries' thread pools; they must be set before a
#: process imports numpy, so they are set when workers are started.
THREAD_ENV_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)


def thread_env(threads: int) -> dict[str, str]:
    """The environment that caps every math library at ``threads`` threads."""
    return {name: str(threads) for name in THREAD_ENV_VARS}


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable).

    Attributes
    ----------
    run_key : str
        The run's key in the store (:func:`~.provenance.run_key` of scenario, settings and
        model version).
    scenario : Scenario
        The scenario to simulate.
    settings : ModelSettings
        The FE settings to simulate it with.
    simulator : str or callable
        Dotted name (resolved in the worker) or a callable importable by reference.
    simulator_name : str
    model_version : str
    code_revision : str
        Revision of the code that launched the run.
    threads : int
        Math-library threads allowed in the worker.
    """

    run_key: str
    scenario: Scenario
    settings: ModelSettings
    simulator: str | Simulator
    simulator_name: str
    model_version: str
    code_revision: str
    threads: int = 1


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _check_result(result: Any) -> dict[str, Any]:
    data = result.to_dict() if isinstance(result, HealingResult) else result
    if not isinstance(data, dict):
        raise TypeError(f"simulator returned {type(result).__name__}, not a HealingResult")
    days, kc = data.get("days"), data.get("kc_percent")
    if not isinstance(days, list) or not isinstance(kc, list) or len(days) != len(kc) or not kc:
        raise ValueError("simulator returned days and kc_percent of different or zero length")
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in kc):
        raise ValueError("simulator returned a non-finite Kc value")
    return data


def base_record(task: RunTask) -> dict[str, Any]:
    """The record of ``task`` before it runs: ``status="failed"``, no result, no error yet."""
    return {
        "schema": RECORD_SCHEMA,
        "run_key": task.run_key,
        "status": FAILED,
        "error": None,
        "traceback": None,
        "scenario": task.scenario.to_dict(),
        "settings_hash": settings_hash(task.settings),
        "settings": settings_to_dict(task.settings),
        "model_version": task.model_version,
        "simulator": task.simulator_name,
        "code_revision": task.code_revision,
        "versions": {},
        "host": None,
        "worker_pid": None,
        "threads": task.threads,
        "started_utc": None,
        "finished_utc": None,
        "wall_seconds": None,
        "result": None,
    }


def execute_task(task: RunTask) -> dict[str, Any]:
    """Run one simulation and return its run record (a JSON-ready dict).

    The math libraries are capped at ``task.threads`` threads for the duration of the run
    (:func:`threadpoolctl.threadpool_limits`), on top of the thread environment variables the
    runner sets when it starts workers. Exceptions of the simulator are caught and recorded.

    Returns
    -------
    dict
        ``status`` ``"done"`` with ``result`` (``HealingResult.to_dict()``), or ``"failed"`` with
        ``error`` and ``traceback``; plus the key, inputs, settings and provenance.
    """
    from threadpoolctl import threadpool_limits

    record = base_record(task)
    record.update(
        versions=library_versions(),
        host=socket.gethostname(),
        worker_pid=os.getpid(),
        started_utc=_now(),
    )
    t_start = time.perf_counter()
    try:
        with threadpool_limits(limits=task.threads):
            simulate = resolve_simulator(task.simulator)
            result = simulate(task.scenario, task.settings)
            record["result"] = _check_result(result)
        record["status"] = DONE
    except Exception as exc:  # noqa: BLE001 - a failing run is data, not a crash of the grid
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc()[-4000:]
    record["wall_seconds"] = time.perf_counter() - t_start
    record["finished_utc"] = _now()
    return record
