"""Run tasks on local worker processes with joblib's loky backend."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from ratheal.fe_core.errors import RathealError
from ratheal.training_data.worker import RunTask, execute_task

__all__ = ["WorkerDiedError", "run_loky"]


class WorkerDiedError(RathealError):
    """A worker process died (killed, out of memory, crashed) while the grid was running."""


def run_loky(tasks: Sequence[RunTask], jobs: int, threads: int) -> Iterator[dict[str, Any]]:
    """Yield the run records of ``tasks`` as they finish, computed on ``jobs`` loky workers.

    Workers are started with the thread environment variables (OMP_NUM_THREADS, ...) set to
    ``threads`` (joblib's ``inner_max_num_threads``), so they are in place before a worker
    imports numpy. With ``jobs == 1`` the tasks run in this process, one after the other.

    Raises
    ------
    WorkerDiedError
        If a worker process dies; records already yielded are unaffected, the runs in flight are
        lost and the pool is shut down.
    """
    from joblib import Parallel, delayed, parallel_config
    from joblib.externals.loky.process_executor import BrokenProcessPool

    with parallel_config(backend="loky", inner_max_num_threads=threads):
        parallel = Parallel(
            n_jobs=jobs, return_as="generator_unordered", batch_size=1, pre_dispatch="n_jobs"
        )
        try:
            yield from parallel(delayed(execute_task)(task) for task in tasks)
        except BrokenProcessPool as exc:  # TerminatedWorkerError is a BrokenProcessPool
            raise WorkerDiedError(
                f"a worker process died ({type(exc).__name__}); the runs that were finished are "
                "stored, those in flight are lost: run the same command again to resume"
            ) from exc
