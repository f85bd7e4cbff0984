"""Shared pieces of the importers: the error types and a strict numeric-CSV reader."""

from __future__ import annotations

import codecs
import csv
import io
import math
from pathlib import Path

from smatui.core.errors import SmatuiError
from smatui.core.limits import LimitError, check


class ImportFormatError(SmatuiError, ValueError):
    """A file that cannot be imported. ``str()`` is one line: '<file>: line N: <problem>'."""

    def __init__(self, file, line: int | None, problem: str):
        self.file = str(file)
        self.line = line
        self.problem = problem
        where = f"line {line}: " if line is not None else ""
        super().__init__(f"{Path(self.file).name}: {where}{problem}")


class WireMappingError(SmatuiError, ValueError):
    """Which thermocouple follows which heater could not be settled (detection failed or bad override)."""


def read_text_lines(path) -> list[str]:
    """The file's lines (BOM stripped, newlines kept off); undecodable bytes name their line."""
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ImportFormatError(path, line, "not a UTF-8 text file (is it a spreadsheet or binary file?)") from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ImportFormatError(path, line, "contains NUL bytes: not a CSV text file")
    return text.splitlines()


def stream_lines(path):
    """The file's lines one at a time (BOM stripped), so memory does not grow with the file.

    Same checks as ``read_text_lines``: undecodable bytes and NUL bytes name their line.
    """
    with open(path, "rb") as fh:
        for lineno, raw in enumerate(fh, 1):
            if lineno == 1 and raw.startswith(codecs.BOM_UTF8):
                raw = raw[len(codecs.BOM_UTF8) :]
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise ImportFormatError(
                    path, lineno, "not a UTF-8 text file (is it a spreadsheet or binary file?)"
                ) from None
            if "\x00" in text:
                raise ImportFormatError(path, lineno, "contains NUL bytes: not a CSV text file")
            yield text


def parse_float(path, line: int, column: str, cell: str, *, allow_missing: bool = True) -> float:
    """One number; '' or 'nan' is NaN when ``allow_missing``; anything else names its line and column."""
    s = cell.strip()
    if s == "" or s.lower() == "nan":
        if allow_missing:
            return math.nan
        raise ImportFormatError(path, line, f"column '{column}' is empty")
    try:
        value = float(s)
    except ValueError:
        raise ImportFormatError(path, line, f"column '{column}' is not a number: {s[:30]!r}") from None
    if math.isinf(value):
        raise ImportFormatError(path, line, f"column '{column}' is infinite")
    if math.isnan(value) and not allow_missing:
        raise ImportFormatError(path, line, f"column '{column}' is missing (NaN)")
    return value


def parse_limited(path, line: int, column: str, cell: str, limit: str, *, allow_missing: bool = False):
    """One number checked against its range in ``core.limits`` (NaN only when ``allow_missing``)."""
    value = parse_float(path, line, column, cell, allow_missing=allow_missing)
    if math.isnan(value):
        return value
    try:
        return check(limit, value, column)
    except LimitError as exc:
        raise ImportFormatError(path, line, str(exc)) from None


def csv_rows(path, lines: list[str], first_line: int):
    """Yield (line number, cells) for ``lines`` (which start at file line ``first_line``), skipping blank lines."""
    reader = csv.reader(io.StringIO("\n".join(lines)))
    try:
        for cells in reader:
            lineno = first_line + reader.line_num - 1
            if not cells or all(not c.strip() for c in cells):
                continue
            yield lineno, cells
    except csv.Error as exc:
        raise ImportFormatError(path, first_line + reader.line_num - 1, f"broken CSV quoting: {exc}") from None


def stream_rows(path):
    """(line number, cells) of a whole CSV file read a line at a time, skipping blank lines."""
    reader = csv.reader(stream_lines(path))
    try:
        for cells in reader:
            if not cells or all(not c.strip() for c in cells):
                continue
            yield reader.line_num, cells
    except csv.Error as exc:
        raise ImportFormatError(path, reader.line_num, f"broken CSV quoting: {exc}") from None


def header_index(path, line: int, cells: list[str], required: tuple[str, ...], optional: tuple[str, ...] = ()):
    """{name: column index} from a header row; names compared stripped and lower-case."""
    names = [c.strip().lower() for c in cells]
    seen = set()
    for n in names:
        if n in seen and n in required + optional:
            raise ImportFormatError(path, line, f"column '{n}' appears twice in the header")
        seen.add(n)
    missing = [r for r in required if r not in names]
    if missing:
        raise ImportFormatError(
            path,
            line,
            f"header lacks column(s) {', '.join(missing)}; expected "
            f"{','.join(required)}" + (f" (optional {','.join(optional)})" if optional else ""),
        )
    return {n: names.index(n) for n in required + optional if n in names}


def open_table(path, required: tuple[str, ...], optional: tuple[str, ...] = ()):
    """A headed CSV: (rows iterator after the header, header line number, header cells, {name: column index})."""
    rows = stream_rows(path)
    first = next(rows, None)
    if first is None:
        raise ImportFormatError(path, 1, "file is empty; expected a header " + ",".join(required))
    hline, hcells = first
    return rows, hline, hcells, header_index(path, hline, hcells, required, optional)
