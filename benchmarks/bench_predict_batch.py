"""Speed of ``predict()`` on 1, 100 and 10,000 scenarios: this tree against a git revision.

Each side runs in its own fresh process (the revision from a temporary ``git worktree``, see
``predict_equivalence.py``), warms up, and times ``predict()`` with the shipped model: one
scenario (``--single`` calls, each a new scenario), 100 and 10,000 scenarios (``--repeats``
batches, each of new scenarios, about half outside the validity range). Figures are medians;
the ratio is revision / this tree, so > 1 means this tree is faster. The sides alternate
``--rounds`` times, and the load average is printed with each figure, because the machine may
be shared.

Usage::

    python benchmarks/bench_predict_batch.py [--rev main] [--repeats 5] [--single 300]
        [--rounds 2] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from predict_equivalence import REPO, revision_package, run_at_revision, scenarios  # noqa: E402

SIZES = (1, 100, 10_000)
MODEL = str(REPO / "surrogate" / "models" / "surrogate")


def timings(out_path: str, repeats: int | str, single: int | str, model: str) -> None:
    """Median seconds of ``predict()`` per batch size, written to ``out_path`` as JSON."""
    # The package's own export, there in every layout of surrogate/: a module path that the
    # revision's tree lacks would be found in this tree by the editable install's finder.
    from ratheal.surrogate import predict

    repeats, single = int(repeats), int(single)
    predict(400.0, 50.0, 1.0, model=model)  # load and warm up
    x = scenarios(10_000, seed=11)
    predict(x[:, 0], x[:, 1], x[:, 2], model=model)
    result: dict[str, float] = {}
    for size in SIZES:
        times = []
        count = single if size == 1 else repeats
        for i in range(count):
            batch = scenarios(size, seed=100 + i)
            args = (tuple(float(v) for v in batch[0]) if size == 1
                    else (batch[:, 0], batch[:, 1], batch[:, 2]))
            start = time.perf_counter()
            predict(*args, model=model)
            times.append(time.perf_counter() - start)
        result[str(size)] = statistics.median(times)
    result["load_1min"] = os.getloadavg()[0]
    Path(out_path).write_text(json.dumps(result))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rev", default="main", help="git revision to compare with")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--single", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    runs: dict[str, list[dict[str, float]]] = {"revision": [], "tree": []}
    with tempfile.TemporaryDirectory(prefix="ratheal-bench-") as tmp, \
            revision_package(args.rev, Path(tmp)) as old_pkg:
        new_pkg = Path(tmp) / "tree_pkg" / "ratheal"
        new_pkg.mkdir(parents=True)
        for name in ("fe_core", "surrogate", "cli", "training_data"):
            (new_pkg / name).symlink_to(REPO / name)
        for r in range(args.rounds):
            for side, pkg in (("revision", old_pkg), ("tree", new_pkg.parent)):
                out = Path(tmp) / f"{side}{r}.json"
                run_at_revision(pkg, __file__, "timings", str(out), str(args.repeats),
                                str(args.single), MODEL)
                runs[side].append(json.loads(out.read_text()))
    print(f"predict() medians, {args.rev} vs this tree ({args.rounds} alternating rounds; "
          f"1-min load average at the end of each side's run)")
    summary = {}
    for size in SIZES:
        key = str(size)
        old = statistics.median(run[key] for run in runs["revision"])
        new = statistics.median(run[key] for run in runs["tree"])
        summary[key] = {"revision_s": old, "tree_s": new, "ratio": old / new}
        unit, scale = ("ms", 1e3) if size < 10_000 else ("s", 1.0)
        print(f"{size:>6} scenarios: {args.rev} {old * scale:8.3f} {unit}, this tree "
              f"{new * scale:8.3f} {unit}, ratio {old / new:5.2f}")
    loads = {side: [round(run["load_1min"], 1) for run in rs] for side, rs in runs.items()}
    print(f"load: {loads}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rev": args.rev, "sizes": summary,
                                               "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
