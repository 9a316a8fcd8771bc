"""What a Dask worker does for one run of a sweep.

The client sends the FMU files once per worker (a broadcast, keyed by their SHA-256);
`local_copy` writes each into a per-user cache folder the first time and finds it there
afterwards, and `orchestrator.cosim.fmu_slave` keeps one extraction per FMU file for the life
of the process, so a worker unpacks each FMU once however many runs it does. The data
files a run reads (a CSV source, a CSV trajectory) travel with the run the same way and
replace the client's paths in the run's parameters.

`execute_run` runs the scenario in a temporary folder and returns its files and summary;
the client writes them into the sweep's output folder. Nothing assumes a shared file
system, so the same code serves a local cluster and remote workers. Runs in one process
are serialised by a lock: all pythonfmu FMUs of a process share one interpreter, so a
worker started with several threads does runs one after the other (start workers with
``--nthreads 1`` and as many processes as cores).
"""
from __future__ import annotations

import copy
import hashlib
import os
import shutil
import socket
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from fmus.common.files import write_atomically

#: one run at a time per process (see the module docstring)
_RUN_LOCK = threading.Lock()


def cache_folder() -> Path:
    """Where workers keep the files a client sent: ``$PAMCOSIM_SWEEP_CACHE`` or
    ``$XDG_CACHE_HOME/pam-cosim/sweep-files`` (``~/.cache`` by default)."""
    configured = os.environ.get("PAMCOSIM_SWEEP_CACHE")
    if configured:
        return Path(configured)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pam-cosim" / "sweep-files"


@dataclass(frozen=True)
class SentFile:
    """A file sent to the workers (an FMU, a CSV a run reads): its name, SHA-256 and bytes."""

    name: str
    sha256: str
    content: bytes

    @classmethod
    def read(cls, path: Path) -> "SentFile":
        content = Path(path).read_bytes()
        return cls(Path(path).name, hashlib.sha256(content).hexdigest(), content)


def local_copy(sent: SentFile) -> Path:
    """The worker-local path of `sent`: written once (atomically) into the cache folder."""
    path = cache_folder() / sent.sha256 / sent.name
    if not path.is_file():
        write_atomically(path, sent.content)
    return path


@dataclass(frozen=True)
class RunTask:
    """One run as sent to a worker."""

    key: str
    system: object          # orchestrator.cosim.system.System with the fixed overrides applied
    parameters: dict        # target -> value of this run
    stop_time: float | None
    plots: bool
    wall_time_limit: float | None = None  # [s]; a run taking longer fails
    inputs: dict = field(default_factory=dict)  # target naming a data file -> SentFile


def execute_run(task: RunTask, fmus: dict) -> dict:
    """Run `task` and return its outcome (never raises for a failed run).

    `fmus` maps component names to the `SentFile` of the FMU they use. The outcome holds
    ``status`` ("completed" or "failed"), ``error`` (None or the message), ``summary``
    (the run's summary.json content, None if it never started), ``files`` (name -> bytes
    of every file the run wrote: results.csv up to a fault, summary.json, plots),
    ``wall_time_s`` and ``worker`` (host, pid, FMU extractions held by the process).
    """
    from orchestrator.cosim import fmu_slave
    from orchestrator.cosim.runner import run_system

    with _RUN_LOCK:
        started = time.perf_counter()
        status, error, summary, files = "failed", None, None, {}
        folder = Path(tempfile.mkdtemp(prefix="pamcosim_sweep_run_"))
        try:
            system = copy.deepcopy(task.system)
            for name, fmu in fmus.items():
                system.components[name].fmu = str(local_copy(fmu))
            for target, value in task.parameters.items():
                system.set_parameter(target, value)
            for target, sent in task.inputs.items():
                system.set_parameter(target, str(local_copy(sent)))
            result = run_system(system, folder, folder, stop_time=task.stop_time, plot=task.plots,
                                wall_time_limit=task.wall_time_limit)
            summary = result.summary
            if result.completed:
                status = "completed"
            else:
                error = result.outcome.describe()
        except Exception as exception:  # a bad value, an FMU that refuses: recorded, not raised
            error = f"{type(exception).__name__}: {exception}"
            if not isinstance(exception, (ValueError, RuntimeError)):  # not a ScenarioError/SlaveError: a bug
                error += "\n" + traceback.format_exc()
        finally:
            for path in sorted(folder.glob("*")):
                if path.is_file():
                    files[path.name] = path.read_bytes()
            shutil.rmtree(folder, ignore_errors=True)
        return {
            "key": task.key,
            "status": status,
            "error": error,
            "summary": summary,
            "files": files,
            "wall_time_s": time.perf_counter() - started,
            "worker": {"host": socket.gethostname(), "pid": os.getpid(),
                       "fmu_extractions": fmu_slave.extraction_count()},
        }
