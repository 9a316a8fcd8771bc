"""Recorder: streams every recorded sample to ``results.csv`` while the run goes on.

Rows are gathered in a preallocated block and written (and flushed) every `block_rows`
rows, and at `close`, so a run that stops at time t (an error, Ctrl-C) keeps every
sample up to t. Values are written in display units (deg, bar), named in the header as
``name [unit]``; the in-memory copy keeps SI values for the metrics.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from orchestrator.slave import Signal


class Recorder:
    """Record time + `signals` into `path` (CSV)."""

    def __init__(self, path: Path, signals: Sequence[Signal], block_rows: int = 100):
        self.path = Path(path)
        self.signals = list(signals)
        self._factors = np.array([1.0] + [s.display_factor for s in self.signals])
        self._block = np.empty((block_rows, len(self.signals) + 1))
        self._fill = 0
        self._blocks: list[np.ndarray] = []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", newline="")
        header = ["time [s]"] + [f"{s.name} [{s.shown_unit}]" for s in self.signals]
        self._file.write(",".join(header) + "\n")
        self._file.flush()

    @property
    def row(self) -> np.ndarray:
        """The next row to fill in place: [time, values...] in SI units."""
        return self._block[self._fill]

    def commit(self) -> None:
        """Keep the row filled through `row`."""
        self._fill += 1
        if self._fill == len(self._block):
            self.flush()

    def flush(self) -> None:
        if self._fill:
            rows = self._block[:self._fill].copy()
            self._blocks.append(rows)
            np.savetxt(self._file, rows * self._factors, delimiter=",", fmt="%.17g")
            self._file.flush()
            self._fill = 0

    def close(self) -> None:
        if not self._file.closed:
            self.flush()
            self._file.close()

    def data(self) -> np.ndarray:
        """Everything recorded so far (SI units), shape (rows, 1 + signals)."""
        pending = [self._block[:self._fill].copy()] if self._fill else []
        blocks = self._blocks + pending
        return np.vstack(blocks) if blocks else np.empty((0, len(self.signals) + 1))
