"""Reading small user CSV files (targets, studies) with one clear error per bad row.

Standard library only. The conventions follow the design CSVs of ``ratheal.training_data``
(docs/DATA.md §1): a header line, one record a line, blank lines skipped, UTF-8 (a BOM is fine),
and every error names the **data row** (1-based, header not counted), the **file line** and,
for a bad value, the **column**, e.g.
``studies.csv: data row 2 (line 3), column kc_sd: not a number: 'abc'``.
"""

from __future__ import annotations

import csv
import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from ratheal.fe_core.errors import InputError

__all__ = ["CsvRow", "CsvTable", "read_csv_rows", "parse_number"]


@dataclass(frozen=True)
class CsvRow:
    """One data row of a CSV file.

    Attributes
    ----------
    data_row : int
        1-based index among the data rows (the header not counted).
    line : int
        1-based line of the file.
    cells : dict of str to str
        Stripped cell text by column name (every header column).
    where : str
        ``"<file>: data row N (line L)"``, the prefix of every error about this row.
    """

    data_row: int
    line: int
    cells: dict[str, str]
    where: str

    def cell(self, column: str) -> str:
        """Stripped text of ``column`` (empty if the column is not in the file)."""
        return self.cells.get(column, "")

    def number(
        self, column: str, *, positive: bool = False, non_negative: bool = False
    ) -> float:
        """The value of a required numeric column; see :func:`parse_number`."""
        return parse_number(self.cell(column), f"{self.where}, column {column}",
                            positive=positive, non_negative=non_negative)

    def optional_number(
        self, column: str, *, positive: bool = False, non_negative: bool = False
    ) -> float | None:
        """The value of an optional numeric column, or None if the cell is empty or absent."""
        if not self.cell(column):
            return None
        return self.number(column, positive=positive, non_negative=non_negative)


def parse_number(
    cell: str, where: str, *, positive: bool = False, non_negative: bool = False
) -> float:
    """A finite number from a cell, or :class:`InputError` naming ``where``.

    Parameters
    ----------
    cell : str
        The stripped cell text.
    where : str
        Location for the message (``"file: data row 2 (line 3), column day"``).
    positive, non_negative : bool, keyword-only
        Require ``> 0`` or ``≥ 0``.
    """
    if not cell:
        raise InputError(f"{where}: missing value")
    try:
        value = float(cell)
    except ValueError:
        raise InputError(f"{where}: not a number: {cell!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: not a finite number: {cell!r}")
    if positive and value <= 0:
        raise InputError(f"{where}: must be > 0, got {cell}")
    if non_negative and value < 0:
        raise InputError(f"{where}: must be >= 0, got {cell}")
    return value


class CsvTable(NamedTuple):
    """What :func:`read_csv_rows` read: header, data rows, and the file's SHA-256 (hex)."""

    header: list[str]
    rows: list[CsvRow]
    sha256: str


def read_csv_rows(
    path: str | os.PathLike[str],
    required: Sequence[str],
    *,
    what: str = "CSV file",
    alternatives: Sequence[Sequence[str]] = (),
) -> CsvTable:
    """Header and data rows of a CSV file, with structural checks.

    Parameters
    ----------
    path : path-like
    required : sequence of str
        Columns the header must have.
    what : str, keyword-only
        What the file is, for messages (``"targets file"``).
    alternatives : sequence of column groups, keyword-only
        The header must hold at least one complete group (e.g. ``[("kc_mean", "kc_sd"),
        ("kc_median", "kc_q1", "kc_q3")]``).

    Returns
    -------
    CsvTable
        The header, the data rows and the SHA-256 of the bytes that were parsed.

    Raises
    ------
    InputError
        Missing or unreadable file, not UTF-8, no header, a missing column, a duplicated
        column, a row with another number of fields than the header, or no data rows.
    """
    file = Path(path)
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {what} {file}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{what} {file} is not UTF-8 text") from None
    header: list[str] | None = None
    header_line = 0
    rows: list[CsvRow] = []
    for line_no, fields in enumerate(csv.reader(text.splitlines()), start=1):
        if not fields or all(not f.strip() for f in fields):
            continue
        if header is None:
            header = [f.strip() for f in fields]
            header_line = line_no
            _check_header(file, line_no, header, required, alternatives, what)
            continue
        where = f"{file}: data row {len(rows) + 1} (line {line_no})"
        if len(fields) != len(header):
            raise InputError(f"{where}: expected {len(header)} fields, got {len(fields)}")
        cells = {name: value.strip() for name, value in zip(header, fields, strict=True)}
        rows.append(CsvRow(len(rows) + 1, line_no, cells, where))
    if header is None:
        raise InputError(f"{file}: empty {what} (no header line)")
    if not rows:
        raise InputError(f"{file}: no data rows after the header (line {header_line})")
    return CsvTable(header, rows, hashlib.sha256(raw).hexdigest())


def _check_header(
    file: Path,
    line_no: int,
    header: list[str],
    required: Sequence[str],
    alternatives: Sequence[Sequence[str]],
    what: str,
) -> None:
    duplicated = sorted({c for c in header if header.count(c) > 1 and c})
    if duplicated:
        raise InputError(f"{file}: line {line_no} (header): duplicated column(s) "
                         f"{', '.join(duplicated)}")
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(f"{file}: line {line_no} (header): missing column(s) "
                         f"{', '.join(missing)}; a {what} needs the columns "
                         f"{', '.join(required)}")
    if alternatives and not any(all(c in header for c in group) for group in alternatives):
        groups = " or ".join("+".join(group) for group in alternatives)
        raise InputError(f"{file}: line {line_no} (header): needs the columns {groups}")
