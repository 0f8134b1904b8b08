"""What the benchmark scripts share: the machine's state beside the figures, and their end.

Imported by the scripts as a sibling module (``from _common import ...``): a script run as
``python benchmarks/NAME.py`` has ``benchmarks/`` first on its import path.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

__all__ = ["load_average", "run_conditions", "finish"]


def load_average() -> float | None:
    """The 1-minute load average, or None where the platform does not report it."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def run_conditions() -> dict[str, Any]:
    """The Python version, whether ``PYTHONDONTWRITEBYTECODE`` is set, and the load average."""
    return {
        "python": sys.version.split()[0],
        "pythondontwritebytecode": bool(os.environ.get("PYTHONDONTWRITEBYTECODE")),
        "load_average": load_average(),
    }


def finish(figures: dict[str, Any], json_path: str | None, when: str) -> dict[str, Any]:
    """Print the load average of ``figures`` (measured ``when``), write them to ``json_path``
    if given, and return them.

    Parameters
    ----------
    figures : dict
        The benchmark's figures, with the ``load_average`` of :func:`run_conditions`.
    json_path : str or None
        File for the figures as JSON (None: print only).
    when : str
        When the load average was taken, e.g. ``"at the end"``.
    """
    if figures["load_average"] is not None:
        print(f"  1-minute load average {when}: {figures['load_average']:.2f}")
    if json_path:
        Path(json_path).write_text(json.dumps(figures, indent=1) + "\n")
    return figures
