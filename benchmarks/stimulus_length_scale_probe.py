"""EXPERIMENT (not the product's model): does a length scale in the tissue rules remove the mesh
dependence of the healing simulation?

docs/HEALING.md ("Mesh dependence") traces the 7–12 % differences in Kc(t) between the default
and fine meshes to element-wise thresholds without a length scale: a finer mesh resolves higher
strain peaks, so tissues differentiate elsewhere. A common remedy in mechanoregulation models is
to apply the rules to stimuli averaged over a fixed neighbourhood. This probe does that without
touching the shipped model: for the duration of the run it wraps
``ratheal.fe_core.healing_loop.stimuli`` so that each healing-region element's εv and εd are
replaced by their volume-weighted mean over the healing elements whose centroids lie within
``--radius`` mm of its centroid (the raw element values are used for nothing else). Everything
else — thresholds, load, materials, meshes — is the default model, so the thresholds are *not*
recalibrated for the smoothed stimuli: the probe answers "does smoothing make the resolutions
agree?", not "is the smoothed model calibrated?".

Run: python benchmarks/stimulus_length_scale_probe.py [--radius 0 0.5 1.0]
     [--levels coarse default fine] [--kax 30] [--days 84] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from contextlib import contextmanager

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

import ratheal.fe_core.healing_loop as healing_loop
from ratheal.fe_core.scenario import Scenario
from ratheal.fe_core.settings import MeshSettings, ModelSettings


def averaging_matrix(centroids: np.ndarray, volumes: np.ndarray, radius_mm: float):
    """Row-normalised volume weights of the elements within ``radius_mm`` (CSR, n × n)."""
    pairs = cKDTree(centroids).query_pairs(radius_mm, output_type="ndarray")
    n = centroids.shape[0]
    rows = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    weights = sparse.csr_matrix((volumes[cols], (rows, cols)), shape=(n, n))
    return sparse.diags(1.0 / np.asarray(weights.sum(axis=1)).ravel()) @ weights


@contextmanager
def smoothed_stimuli(radius_mm: float):
    """Patch the healing loop so that the rules see neighbourhood-averaged stimuli."""
    if radius_mm <= 0:
        yield
        return
    original_init = healing_loop.HealingModel.__post_init__
    original_stimuli = healing_loop.stimuli
    state: dict[str, object] = {}

    def init(self) -> None:
        original_init(self)
        mesh = self.mesh
        centroids = mesh.nodes[mesh.elements[:, :4]].mean(axis=1)[self.healing]
        state["w"] = averaging_matrix(centroids, self.operator.volumes[self.healing], radius_mm)

    def stimuli(strain, rules):
        ev, ed = original_stimuli(strain, rules)
        w = state["w"]
        return w @ ev, w @ ed

    healing_loop.HealingModel.__post_init__ = init
    healing_loop.stimuli = stimuli
    try:
        yield
    finally:
        healing_loop.HealingModel.__post_init__ = original_init
        healing_loop.stimuli = original_stimuli


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    parser.add_argument("--levels", nargs="+", default=["default", "fine"])
    parser.add_argument("--bodyweight", type=float, default=400.0)
    parser.add_argument("--kax", type=float, nargs="+", default=[30.0])
    parser.add_argument("--gap", type=float, default=1.0)
    parser.add_argument("--days", type=int, default=84)
    parser.add_argument("--json", help="also write the curves to this JSON file")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    record: dict[str, dict[str, list[float]]] = {}
    for radius in args.radius:
        for kax in args.kax:
            curves = {}
            for level in args.levels:
                start = time.perf_counter()
                with smoothed_stimuli(radius):
                    result = healing_loop.simulate(
                        Scenario(args.bodyweight, kax, args.gap),
                        ModelSettings(mesh=MeshSettings(level), days=args.days))
                curves[level] = np.array(result.kc_percent)
                print(f"radius {radius:g} mm, Kax {kax:g}: {level:8s} "
                      f"{result.provenance['dofs']} DOFs {time.perf_counter() - start:.0f} s; "
                      "Kc at days 14/35/56/84: "
                      + " / ".join(f"{curves[level][d]:.1f}" for d in (14, 35, 56, 84)
                                   if d < len(curves[level])), flush=True)
                record[f"r{radius:g}_k{kax:g}_{level}"] = curves[level].tolist()
            for a, b in zip(args.levels, args.levels[1:], strict=False):
                diff = np.abs(curves[a] - curves[b])
                print(f"radius {radius:g} mm, Kax {kax:g}: largest |Kc({a}) - Kc({b})| = "
                      f"{diff.max():.2f} % of intact on day {int(np.argmax(diff))}", flush=True)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(record, handle)


if __name__ == "__main__":
    main()
