"""Options that several commands take together, declared once as a dataclass (an option group).

A group is a frozen dataclass whose fields are annotated as a command's parameters are
(``Annotated[type, typer.Option(...)]``, with a default). ``@option_group("name", Group)`` on a
command puts the group's options into the command's ``--help`` and parsing where its parameter
``name`` stands, and calls the command with one ``Group`` of their values; the command asks the
group what they mean (:meth:`ScenarioOptions.values`: the checked scenario). Typer has no
grouping of its own: the decorator writes the signature that typer reads.

This module imports typer and nothing heavy, like :mod:`ratheal.cli.options`.
"""

import dataclasses
import functools
import inspect
from collections.abc import Callable
from typing import Annotated, Any, TypeVar, get_type_hints

import typer

from ratheal.cli.inputs import check_parallel, scenario_values
from ratheal.cli.options import BackendOpt, BodyweightOpt, GapOpt, KaxOpt, SchedulerOpt

__all__ = ["option_group", "ScenarioOptions", "ParallelOptions"]

Command = TypeVar("Command", bound=Callable[..., Any])


def option_group(name: str, group: type) -> Callable[[Command], Command]:
    """Replace the command parameter ``name`` by the options of the dataclass ``group``.

    Parameters
    ----------
    name : str
        The command's parameter that receives the group (annotated with ``group``).
    group : type
        A dataclass whose fields are ``Annotated[..., typer.Option(...)]`` with defaults.

    Returns
    -------
    callable
        A decorator: the command it returns takes the group's options as keywords (in the
        place of ``name``, in the order of the fields) and every other parameter as before.
    """
    fields = dataclasses.fields(group)
    field_hints = get_type_hints(group, include_extras=True)

    def decorate(command: Command) -> Command:
        hints = get_type_hints(command, include_extras=True)
        if name not in inspect.signature(command).parameters:
            raise TypeError(f"{command.__name__} has no parameter {name!r} for {group.__name__}")
        params: list[inspect.Parameter] = []
        for param in inspect.signature(command).parameters.values():
            if param.name == name:
                params += [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY,
                                             default=f.default, annotation=field_hints[f.name])
                           for f in fields]
            else:
                params.append(param.replace(kind=inspect.Parameter.KEYWORD_ONLY,
                                            annotation=hints.get(param.name, param.annotation)))

        @functools.wraps(command)
        def grouped(**values: Any) -> Any:
            options = group(**{f.name: values.pop(f.name) for f in fields})
            return command(**values, **{name: options})

        grouped.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
            params, return_annotation=hints.get("return", inspect.Signature.empty))
        grouped.__annotations__ = {p.name: p.annotation for p in params}
        return grouped  # type: ignore[return-value]

    return decorate


@dataclasses.dataclass(frozen=True)
class ScenarioOptions:
    """``--bodyweight``, ``--kax`` and ``--gap``: one scenario, as text until :meth:`values`.

    Attributes
    ----------
    bodyweight, kax, gap : str or None
        The options' text (None where not given).
    """

    bodyweight: BodyweightOpt = None
    kax: KaxOpt = None
    gap: GapOpt = None

    def values(self) -> tuple[float, float, float]:
        """(bodyweight g, Kax N/mm, gap mm), each required and > 0.

        Raises
        ------
        InputError
            Naming the option that is missing or not a number > 0.
        """
        return scenario_values(self.bodyweight, self.kax, self.gap)


@dataclasses.dataclass(frozen=True)
class ParallelOptions:
    """``--jobs``, ``--backend`` and ``--scheduler``: where the FE runs of a batch run.

    Attributes
    ----------
    jobs : int or None
        Worker processes (None: the number of cores).
    backend : {"loky", "dask"}
    scheduler : str or None
        Address of a dask scheduler (None: a LocalCluster of ``jobs`` processes).
    """

    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j",
        help="Worker processes (default: the number of cores; with --scheduler the "
             "cluster's size rules).")] = None
    backend: BackendOpt = "loky"
    scheduler: SchedulerOpt = None

    def check(self) -> None:
        """Raise :class:`InputError` for ``--scheduler`` without ``--backend dask`` or
        ``--jobs`` < 1 (before anything runs)."""
        check_parallel(self.backend, self.scheduler, self.jobs)

    def run_options(self, *, retry_failed: bool, quiet: bool) -> dict[str, Any]:
        """The :class:`~ratheal.training_data.batch.RunOptions` of these options (``jobs``
        resolved to the number of cores when not given), with ``retry_failed`` and the
        progress bar unless ``quiet``."""
        from joblib import cpu_count

        self.check()
        return {"jobs": self.jobs if self.jobs is not None else cpu_count(),
                "backend": self.backend, "scheduler": self.scheduler,
                "retry_failed": retry_failed, "progress": not quiet}
