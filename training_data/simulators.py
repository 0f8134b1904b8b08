"""Which simulator the runner calls, named by an importable dotted path so it pickles to workers.

A simulator is any callable ``f(scenario: Scenario, settings: ModelSettings) -> HealingResult``.
The runner passes it to loky or dask workers either as an object importable by reference or as
a name ``"package.module:attribute"`` that each worker imports itself.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from ratheal.fe_core.result import HealingResult
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import ModelSettings

__all__ = [
    "Simulator",
    "DEFAULT_SIMULATOR",
    "fe_simulate",
    "real_simulator",
    "real_simulator_available",
    "resolve_simulator",
    "simulator_name",
]

#: The callable type the runner expects.
Simulator = Callable[[Scenario, ModelSettings], HealingResult]

#: The FE simulator, by name (the default of :func:`~ratheal.training_data.runner.run_design`).
DEFAULT_SIMULATOR = "ratheal.training_data.simulators:fe_simulate"


def real_simulator() -> Simulator:
    """The FE healing simulation, ``ratheal.fe_core.simulate``, imported now.

    Raises
    ------
    ImportError
        If the simulator or one of its libraries cannot be imported.
    """
    from ratheal.fe_core.healing_loop import simulate

    return simulate


def real_simulator_available() -> bool:
    """Whether the FE simulator can be imported in this environment."""
    try:
        real_simulator()
    except ImportError:
        return False
    return True


def fe_simulate(scenario: Scenario, settings: ModelSettings) -> HealingResult:
    """Run the FE healing simulation (imported on first use, so that naming it is cheap)."""
    return real_simulator()(scenario, settings)


def resolve_simulator(spec: str | Simulator) -> Simulator:
    """Turn a simulator name ``"module:attribute"`` (or ``"module.attribute"``) into the callable;
    return a callable unchanged.

    Raises
    ------
    ImportError, AttributeError
        If the name does not resolve.
    TypeError
        If it resolves to something that is not callable.
    """
    if not isinstance(spec, str):
        if not callable(spec):
            raise TypeError(f"simulator must be callable or a dotted name, got {spec!r}")
        return spec
    module_name, sep, attribute = spec.partition(":")
    if not sep:
        module_name, _, attribute = spec.rpartition(".")
    if not module_name or not attribute:
        raise ImportError(f"simulator name must look like 'package.module:function', got {spec!r}")
    found = importlib.import_module(module_name)
    for part in attribute.split("."):
        found = getattr(found, part)
    if not callable(found):
        raise TypeError(f"{spec} is not callable")
    return found


def simulator_name(spec: str | Simulator) -> str:
    """Stable name of a simulator: the given name, or ``module:qualname`` of the callable
    (of its class for a callable object)."""
    if isinstance(spec, str):
        return spec if ":" in spec else ":".join(spec.rsplit(".", 1))
    target = spec if hasattr(spec, "__qualname__") else type(spec)
    return f"{target.__module__}:{target.__qualname__}"
