"""Tidy tables of the exports: their columns, their CSV text and the data dictionary.

Every file has a header. A text cell that a spreadsheet would run as a formula (starting with
``= + - @``, tab or CR) gets a leading apostrophe.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

__all__ = ["DICTIONARY_COLUMNS", "Column", "Table", "csv_files", "data_dictionary", "ms_column",
           "neutralise", "seconds_column", "table_csv"]

FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
MS_NOTE = " Whole milliseconds (rounded to the nearest)."
S_NOTE = " In seconds to the millisecond (3 decimals, rounded to the nearest)."


@dataclass(frozen=True)
class Column:
    name: str
    type: str
    unit: str
    description: str
    # Decimal places a float is written with (0: a whole number); None: as it is (repr).
    digits: int | None = None


@dataclass
class Table:
    name: str
    columns: list[Column]
    rows: list[list[Any]] = field(default_factory=list)

    @property
    def header(self) -> list[str]:
        return [c.name for c in self.columns]

    def dicts(self) -> list[dict[str, Any]]:
        return [dict(zip(self.header, row, strict=True)) for row in self.rows]


def ms_column(name: str, description: str) -> Column:
    """A duration or clock reading in milliseconds, written as a whole number."""
    return Column(name, "integer", "ms", description + MS_NOTE, digits=0)


def seconds_column(name: str, description: str) -> Column:
    """A time in seconds, written to the millisecond."""
    return Column(name, "float", "s", description + S_NOTE, digits=3)


def neutralise(text: str) -> str:
    """A text cell a spreadsheet would evaluate as a formula gets a leading apostrophe."""
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def _cell(value: Any, digits: int | None = None) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        if digits == 0:
            return str(int(round(value)))
        if digits is not None:
            return f"{value:.{digits}f}"
        return repr(value)
    if isinstance(value, datetime):
        return value.isoformat()
    return neutralise(str(value))


def table_csv(table: Table) -> str:
    """The table as CSV text: a header row, then one line per row (``\\n`` line ends, UTF-8)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(table.header)
    digits = [c.digits for c in table.columns]
    for row in table.rows:
        writer.writerow([_cell(v, d) for v, d in zip(row, digits, strict=True)])
    return out.getvalue()


DICTIONARY_COLUMNS = [
    Column("file", "string", "", "The exported file the column is in."),
    Column("column", "string", "", "Column name (the file's header)."),
    Column("type", "string", "", "string, integer, float, 0/1 or datetime; empty cell = no value. "
           "Times in milliseconds (unit ms) are whole numbers, rounded to the nearest; times in "
           "seconds (unit s) have 3 decimals (the millisecond); other floats are written in full."),
    Column("unit", "string", "", "Unit or scale."),
    Column("description", "string", "", "What the column holds."),
]


def data_dictionary(tables: Iterable[Table]) -> Table:
    """``data-dictionary.csv``: a row for every column of every table, and of itself."""
    rows = [[t.name, c.name, c.type, c.unit, c.description] for t in tables for c in t.columns]
    rows += [["data-dictionary.csv", c.name, c.type, c.unit, c.description] for c in DICTIONARY_COLUMNS]
    return Table("data-dictionary.csv", DICTIONARY_COLUMNS, rows)


def csv_files(tables: Sequence[Table]) -> dict[str, str]:
    """File name to CSV text of every table and, last, of their data dictionary."""
    return {table.name: table_csv(table) for table in [*tables, data_dictionary(tables)]}
