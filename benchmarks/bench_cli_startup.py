"""Start-up of the ``ratheal predict --format json`` process against ``python -c "import numpy"``.

Scripts that loop over the CLI pay the process start on every call, so the command's own
start-up (typer, the command modules, the model's loading, anything imported but not used) is
measured against the least any numpy program pays: the same interpreter importing numpy.

The two commands run in pairs, in alternating order, in the same run (the machine's load hits
both alike); the figures are the medians over the repeats and the median of the per-pair
ratios. The target is a ratio of at most :data:`TARGET_RATIO`.

The model store is an empty temporary folder (``RATHEAL_HOME``), so the shipped model answers,
as it does for a new user.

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


def measure(repeat: int) -> dict[str, Any]:
    """Paired timings of both processes; return the medians and ratios."""
    cli, how = _cli_command()
    baseline = [sys.executable, "-c", "import numpy"]
    with tempfile.TemporaryDirectory() as home:
        env = dict(os.environ, RATHEAL_HOME=home)
        check = subprocess.run(cli, capture_output=True, text=True, env=env)
        if check.returncode != 0:
            raise SystemExit(f"the timed command failed: {check.stderr.strip()}")
        json.loads(check.stdout)  # the answer is one JSON document
        _seconds(baseline, env)  # warm the file cache for both
        cli_s, base_s = [], []
        for i in range(repeat):
            if i % 2:
                cli_s.append(_seconds(cli, env))
                base_s.append(_seconds(baseline, env))
            else:
                base_s.append(_seconds(baseline, env))
                cli_s.append(_seconds(cli, env))
    ratios = [c / b for c, b in zip(cli_s, base_s, strict=True)]
    return {
        "command": how,
        "baseline": f"{sys.executable} -c 'import numpy'",
        "repeat": repeat,
        "cli_median_s": statistics.median(cli_s),
        "baseline_median_s": statistics.median(base_s),
        "ratio_of_medians": statistics.median(cli_s) / statistics.median(base_s),
        "median_pair_ratio": statistics.median(ratios),
        "target_ratio": TARGET_RATIO,
        "cli_s": cli_s,
        "baseline_s": base_s,
        "python": sys.version.split()[0],
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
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
    ok = figures["ratio_of_medians"] <= TARGET_RATIO
    print(f"timed: {figures['command']}")
    print(f"baseline: {figures['baseline']}")
    print(f"medians of {opts.repeat} paired runs:")
    print(f"  ratheal predict --format json  {figures['cli_median_s']:.3f} s")
    print(f"  python -c 'import numpy'       {figures['baseline_median_s']:.3f} s")
    print(f"  ratio of medians               {figures['ratio_of_medians']:.2f}×  "
          f"(target ≤ {TARGET_RATIO}×: {'ok' if ok else 'MISSED'})")
    print(f"  median of the pair ratios      {figures['median_pair_ratio']:.2f}×")
    if figures["load_average"] is not None:
        print(f"  1-minute load average at the end: {figures['load_average']:.2f}")
    if opts.json:
        Path(opts.json).write_text(json.dumps(figures, indent=1) + "\n")
    return figures


if __name__ == "__main__":
    main()
