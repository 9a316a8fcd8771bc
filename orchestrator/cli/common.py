"""What the verbs share: the user-error exception, parameter overrides (``--set``,
``--params``), the real-time priority option, the progress bar and the HIL plant option.

Light on purpose: the parser imports this module, so nothing here imports numpy, scipy or
matplotlib at module level.
"""
from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from orchestrator.cosim.system import parse_value
from orchestrator.paths import component_fmu_path


class CliError(Exception):
    """A user error: printed as one line ``pamcosim: error: ...``, exit code 2."""


def add_rt_priority_option(p) -> None:
    p.add_argument("--rt-priority", type=int, default=0, metavar="P",
                   help="run the paced loop under SCHED_FIFO priority P (1-99; needs root or CAP_SYS_NICE)")


def check_rt_priority(priority: int, paced: bool) -> None:
    """Refuse --rt-priority without a paced run, or when the OS would refuse it (before any rig is touched)."""
    from orchestrator.cosim.pacing import RealTimeSchedulingRefused, realtime_scheduling

    if not priority:
        return
    if not paced:
        raise CliError("--rt-priority needs a paced run: give --real-time or --plant-port")
    try:
        with realtime_scheduling(priority):
            pass
    except RealTimeSchedulingRefused as error:
        raise CliError(f"--rt-priority {priority}: {error}") from None


def read_overrides(assignments, param_files) -> dict:
    """``--params`` files then ``--set`` assignments, as ``{"INSTANCE.PARAM": value}`` in order."""
    overrides = {}
    for file in param_files:
        if not file.is_file():
            raise CliError(f"--params: file not found: {file}")
        try:
            tables = tomllib.loads(file.read_text())
        except tomllib.TOMLDecodeError as error:
            raise CliError(f"--params {file}: malformed TOML: {error}") from None
        for instance, table in tables.items():
            if not isinstance(table, dict):
                raise CliError(f"--params {file}: {instance!r} must be a table [INSTANCE]")
            for name, value in table.items():
                overrides[f"{instance}.{name}"] = value
    for assignment in assignments:
        target, sep, text = assignment.partition("=")
        if not sep or "." not in target:
            raise CliError(f"--set {assignment!r}: expected INSTANCE.PARAM=VALUE")
        overrides[target.strip()] = parse_value(text.strip())
    return overrides


def apply_overrides(system, assignments, param_files) -> None:
    from orchestrator.cosim.system import ScenarioError

    try:
        for target, value in read_overrides(assignments, param_files).items():
            system.set_parameter(target, value)
    except ScenarioError as error:
        raise CliError(str(error)) from None


class ProgressBar:
    """A one-line progress bar on stderr (shown by the master only for runs longer than 1 s)."""

    def __init__(self, stream=None, width=30):
        # sys.stderr looked up now, not at import: a host (pytest's capture) may have replaced it since
        self.stream = stream if stream is not None else sys.stderr
        self.width, self.shown = width, False

    def __call__(self, t, stop):
        done = min(1.0, t / stop) if stop > 0 else 1.0
        filled = int(done * self.width)
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {t:7.2f}/{stop:.2f} s")
        self.stream.flush()
        self.shown = True

    def close(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def hil_plant(system, instance: str, port: str, fmus: Path, handshake_timeout: float):
    """A `HilSlave` on `port` that must carry exactly the signals of `instance`'s plant FMU."""
    from orchestrator.hil.schema import Schema
    from orchestrator.hil.slave import HilSlave

    if instance not in system.components:
        raise CliError(f"--plant-instance {instance!r}: no such component "
                       f"(components: {', '.join(sorted(system.components))})")
    component = system.components[instance]
    fmu = component_fmu_path(component.fmu, fmus)
    if not fmu.is_file():
        raise CliError(f"FMU not found: {fmu} (run `pamcosim build`; the rig's schema is checked against it)")
    if component.parameters:
        print(f"note: the rig has its own parameters; the scenario's {instance} parameters "
              f"({', '.join(sorted(component.parameters))}) are not applied", file=sys.stderr)
    return HilSlave(port, Schema.from_model_description(fmu), name=instance, step_size=component.step,
                    handshake_timeout=handshake_timeout)
