"""Start-up of the ``ratheal predict --format json`` process against ``python -c "import numpy"``.

Scripts that loop over the CLI pay the process start on every call, so the command's own
start-up (typer, the command modules, the model's loading, anything imported but not used) is
measured against the least any numpy program pays: the same interpreter importing numpy.

The two commands run in pairs, in alternating order, in the same run (the machine's load hits
both alike); the figures are the medians over the repeats and the median of the per-pair
ratios. The target is a ratio of at most :data:`TARGET_RATIO`.

The model store is an empty temporary folder (``RATHEAL_HOME``), so the shipped model answers,
as it does for a new user.

Two conditions, each with its own paired baseline:

* ``environment``: this shell's environment as it is. Where ``PYTHONDONTWRITEBYTECODE`` is set
  (as in some development shells), an editable install compiles ratheal's sources at every
  start, while numpy's installed bytecode is used;
* ``bytecode cached``: ``PYTHONDONTWRITEBYTECODE`` unset and ``PYTHONPYCACHEPREFIX`` a
  temporary folder (so that nothing is written into the tree), warmed once: both commands start
  from bytecode, as a ``pip install``-ed ratheal does.

Usage::

    python benchmarks/bench_cli_startup.py [--repeat 9] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import finish, run_conditions  # the sibling module (benchmarks/)

#: Most ``ratheal predict`` process time, as a multiple of the ``import numpy`` process.
TARGET_RATIO = 1.8
#: The query that is timed.
ARGS = ["predict", "--bodyweight", "400", "--kax", "30", "--gap", "1", "--format", "json"]


def _cli_command() -> tuple[list[str], str]:
    """The console script next to this interpreter, else the entry point through ``-c``."""
    script = Path(sys.executable).parent / "ratheal"
    if script.is_file():
        return [str(script), *ARGS], f"{script} {' '.join(ARGS)}"
    code = "import sys; from ratheal.cli.app import main; sys.argv[0] = 'ratheal'; main()"
    return ([sys.executable, "-c", code, *ARGS],
            f"python -c <ratheal.cli.app.main()> {' '.join(ARGS)}")


def _seconds(cmd: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=True, env=env)
    return time.perf_counter() - start


def _paired(cli: list[str], baseline: list[str], env: dict[str, str],
            repeat: int) -> tuple[list[float], list[float]]:
    """Seconds of both commands, ``repeat`` pairs in alternating order."""
    _seconds(cli, env)  # warm the file cache (and the bytecode cache, where it is written)
    _seconds(baseline, env)
    cli_s, base_s = [], []
    for i in range(repeat):
        if i % 2:
            cli_s.append(_seconds(cli, env))
            base_s.append(_seconds(baseline, env))
        else:
            base_s.append(_seconds(baseline, env))
            cli_s.append(_seconds(cli, env))
    return cli_s, base_s


def _figures(cli_s: list[float], base_s: list[float]) -> dict[str, Any]:
    ratios = [c / b for c, b in zip(cli_s, base_s, strict=True)]
    return {
        "cli_median_s": statistics.median(cli_s),
        "baseline_median_s": statistics.median(base_s),
        "ratio_of_medians": statistics.median(cli_s) / statistics.median(base_s),
        "median_pair_ratio": statistics.median(ratios),
        "cli_s": cli_s,
        "baseline_s": base_s,
    }


def measure(repeat: int) -> dict[str, Any]:
    """Paired timings of both processes in both conditions; return the medians and ratios."""
    cli, how = _cli_command()
    baseline = [sys.executable, "-c", "import numpy"]
    conditions: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as home, tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, RATHEAL_HOME=home)
        check = subprocess.run(cli, capture_output=True, text=True, env=env)
        if check.returncode != 0:
            raise SystemExit(f"the timed command failed: {check.stderr.strip()}")
        json.loads(check.stdout)  # the answer is one JSON document
        cached = {k: v for k, v in env.items() if k != "PYTHONDONTWRITEBYTECODE"}
        cached["PYTHONPYCACHEPREFIX"] = cache
        for name, condition_env in (("environment", env), ("bytecode cached", cached)):
            conditions[name] = _figures(*_paired(cli, baseline, condition_env, repeat))
    return {
        "command": how,
        "baseline": f"{sys.executable} -c 'import numpy'",
        "repeat": repeat,
        "target_ratio": TARGET_RATIO,
        "conditions": conditions,
        **run_conditions(),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print the figures, and return them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=9, help="pairs of runs (default 9)")
    parser.add_argument("--json", help="also write the figures to this file")
    opts = parser.parse_args(argv)
    if opts.repeat < 1:
        parser.error("--repeat must be >= 1")
    figures = measure(opts.repeat)
    print(f"timed: {figures['command']}")
    print(f"baseline: {figures['baseline']}")
    print(f"PYTHONDONTWRITEBYTECODE set in this environment: "
          f"{figures['pythondontwritebytecode']}")
    print(f"medians of {opts.repeat} paired runs per condition:")
    print(f"  {'condition':<16} {'ratheal predict':>15} {'import numpy':>12} {'ratio':>6} "
          f"{'pair ratio':>10}")
    for name, f in figures["conditions"].items():
        ok = "ok" if f["ratio_of_medians"] <= TARGET_RATIO else "MISSED"
        print(f"  {name:<16} {f['cli_median_s']:>13.3f} s {f['baseline_median_s']:>10.3f} s "
              f"{f['ratio_of_medians']:>5.2f}× {f['median_pair_ratio']:>9.2f}×  "
              f"(target ≤ {TARGET_RATIO}×: {ok})")
    return finish(figures, opts.json, "at the end")


if __name__ == "__main__":
    main()
