"""Shared output helpers for the commands: formats, JSON, tables, warnings on stderr."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

from ratheal.fe_core.errors import InputError

__all__ = ["FORMATS", "check_format", "emit_json", "emit_table", "warn"]

FORMATS = ("table", "json", "csv")


def check_format(value: str, allowed: tuple[str, ...] = FORMATS) -> str:
    """Validate an output format name."""
    if value not in allowed:
        raise InputError(f"unknown format {value!r}; choose one of {', '.join(allowed)}")
    return value


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def emit_json(data: Any) -> None:
    """Print ``data`` as JSON on stdout (NaN and inf become null)."""
    sys.stdout.write(json.dumps(_clean(data), indent=2) + "\n")


def emit_table(rows: list[tuple[str, str]]) -> None:
    """Print two-column rows aligned on stdout."""
    width = max((len(k) for k, _ in rows), default=0)
    for key, value in rows:
        sys.stdout.write(f"{key:<{width}}  {value}\n")


def warn(message: str) -> None:
    """One warning line on stderr."""
    sys.stderr.write(f"warning: {message}\n")
