"""What the union/stall regime classifier costs a query: ``predict()`` with and without it.

One model is timed twice in the same process: as it is (with its classifier) and as a copy
without it (``dataclasses.replace(model, regime=None)``), so that the ratio with/without is
measured under the same machine load. Timed:

1. ``predict()`` of one scenario (warm): ``--single`` random scenarios of the validity range,
   each predicted with and without the classifier in alternation, ``--repeats`` rounds; the
   medians over all calls, and separately over the scenarios flagged near the boundary (where
   the outcome envelope is computed) and the others;
2. ``predict()`` of 10,000 random scenarios of the validity range at once, ``--repeats``
   alternating calls per side; medians;
3. ``load_model()`` of the two written to model files (what every ``ratheal predict`` process
   pays before its query), ``--loads`` alternating loads per side, the cache cleared before
   each; medians;
4. the whole ``ratheal predict --format json`` process of a scenario near the boundary on
   those files, ``--processes`` alternating runs per side; medians.

The model: ``--model STEM`` if it has a classifier; otherwise (the default: the shipped model,
which has none) a classifier is fitted on the shipped training tables and attached to the
model (what ``ratheal train --regime-classifier`` adds after its kernel choice, without its
leave-one-out figures, which a query does not use; ~1 min). ``--save STEM`` keeps that model
for later runs (``--model STEM``).

``--rev REV`` also measures the code of git revision REV (e.g. ``main``) and this tree, each in
a fresh process of its own (the revision from a temporary ``git worktree``, as
``predict_equivalence.py``), one after the other: the before/after figures of a change. Each
side fits its own classifier unless ``--model`` names files both can read.

Usage::

    python benchmarks/bench_regime_predict.py [--model STEM] [--save STEM] [--single 200]
        [--repeats 5] [--loads 30] [--processes 10] [--rev REV] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling modules (benchmarks/)
from _common import finish, run_conditions  # noqa: E402

BATCH_SCENARIOS = 10_000
#: The CLI query timed as a process: a scenario near the union/stall boundary of the shipped
#: data (p_union about 0.64).
CLI_ARGS = ["predict", "--bodyweight", "475", "--kax", "30", "--gap", "1", "--format", "json"]
#: The console entry point in a fresh process (the ``ratheal`` on its ``sys.path``).
DRIVER = ("import sys; from ratheal.cli.app import main; sys.argv = ['ratheal', *sys.argv[1:]]; "
          "main()")


def scenarios(n: int, seed: int) -> np.ndarray:
    """``n`` random scenarios of the paper's validity range (log-uniform Kax), shape (n, 3)."""
    from ratheal.fe_core.scenario import VALIDITY_RANGE

    rng = np.random.default_rng(seed)
    (bw_lo, bw_hi), (k_lo, k_hi), (g_lo, g_hi) = (
        VALIDITY_RANGE[k] for k in ("bodyweight_g", "kax_n_per_mm", "gap_mm"))
    return np.column_stack([rng.uniform(bw_lo, bw_hi, n),
                            np.exp(rng.uniform(np.log(k_lo), np.log(k_hi), n)),
                            rng.uniform(g_lo, g_hi, n)])


def model_with_classifier(stem: str | None) -> tuple[Any, str]:
    """The model of ``stem`` (None: the shipped one) with a regime classifier, and how it got
    it."""
    from ratheal.surrogate.query.artifact import load_model
    from ratheal.surrogate.query.transforms import feature_matrix, scale_features
    from ratheal.surrogate.training.regime_classifier import fit_regime_classifier
    from ratheal.surrogate.training.table import curve_table, default_training_tables

    model = load_model(stem)
    if model.regime is not None:
        return model, f"the classifier of {model.path}"
    data = curve_table(default_training_tables(), require_fit=True)
    x = scale_features(feature_matrix(data.inputs, model.input_features), model.feature_bounds)
    start = time.perf_counter()
    regime, meta = fit_regime_classifier(x, model.days, np.stack(data.kc), data.params,
                                         loo=False)
    if regime is None:
        raise SystemExit(f"no classifier: {meta.get('skipped')}")
    fitted = dataclasses.replace(model, regime=regime,
                                 metadata={**model.metadata, "regime": meta})
    return fitted, (f"a classifier fitted on the {len(data)} shipped training runs "
                    f"({time.perf_counter() - start:.0f} s) attached to {model.path}")


