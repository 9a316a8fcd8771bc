"""One numeric column of a CSV file against its time column (used by the signal source and the
PD+FF trajectory; no FMI)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

__all__ = ["read_csv_column"]


def read_csv_column(file: Path, time_column: str, column: str):
    """(times, values) of `column` against `time_column` in a CSV file with a header row."""
    if not file.is_file():
        raise ValueError(f"CSV file not found: {file}")
    with open(file, newline="") as handle:
        rows = [r for r in csv.reader(handle) if r]
    header = [h.strip() for h in rows[0]]
    for wanted in (time_column, column):
        if wanted not in header:
            raise ValueError(f"column {wanted!r} not in {file} (columns: {', '.join(header)})")
    it, iv = header.index(time_column), header.index(column)
    times, values = [], []
    for number, row in enumerate(rows[1:], start=2):
        try:
            times.append(float(row[it]))
            values.append(float(row[iv]))
        except (ValueError, IndexError):
            raise ValueError(f"{file} line {number}: not a number in {time_column!r} or {column!r}") from None
        if not (math.isfinite(times[-1]) and math.isfinite(values[-1])):
            raise ValueError(f"{file} line {number}: value is not finite")
    if not times:
        raise ValueError(f"{file} has no data rows")
    if any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"{file}: column {time_column!r} must increase strictly")
    return times, values
