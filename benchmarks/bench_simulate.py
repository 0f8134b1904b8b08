"""Speed of a full healing simulation, in seconds and in solve-equivalents.

Solve-equivalents = the simulation's wall time / the wall time of one cold solve (symbolic
analysis + numeric factorization + substitution, fresh solver) of the day-0 physiological
system (with the fixator) by the default linear solver at the same mesh — measured in the same
run, interleaved with the simulations, so machine noise hits both alike. Medians over repeats.
Also prints where the time of the last simulation went.

Run: python benchmarks/bench_simulate.py [--resolution default] [--days 84] [--repeats 3]
         [--model-version V]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np

from ratheal.fe_core.bending import PROXIMAL
from ratheal.fe_core.fixator import add_block, fixator_block
from ratheal.fe_core.healing_loop import HealingModel, simulate
from ratheal.fe_core.loads import physiological_load
from ratheal.fe_core.model_versions import model_version_settings
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import MeshSettings, ModelSettings
from ratheal.fe_core.solver import make_solver


def day0_physiological_system(model: HealingModel, offset_mm: float):
    """Matrix (with the fixator block) and right-hand side of the day-0 physiological system."""
    n_heal = int(model.healing.sum())
    youngs, poisson = model.properties(np.zeros(n_heal), np.zeros(n_heal))
    matrix = model.operator.matrix(youngs, poisson)
    block = fixator_block(model.settings.fixator, offset_mm, model.space, model.attach_x_mm)
    add_block(matrix, block.dofs, block.stiffness)
    rhs = physiological_load(model.space, model.scenario.bodyweight_g, model.settings.load)
    return matrix, rhs


def cold_solve_seconds(model: HealingModel, offset_mm: float) -> float:
    """Time of one cold solve of the day-0 physiological system."""
    matrix, rhs = day0_physiological_system(model, offset_mm)
    make_solver(model.settings.numerics.linear_solver)  # library lookup outside the timing
    start = time.perf_counter()
    solver = make_solver(model.settings.numerics.linear_solver)
    solver.factorize(matrix)
    u = solver.solve(rhs)
    seconds = time.perf_counter() - start
    assert np.isfinite(u[model.space.reference_dofs(PROXIMAL)]).all()
    return seconds


def simulation_args(description: str, repeats: int) -> tuple[argparse.Namespace, ModelSettings]:
    """Read ``--resolution``, ``--days`` and ``--repeats`` (default ``repeats``), silence the FE
    model's warnings, and return the arguments and the model settings they make."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--days", type=int, default=84)
    parser.add_argument("--repeats", type=int, default=repeats)
    parser.add_argument("--model-version", default=None,
                        help="FE model version (default: the current one)")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    settings = model_version_settings(args.model_version)
    return args, settings.replace(mesh=MeshSettings(args.resolution), days=args.days)


def main() -> None:
    args, settings = simulation_args(__doc__, repeats=3)
    scenario = Scenario(400.0, 30.0, 1.0)
    model = HealingModel(scenario, settings)
    offset = model.match_fixator().offset_mm
    walls, colds, result = [], [], None
    for _ in range(args.repeats):
        colds.append(cold_solve_seconds(model, offset))
        start = time.perf_counter()
        result = simulate(scenario, settings)
        walls.append(time.perf_counter() - start)
        colds.append(cold_solve_seconds(model, offset))
    wall, cold = statistics.median(walls), statistics.median(colds)
    p = result.provenance
    print(f"model version {p['model_version']}; scenario 400 g, 30 N/mm, 1 mm; "
          f"resolution {args.resolution}; {p['dofs']} DOFs; "
          f"{args.days} days; {args.repeats} repeats")
    print(f"simulation wall time   median {wall:7.1f} s   (all: "
          f"{', '.join(f'{w:.1f}' for w in walls)})")
    print(f"cold solve, day 0      median {cold:7.3f} s   (all: "
          f"{', '.join(f'{c:.3f}' for c in colds)})")
    print(f"solve-equivalents      {wall / cold:7.1f}")
    print(f"factorizations         {p['factorizations']}; CG iterations "
          f"{sum(p['cg_iterations'])}")
    print("time of the last simulation by stage (s):")
    for stage, seconds in p["timings_seconds"].items():
        print(f"  {stage:18s} {seconds:7.2f}")


if __name__ == "__main__":
    main()
