"""The one output module of the commands: JSON, tables, CSV, numbers as text, stderr lines.

Every command that prints results takes ``--format table|json|csv``
(:data:`ratheal.cli.options.FormatOpt`): ``table`` is for people, ``json`` one JSON document
(NaN and ±inf become null; the keys of each command are listed in ``docs/CLI.md`` and only ever
added to), ``csv`` one header line and one line per row of the command's natural rows. Results
go to stdout; progress, notes and warnings go to stderr.
"""

import json
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from ratheal.fe_core.files import json_ready

__all__ = [
    "json_text",
    "emit_json",
    "emit_text",
    "emit_table",
    "emit_rows",
    "emit_csv",
    "emit_record_csv",
    "flatten",
    "fmt",
    "model_line",
    "warn",
    "warn_all",
    "note",
]


def json_text(data: Any, indent: int | None = 2) -> str:
    """``data`` as JSON text (NaN and inf become null; numpy values become plain ones)."""
    return json.dumps(json_ready(data), indent=indent, allow_nan=False)


def emit_json(data: Any, indent: int | None = 2) -> None:
    """Print ``data`` as JSON on stdout (NaN and inf become null)."""
    sys.stdout.write(json_text(data, indent) + "\n")


def emit_text(lines: str | Iterable[str]) -> None:
    """Print text (a string, or lines) on stdout."""
    text = lines if isinstance(lines, str) else "\n".join(lines)
    sys.stdout.write(text + "\n")


def fmt(value: Any, spec: str = ".1f", scale: float = 1.0) -> str:
    """A number as text, ``–`` for a missing or non-finite one."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return format(scale * value, spec)


def model_line(info: Mapping[str, Any]) -> str:
    """``Model: <id or path> (<source>; trained on N FE runs, <date>)``."""
    origin = info.get("id") or info.get("path")
    return (f"Model: {origin} ({info.get('source')}; trained on {info.get('n_training')} FE runs, "
            f"{info.get('created_utc')})")


def emit_table(rows: list[tuple[str, str]]) -> None:
    """Print two-column rows aligned on stdout."""
    width = max((len(k) for k, _ in rows), default=0)
    for key, value in rows:
        sys.stdout.write(f"{key:<{width}}  {value}\n")


def _cell(value: Any) -> str:
    value = json_ready(value)
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (dict, list)):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def emit_rows(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Print a table with aligned columns on stdout (values already formatted as text)."""
    text = [[str(c) for c in header]] + [["" if c is None else str(c) for c in r] for r in rows]
    widths = [max(len(r[j]) for r in text) for j in range(len(header))]
    for row in text:
        sys.stdout.write("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
                         + "\n")


def emit_csv(header: Sequence[str], rows: Iterable[Sequence[Any]],
             float_spec: str | None = None, stream: Any = None) -> None:
    """Print CSV on stdout (or ``stream``): a header line, then one line per row (None becomes
    empty).

    With ``float_spec`` (``".4f"``), floats are written in that format (``–`` if not finite)
    and every other value as Python writes it; else as JSON would (``true``, ``1.5e-07``).
    """
    import csv  # here: a JSON or table answer does not need it

    writer = csv.writer(sys.stdout if stream is None else stream, lineterminator="\n")
    writer.writerow(list(header))
    for row in rows:
        if float_spec is None:
            writer.writerow([_cell(v) for v in row])
        else:
            writer.writerow([fmt(v, float_spec) if isinstance(v, float) else v for v in row])


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts as one level with dotted keys (lists stay values)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def emit_record_csv(record: dict[str, Any]) -> None:
    """Print one record as CSV: its flattened keys as the header, its values as one line."""
    flat = flatten(json_ready(record))
    emit_csv(list(flat), [list(flat.values())])


def warn(message: str) -> None:
    """One warning line on stderr."""
    sys.stderr.write(f"warning: {message}\n")


def warn_all(messages: Iterable[str]) -> None:
    """One warning line on stderr per message."""
    for message in messages:
        warn(message)


def note(message: str) -> None:
    """One progress or information line on stderr."""
    sys.stderr.write(f"{message}\n")
    sys.stderr.flush()