def _single_times(models: dict[str, Any], x: np.ndarray, repeats: int
                  ) -> dict[str, list[list[float]]]:
    """Seconds per single-scenario call, per side: ``times[side][scenario]`` over rounds."""
    from ratheal.surrogate import predict

    times: dict[str, list[list[float]]] = {side: [[] for _ in x] for side in models}
    for _ in range(repeats):
        for i, row in enumerate(x):
            bw, kax, gap = (float(v) for v in row)
            for side, model in models.items():
                start = time.perf_counter()
                predict(bw, kax, gap, model=model)
                times[side][i].append(time.perf_counter() - start)
    return times


def _batch_times(models: dict[str, Any], x: np.ndarray, repeats: int) -> dict[str, list[float]]:
    from ratheal.surrogate import predict

    times: dict[str, list[float]] = {side: [] for side in models}
    for _ in range(repeats):
        for side, model in models.items():
            start = time.perf_counter()
            predict(x[:, 0], x[:, 1], x[:, 2], model=model)
            times[side].append(time.perf_counter() - start)
    return times


def _file_times(models: dict[str, Any], loads: int, processes: int) -> dict[str, Any]:
    """Median ms of ``load_model()`` and of a ``ratheal predict`` process on each side written
    to files, and the files' sizes."""
    from ratheal.surrogate.query.artifact import clear_cache, load_model, save_model

    with tempfile.TemporaryDirectory(prefix="ratheal-regime-bench-") as tmp:
        stems = {side: Path(tmp) / side for side in models}
        for side, model in models.items():
            save_model(model, stems[side])
        times: dict[str, list[float]] = {side: [] for side in models}
        for _ in range(loads):
            for side, stem in stems.items():
                clear_cache()
                start = time.perf_counter()
                load_model(stem)
                times[side].append(time.perf_counter() - start)
        runs: dict[str, list[float]] = {side: [] for side in models}
        for i in range(processes + 1):  # the first round warms the file cache
            for side, stem in stems.items():
                start = time.perf_counter()
                subprocess.run([sys.executable, "-c", DRIVER, *CLI_ARGS, "--model", str(stem)],
                               check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                if i:
                    runs[side].append(time.perf_counter() - start)
        size = {side: stem.with_name(stem.name + ".npz").stat().st_size
                for side, stem in stems.items()}
    clear_cache()
    med = {side: 1e3 * statistics.median(t) for side, t in times.items()}
    proc = {side: 1e3 * statistics.median(t) for side, t in runs.items()}
    return {"load_model": {"with_ms": med["with"], "without_ms": med["without"],
                           "ratio": med["with"] / med["without"],
                           "npz_bytes_with": size["with"], "npz_bytes_without": size["without"],
                           "loads_per_side": loads},
            "cli_process": {"with_ms": proc["with"], "without_ms": proc["without"],
                            "extra_ms": proc["with"] - proc["without"],
                            "ratio": proc["with"] / proc["without"], "args": CLI_ARGS,
                            "runs_per_side": processes}}


def _medians(times: dict[str, list[list[float]]], rows: np.ndarray) -> dict[str, Any]:
    """Median ms of the calls of scenarios ``rows``, per side, and the ratio with/without."""
    if not rows.size:
        return {"n_scenarios": 0}
    med = {side: 1e3 * statistics.median(t for i in rows for t in per[i])
           for side, per in times.items()}
    return {"n_scenarios": int(rows.size), "with_ms": med["with"], "without_ms": med["without"],
            "extra_ms": med["with"] - med["without"], "ratio": med["with"] / med["without"]}


def measure(model: Any, n_single: int, repeats: int, loads: int, processes: int
            ) -> dict[str, Any]:
    """The figures of the module docstring for ``model`` (which has a classifier)."""
    from ratheal.surrogate import predict

    models = {"with": model, "without": dataclasses.replace(model, regime=None)}
    single = scenarios(n_single, seed=21)
    batch = scenarios(BATCH_SCENARIOS, seed=22)
    for side in models.values():  # warm up: caches, lazy imports
        predict(400.0, 50.0, 1.0, model=side)
        predict(batch[:, 0], batch[:, 1], batch[:, 2], model=side)
    near = np.asarray(predict(single[:, 0], single[:, 1], single[:, 2], model=model)
                      .near_boundary, dtype=bool)
    times = _single_times(models, single, repeats)
    everything = np.arange(n_single)
    batch_times = _batch_times(models, batch, repeats)
    batch_med = {side: statistics.median(t) for side, t in batch_times.items()}
    batch_near = np.asarray(predict(batch[:, 0], batch[:, 1], batch[:, 2], model=model)
                            .near_boundary, dtype=bool)
    return {
        "single": {"all": _medians(times, everything),
                   "near_boundary": _medians(times, everything[near]),
                   "away_from_boundary": _medians(times, everything[~near]),
                   "calls_per_side": n_single * repeats},
        "batch_10k": {"with_s": batch_med["with"], "without_s": batch_med["without"],
                      "ratio": batch_med["with"] / batch_med["without"],
                      "share_near_boundary": float(batch_near.mean()),
                      "calls_per_side": repeats},
        **_file_times(models, loads, processes),
    }


def _print(figures: dict[str, Any]) -> None:
    print(f"model: {figures['model']}")
    print("predict() medians, with / without the classifier (same process, alternating):")
    for key, label in (("all", "one scenario"), ("near_boundary", "  near the boundary"),
                       ("away_from_boundary", "  away from it")):
        f = figures["single"][key]
        if not f["n_scenarios"]:
            print(f"  {label:<22} (no scenario)")
            continue
        print(f"  {label:<22} {f['with_ms']:7.3f} ms / {f['without_ms']:7.3f} ms  "
              f"({f['extra_ms']:+.3f} ms, ratio {f['ratio']:.2f}; {f['n_scenarios']} scenarios)")
    b = figures["batch_10k"]
    print(f"  {'10,000 scenarios':<22} {b['with_s']:7.3f} s  / {b['without_s']:7.3f} s   "
          f"(ratio {b['ratio']:.2f}; {100 * b['share_near_boundary']:.0f} % near the boundary)")
    load = figures["load_model"]
    print(f"  {'load_model()':<22} {load['with_ms']:7.3f} ms / {load['without_ms']:7.3f} ms  "
          f"(ratio {load['ratio']:.2f}; .npz {load['npz_bytes_with'] / 1e6:.2f} / "
          f"{load['npz_bytes_without'] / 1e6:.2f} MB)")
    cli = figures["cli_process"]
    print(f"  {'ratheal predict process':<22} {cli['with_ms']:7.1f} ms / "
          f"{cli['without_ms']:7.1f} ms  ({cli['extra_ms']:+.1f} ms, ratio "
          f"{cli['ratio']:.2f}; near the boundary)")


def timings(out_path: str, stem: str, single: str, repeats: str, loads: str,
            processes: str) -> None:
    """:func:`measure` with the ``ratheal`` on ``sys.path`` (a revision's or this tree's),
    written to ``out_path`` as JSON (``stem`` empty: fit the classifier)."""
    model, how = model_with_classifier(stem or None)
    figures = {"model": how, **measure(model, int(single), int(repeats), int(loads),
                                       int(processes)), **run_conditions()}
    Path(out_path).write_text(json.dumps(figures))


def compare(rev: str, stem: str | None, single: int, repeats: int, loads: int,
            processes: int) -> dict[str, Any]:
    """The figures of revision ``rev`` and of this tree, each measured in a fresh process."""
    from predict_equivalence import REPO, revision_package, run_at_revision

    sides: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="ratheal-regime-bench-") as tmp, \
            revision_package(rev, Path(tmp)) as old_pkg:
        tree_pkg = Path(tmp) / "tree_pkg" / "ratheal"
        tree_pkg.mkdir(parents=True)
        for name in ("fe_core", "surrogate", "cli", "training_data"):
            (tree_pkg / name).symlink_to(REPO / name)
        for side, pkg in ((rev, old_pkg), ("this tree", tree_pkg.parent)):
            out = Path(tmp) / "figures.json"
            run_at_revision(pkg, __file__, "timings", str(out), stem or "", str(single),
                            str(repeats), str(loads), str(processes))
            sides[side] = json.loads(out.read_text())
    return sides


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print the figures, and return them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model stem (default: the shipped one)")
    parser.add_argument("--save", default=None, help="write the model with its classifier here")
    parser.add_argument("--single", type=int, default=200, help="single-scenario scenarios")
    parser.add_argument("--repeats", type=int, default=5, help="rounds (single) and batch calls")
    parser.add_argument("--loads", type=int, default=30, help="model loads per side")
    parser.add_argument("--processes", type=int, default=10,
                        help="ratheal predict processes per side")
    parser.add_argument("--rev", default=None,
                        help="also measure this git revision (before/after, fresh processes)")
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    if args.rev:
        sides = compare(args.rev, args.model, args.single, args.repeats, args.loads,
                        args.processes)
        for side, figures in sides.items():
            print(f"== {side}")
            _print(figures)
        return finish({"sides": sides, **run_conditions()}, args.json, "at the end")
    model, how = model_with_classifier(args.model)
    if args.save:
        from ratheal.surrogate.query.artifact import save_model

        save_model(model, args.save)
    figures = {"model": how, **measure(model, args.single, args.repeats, args.loads,
                                       args.processes), **run_conditions()}
    _print(figures)
    return finish(figures, args.json, "at the end")


if __name__ == "__main__":
    main()
