"""The recorder: what it gives back for the metrics is what it wrote, kept on disk, not in memory."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from orchestrator.cosim.recorder import Recorder
from orchestrator.signals import Signal


def test_columns_are_the_written_rows_read_back_from_unnamed_files_in_the_run_folder(tmp_path):
    signals = [Signal("angle", "rad", "deg", display_factor=180.0 / np.pi), Signal("count", type="Integer"),
               Signal("open", type="Boolean"), Signal("note", type="String")]
    recorder = Recorder(tmp_path / "results.csv", signals, block_rows=4)
    rng = np.random.default_rng(1)
    times, angles = np.arange(10) * 0.01, rng.normal(size=10)
    for start in range(0, 10, 4):  # blocks of 4, 4 and 2 rows, filled in place as the master does
        rows = min(4, 10 - start)
        for i in range(rows):
            recorder.block_time[i] = times[start + i]
            recorder.row_values[i][:] = [angles[start + i]]
            recorder.typed_rows["Integer"][i][:] = [start + i]
            recorder.typed_rows["Boolean"][i][:] = [(start + i) % 2]
            recorder.typed_rows["String"][i][:] = [f"row {start + i}"]
        recorder.write_block(rows)
    recorder.close()
    # the SI copy lives in files without a name: the run folder holds only results.csv
    assert [p.name for p in tmp_path.iterdir()] == ["results.csv"]
    columns = recorder.columns()
    np.testing.assert_array_equal(recorder.time(), times)
    np.testing.assert_array_equal(columns["angle"], angles)                  # bit for bit, SI units
    assert isinstance(columns["angle"].base, np.memmap)                      # read from disk, not a copy
    np.testing.assert_array_equal(columns["count"], np.arange(10))
    np.testing.assert_array_equal(columns["open"], np.arange(10) % 2 == 1)
    assert list(columns["note"]) == [f"row {i}" for i in range(10)]
    with open(tmp_path / "results.csv", newline="") as file:
        rows = list(csv.reader(file))
    assert rows[0] == ["time [s]", "angle [deg]", "count [1]", "open [1]", "note [1]"]
    np.testing.assert_array_equal([float(r[1]) for r in rows[1:]], angles * (180.0 / np.pi))


def test_the_writer_process_writes_the_text_formatting_in_the_master_would_and_names_a_failure(tmp_path):
    """results.csv comes from the writer process: byte for byte the row format applied to the
    values; a writer that cannot write its file makes close() raise an OSError naming it."""
    signals = [Signal("angle", "rad", "deg", display_factor=180.0 / np.pi)]
    values = [0.1, -2.5e-300, 1.0 / 3.0, -0.0, math.nan, -math.inf]
    recorder = Recorder(tmp_path / "results.csv", signals, block_rows=len(values))
    for i, value in enumerate(values):
        recorder.block_time[i] = i * 0.005
        recorder.row_values[i][:] = [value]
    recorder.write_block(len(values))
    recorder.close()
    expected = "time [s],angle [deg]\n" + "".join(
        "%.17g,%.17g\n" % (i * 0.005, value * (180.0 / np.pi)) for i, value in enumerate(values))
    assert (tmp_path / "results.csv").read_text() == expected

    blocked = tmp_path / "blocked"
    (blocked / "results.csv").mkdir(parents=True)  # a folder where the file should be
    recorder = Recorder(blocked / "results.csv", signals, block_rows=3)
    with pytest.raises(OSError, match="results.csv"):
        recorder.close()
