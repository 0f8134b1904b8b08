"""Reusing a day-old factorization (PCG) against a fresh factorization every day.

Runs the same scenario twice in one process: with ``refactor_after_applications = 0`` (the
default, a fresh factorization a day) and with a positive threshold (the factor is kept while
PCG converges cheaply). Prints wall times, factorizations, CG iterations and the largest
daily Kc difference.

Run: python benchmarks/bench_refactor.py [--kax 102] [--days 84] [--threshold 12]
         [--model-version V] [--resolution coarse|default|fine]
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import replace

import numpy as np

from ratheal.fe_core.healing_loop import simulate
from ratheal.fe_core.model_versions import model_version_settings
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import MeshSettings, NumericsSettings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--bodyweight", type=float, default=400.0)
    parser.add_argument("--kax", type=float, default=102.0)
    parser.add_argument("--gap", type=float, default=1.0)
    parser.add_argument("--days", type=int, default=84)
    parser.add_argument("--resolution", default="default")
    parser.add_argument("--threshold", type=int, default=12,
                        help="refactor_after_applications of the reusing run")
    parser.add_argument("--model-version", default=None,
                        help="FE model version (default: the current one)")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    scenario = Scenario(args.bodyweight, args.kax, args.gap)
    curves = {}
    for threshold in (0, args.threshold):
        settings = replace(model_version_settings(args.model_version),
                           mesh=MeshSettings(args.resolution), days=args.days,
                           numerics=NumericsSettings(refactor_after_applications=threshold))
        start = time.perf_counter()
        result = simulate(scenario, settings)
        wall = time.perf_counter() - start
        p = result.provenance
        curves[threshold] = np.asarray(result.kc_percent)
        print(f"refactor_after_applications={threshold:3d}: wall {wall:7.1f} s, solves "
              f"{p['timings_seconds']['solves']:7.1f} s, factorizations {p['factorizations']}, "
              f"CG iterations {sum(p['cg_iterations'])}")
    diff = np.abs(curves[0] - curves[args.threshold]).max()
    print(f"largest daily |Kc difference|: {diff:.4f} % of intact")


if __name__ == "__main__":
    main()
