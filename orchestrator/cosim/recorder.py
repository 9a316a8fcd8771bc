"""Recorder: streams every recorded sample to ``results.csv`` while the run goes on.

Rows are gathered in a preallocated block (filled in place by the master) and written and
flushed every `block_rows` rows and when the run ends, so a run that stops at time t (an error, Ctrl-C) keeps every
sample up to t. Values are written in display units (deg, bar), named in the header as
``name [unit]``; the in-memory copy keeps SI values for the metrics.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from orchestrator.signals import Signal


class Recorder:
    """Record time + `signals` into `path` (CSV)."""

    def __init__(self, path: Path, signals: Sequence[Signal], block_rows: int = 100):
        self.path = Path(path)
        self.signals = list(signals)
        self._factors = np.array([1.0] + [s.display_factor for s in self.signals])
        #: rows [time, values...] in SI units, filled in place by the master
        self.block = np.empty((block_rows, len(self.signals) + 1))
        self.block_time = self.block[:, 0]
        self.row_values = [self.block[i, 1:] for i in range(block_rows)]
        self._blocks: list[np.ndarray] = []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")
        header = ["time [s]"] + [f"{s.name} [{s.shown_unit}]" for s in self.signals]
        self._file.write(",".join(header) + "\n")
        self._row_format = ",".join(["%.17g"] * (len(self.signals) + 1)) + "\n"
        self._file.flush()

    def write_block(self, rows: int) -> None:
        """Keep the first `rows` rows of `block` (filled by the caller), write and flush them."""
        if rows:
            kept = self.block[:rows].copy()
            self._blocks.append(kept)
            scaled = kept * self._factors
            self._file.write((self._row_format * rows) % tuple(scaled.ravel().tolist()))
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def data(self) -> np.ndarray:
        """Everything written so far (SI units), shape (rows, 1 + signals)."""
        return np.vstack(self._blocks) if self._blocks else np.empty((0, len(self.signals) + 1))
