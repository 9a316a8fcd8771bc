"""Recorder: streams every recorded sample to ``results.csv`` while the run goes on.

Rows are gathered in a preallocated block (filled in place by the master) and written and
flushed every `block_rows` rows and when the run ends, so a run that stops at time t (an error, Ctrl-C) keeps every
sample up to t. Values are written in display units (deg, bar), named in the header as
``name [unit]``; the in-memory copy keeps SI values for the metrics.

Columns of every FMI type: Reals as ``%.17g``, Integers and Enumerations as integers,
Booleans as 1 and 0, Strings quoted (``"text"``, a ``"`` inside doubled, as CSV does).
Reals are kept in one float block, each other type in a block of its own
(`typed_rows`, filled by the master from its vector of that type).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from orchestrator.signals import DTYPE, VECTORS, Signal


def quoted(text: str) -> str:
    """A CSV field holding `text`: in double quotes, a double quote inside doubled."""
    return '"' + text.replace('"', '""') + '"'


class Recorder:
    """Record time + `signals` into `path` (CSV)."""

    def __init__(self, path: Path, signals: Sequence[Signal], block_rows: int = 100):
        self.path = Path(path)
        self.signals = list(signals)
        reals = [s for s in self.signals if s.vector == "Real"]
        self._factors = np.array([1.0] + [s.display_factor for s in reals])
        #: rows [time, Real values...] in SI units, filled in place by the master
        self.block = np.empty((block_rows, len(reals) + 1))
        self.block_time = self.block[:, 0]
        self.row_values = [self.block[i, 1:] for i in range(block_rows)]
        self._blocks: list[np.ndarray] = []
        #: the other types: vector -> block of rows, and its rows (filled in place by the master)
        self.typed_blocks = {v: np.empty((block_rows, n), dtype=DTYPE[v]) for v in VECTORS[1:]
                             if (n := sum(1 for s in self.signals if s.vector == v))}
        self.typed_rows = {v: list(block) for v, block in self.typed_blocks.items()}
        self._typed_kept: dict[str, list] = {v: [] for v in self.typed_blocks}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")
        header = ["time [s]"] + [f"{s.name} [{s.shown_unit}]" for s in self.signals]
        self._file.write(",".join(header) + "\n")
        self._row_format = ",".join(["%.17g"] * (len(reals) + 1)) + "\n"
        if self.typed_blocks:
            # fields in the column order, filled from [time, reals..., then each other vector's columns]
            self._row_format = ",".join(["%.17g"] + [{"Real": "%.17g", "String": "%s"}.get(s.vector, "%d")
                                                      for s in self.signals]) + "\n"
            grouped = [s for v in VECTORS for s in self.signals if s.vector == v]
            self._column_order = [0] + [1 + grouped.index(s) for s in self.signals]
        self._file.flush()

    def write_block(self, rows: int) -> None:
        """Keep the first `rows` rows of the blocks (filled by the caller), write and flush them."""
        if rows:
            kept = self.block[:rows].copy()
            self._blocks.append(kept)
            scaled = kept * self._factors
            if not self.typed_blocks:
                self._file.write((self._row_format * rows) % tuple(scaled.ravel().tolist()))
            else:
                columns = [scaled]
                for vector, block in self.typed_blocks.items():
                    typed = block[:rows].copy()
                    self._typed_kept[vector].append(typed)
                    if vector == "String":
                        typed = np.vectorize(quoted, otypes=[object])(typed) if typed.size else typed
                    columns.append(typed.astype(object))
                fields = np.concatenate([c.astype(object) for c in columns], axis=1)[:, self._column_order]
                self._file.write((self._row_format * rows) % tuple(fields.ravel().tolist()))
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def data(self) -> np.ndarray:
        """Time and the Real signals written so far (SI units), shape (rows, 1 + Real signals)."""
        return np.vstack(self._blocks) if self._blocks else np.empty((0, self.block.shape[1]))

    def time(self) -> np.ndarray:
        """The time of every row written so far [s]."""
        return self.data()[:, 0]

    def columns(self) -> dict[str, np.ndarray]:
        """Signal name -> its values written so far: float64 (Real, SI units), int (Integer,
        Enumeration), bool (Boolean) or str objects (String)."""
        reals = self.data()[:, 1:]
        typed = {v: (np.vstack(kept) if kept else np.empty((0, self.typed_blocks[v].shape[1]),
                                                            dtype=DTYPE[v]))
                 for v, kept in self._typed_kept.items()}
        seen = dict.fromkeys(VECTORS, 0)
        columns = {}
        for signal in self.signals:
            j = seen[signal.vector]
            seen[signal.vector] += 1
            values = reals[:, j] if signal.vector == "Real" else typed[signal.vector][:, j]
            columns[signal.name] = values.astype(bool) if signal.type == "Boolean" else values
        return columns
