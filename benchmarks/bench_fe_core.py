"""Speed of the FE core at one resolution: full assembly, moduli update, one solve.

Medians over repeated runs in one process; the update/assembly ratio is measured in the same
run, so machine noise affects both alike.

Run: python benchmarks/bench_fe_core.py [--resolution default] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from ratheal.fe_core.bending import bending_loads, cantilever_space
from ratheal.fe_core.geometry import healing_geometry
from ratheal.fe_core.mesh import CORTEX, build_mesh, layout_for
from ratheal.fe_core.operator import ElasticityOperator
from ratheal.fe_core.solver import make_solver


def timed(function, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--solver", default="auto")
    args = parser.parse_args()
    mesh = build_mesh(healing_geometry(1.0), layout_for(args.resolution))
    space = cantilever_space(mesh)
    t_mesh, _ = timed(lambda: build_mesh(healing_geometry(1.0), layout_for(args.resolution)),
                      args.repeats)
    t_assembly, op = timed(lambda: ElasticityOperator(mesh, space), args.repeats)
    rng = np.random.default_rng(0)
    youngs = np.where(mesh.region == CORTEX, 15_750.0, rng.uniform(1, 1000, mesh.n_elements))
    poisson = np.where(mesh.region == CORTEX, 0.3, rng.uniform(0.3, 0.49, mesh.n_elements))
    t_update, matrix = timed(lambda: op.matrix(youngs, poisson), max(args.repeats, 20))
    rhs = bending_loads(space, ("x",))[:, 0]

    def cold_solve():
        solver = make_solver(args.solver)
        solver.factorize(matrix)
        return solver.solve(rhs)

    t_solve, _ = timed(cold_solve, args.repeats)
    print(f"healing mesh, resolution {args.resolution}: {space.n_reduced} DOFs, "
          f"{mesh.n_elements} elements, {op.nnz} stored entries")
    print(f"mesh generation     {t_mesh * 1e3:9.1f} ms (median of {args.repeats})")
    print(f"full assembly       {t_assembly * 1e3:9.1f} ms")
    print(f"moduli update       {t_update * 1e3:9.1f} ms")
    print(f"cold solve          {t_solve * 1e3:9.1f} ms ({make_solver(args.solver).name})")
    print(f"assembly / update   {t_assembly / t_update:9.1f} x")


if __name__ == "__main__":
    main()
