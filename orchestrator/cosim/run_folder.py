"""The output folder of a run: one run at a time, and a reason for every metric it cannot give.

`claim` holds an exclusive ``flock`` on the folder itself while a run writes into it (the
lock lives on the open directory, so it leaves no file behind and vanishes with the process,
even on SIGKILL); a second run into the same folder is refused at once with `RunFolderBusy`.

`explain_undefined` replaces each NaN metric of a summary (or NaN in a list, such as the
window mean of no samples) by ``null`` and states why it has
no value under ``undefined`` in the same entry (JSON has no NaN, and "nan" says nothing).
"""
from __future__ import annotations

import errno
import fcntl
import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from orchestrator.cosim.system import ScenarioError


class RunFolderBusy(ScenarioError):
    """Another run is writing into the output folder."""


@contextmanager
def claim(out_dir: Path) -> Iterator[Path]:
    """Create `out_dir` if needed and hold it for this run; raises `RunFolderBusy` (another
    run holds it) or `ScenarioError` (it is a file, or cannot be created)."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ScenarioError(f"output folder {out_dir} is a file, not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        descriptor = os.open(out_dir, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as error:
        raise ScenarioError(f"output folder {out_dir}: {error.strerror}") from None
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise RunFolderBusy(f"output folder {out_dir} is in use by another run; give another --out "
                                    "or wait for it to finish") from None
            raise
        yield out_dir
    finally:
        os.close(descriptor)


#: the metrics sections of a summary
METRICS_GROUPS = ("tracking", "pressure_tracking", "estimates", "saturation")


def undefined_reason(entry: dict, summary: dict) -> str:
    """Why the metrics of `entry` (a metrics section entry with ``window_s``) have no value."""
    start, end = (entry.get("window_s") or [None, None])[:2]
    run_end = summary.get("end_time_s")
    if start is not None and run_end is not None and start > run_end + 1e-12:
        return (f"no samples in the metrics window: it starts at {start:g} s (the scenario's 'after') "
                f"but the run ended at {run_end:g} s; run longer than {start:g} s")
    if summary.get("samples", 0) <= 1:
        return "the run recorded no samples beyond t = 0"
    return "not defined for these samples (e.g. a reference without a step, or a constant signal)"


def explain_undefined(summary: dict) -> dict:
    """`summary` with every NaN metric set to None and explained in its entry's ``undefined``."""
    for group in METRICS_GROUPS:
        for entry in summary.get(group, {}).values():
            if not isinstance(entry, dict):
                continue
            missing = [k for k, v in entry.items() if _has_nan(v)]
            if missing:
                for key in missing:
                    value = entry[key]
                    entry[key] = [None if _has_nan(v) else v for v in value] if isinstance(value, list) else None
                entry["undefined"] = {"metrics": missing, "reason": undefined_reason(entry, summary)}
    return summary


def _has_nan(value) -> bool:
    """A NaN, or a list holding one."""
    if isinstance(value, list):
        return any(_has_nan(v) for v in value)
    return isinstance(value, float) and math.isnan(value)
