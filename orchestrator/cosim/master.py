"""The co-simulation master: fixed-step, multi-rate, Gauss-Seidel or Jacobi.

Time grid: the macro step h is the greatest common step of all slaves; a slave with
step n·h is stepped at every n-th macro step (at start times that are multiples of its
step) and its outputs are held in between.

Per macro step from t to t + h:

- **Gauss-Seidel** (default): the due slaves are stepped one after the other in the
  system's order; each reads the newest outputs, so a slave after another in a loop sees
  that slave's output at t + h (no extra delay).
- **Jacobi**: every due slave reads the outputs as they were at t, then all step. In a
  feedback loop this adds one macro step of delay on the connections that Gauss-Seidel
  feeds forward (the test of the link model under a P controller checks this exactly).

Order for Gauss-Seidel: topological order of the connection graph; in a feedback loop,
the scenario's ``order`` (or, without one, the order in which components are declared)
decides. Controllers should come before the plants they drive: a controller stepping
over [t, t + h] reads y(t) and its command is applied by the plant over the same step.
Components without connected inputs (reference sources) are stepped last: an FMU's
output after doStep(t, h) belongs to t + h, so stepping a source last lets its consumers
sample the reference at their step's start time t, in both modes.

Every slave is stepped through the function its `Slave.stepper` returns, bound once to
one preallocated value vector (each slave's outputs are a slice of it); the master knows
no slave type. The FMU slave's stepper gathers its inputs straight into the FMU's ctypes
buffer and lets fmi2GetReal write into the vector, so the hot loop allocates nothing. In
Jacobi mode the inputs are gathered from a copy of the vector taken at the start of the
macro step.
"""
from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping, Optional

import numpy as np

from orchestrator.cosim.recorder import Recorder
from orchestrator.cosim.result import RunOutcome, RunStatus
from orchestrator.cosim.slave import Slave, SlaveError
from orchestrator.cosim.system import ScenarioError, System
from orchestrator.signals import Signal


def common_step(steps) -> float:
    """Largest h such that every step is an integer multiple of h (within 1e-9 relative)."""
    h = min(steps)
    for divisor in range(1, 1001):
        candidate = h / divisor
        if all(abs(s / candidate - round(s / candidate)) < 1e-9 * (s / candidate) + 1e-12 for s in steps):
            return candidate
    raise ScenarioError(f"communication steps {sorted(set(steps))} have no common macro step")


def gauss_seidel_order(system: System) -> list[str]:
    """Topological order of the components; cycles broken by `system.order` / declaration order."""
    names = list(system.components)
    fed = {system.signal_owner(dst)[0] for _, dst in system.connections}
    free = [n for n in names if n not in fed]
    names = [n for n in names if n in fed]
    priority = {n: i for i, n in enumerate(system.order + [n for n in names if n not in system.order])}
    edges = {n: set() for n in names}
    for src, dst in system.connections:
        s_owner, d_owner = system.signal_owner(src)[0], system.signal_owner(dst)[0]
        if s_owner in edges and s_owner != d_owner:
            edges[s_owner].add(d_owner)
    indegree = {n: 0 for n in names}
    for n in names:
        for m in edges[n]:
            indegree[m] += 1
    remaining, order = set(names), []
    while remaining:
        ready = [n for n in remaining if indegree[n] == 0]
        pick = min(ready or remaining, key=priority.__getitem__)
        order.append(pick)
        remaining.discard(pick)
        for m in edges[pick]:
            indegree[m] -= 1
    return order + free


@dataclass
class _Port:
    """A slave wired into the master: where its inputs come from, where its outputs go."""

    slave: Slave
    every: int                 # stepped every `every` macro steps
    input_index: np.ndarray    # indices into the master's value vector
    output_start: int
    output_stop: int


class _WallTimeLimitExceeded(Exception):
    """Raised inside `Master.run` when the run's wall-time limit is crossed."""


class _Stopped(Exception):
    """The hot loop ended early at simulated time `t` [s] because of `cause`."""

    def __init__(self, t: float, cause: BaseException):
        super().__init__(t, cause)
        self.t, self.cause = float(t), cause


class Master:
    """Run a `System` whose slaves are given (FMUs, HIL rigs) on a fixed time grid.

    Parameters
    ----------
    system : System
    slaves : mapping of component name -> Slave (already `setup`)
    recorded : list of str
        Signal references ("inst.signal" or source name) to record, in column order.
    pacer : object with ``wait_next()`` and ``summary()``, optional
        Real-time pacing (one call per macro step).
    progress : callable(t, stop_time), optional
    wall_time_limit : float, optional
        Longest wall time a `run` may take [s]; a run that takes longer ends with an
        error status at the macro step that crosses it (checked every 16 steps), with
        every sample up to there recorded. A hung call inside a slave is not interrupted.
    """

    def __init__(self, system: System, slaves: Mapping[str, Slave], recorded: list[str],
                 pacer=None, progress: Optional[Callable[[float, float], None]] = None,
                 wall_time_limit: Optional[float] = None):
        if wall_time_limit is not None and not wall_time_limit > 0:
            raise ScenarioError(f"wall-time limit must be > 0 s, got {wall_time_limit!r}")
        self.system = system
        self.slaves = dict(slaves)
        self.pacer = pacer
        self.progress = progress
        self.wall_time_limit = wall_time_limit
        steps = [s.step_size for s in self.slaves.values()]
        self.macro_step = common_step(steps)
        # value vector: [outputs of each slave..., start values of unconnected inputs...]
        index: dict[str, int] = {}
        signals: dict[str, Signal] = {}
        position = 0
        spans = {}
        for name, slave in self.slaves.items():
            spans[name] = (position, position + len(slave.outputs))
            for output in slave.outputs:
                index[f"{name}.{output.name}"] = position
                signals[f"{name}.{output.name}"] = output
                position += 1
        feeds = dict((dst, src) for src, dst in system.connections)
        constants = []
        self.ports: list[_Port] = []
        order = gauss_seidel_order(system)
        for name in order:
            slave = self.slaves[name]
            declared = {s.name: s for s in slave.inputs}
            for dst, src in feeds.items():
                owner, sig = dst.partition(".")[::2]
                if owner == name and sig not in declared:
                    raise ScenarioError(f"{system.name}: {dst} is not an input of {name} "
                                        f"(inputs: {', '.join(declared)})")
            gather = []
            for wanted in slave.inputs:
                ref = f"{name}.{wanted.name}"
                if ref in feeds:
                    src = feeds[ref]
                    if src not in index:
                        raise ScenarioError(f"{system.name}: {src} (connected to {ref}) is not an output")
                    if signals[src].unit != wanted.unit:
                        raise ScenarioError(f"{system.name}: unit mismatch {src} [{signals[src].unit}] -> "
                                            f"{ref} [{wanted.unit}]")
                    gather.append(index[src])
                else:
                    gather.append(len(constants))  # resolved below
                    constants.append((len(self.ports), len(gather) - 1, wanted.start))
            every = int(round(slave.step_size / self.macro_step))
            if abs(every * self.macro_step - slave.step_size) > 1e-9 * slave.step_size:
                raise ScenarioError(f"{system.name}: step {slave.step_size} s of {name} is not a multiple "
                                    f"of the macro step {self.macro_step} s")
            self.ports.append(_Port(slave, every, np.array(gather, dtype=np.intp), *spans[name]))
        self.values = np.zeros(position + len(constants))
        for k, (port_i, slot, start) in enumerate(constants):
            self.ports[port_i].input_index[slot] = position + k
            self.values[position + k] = start
        self._previous = np.empty_like(self.values)
        # Jacobi: every slave reads the vector as it was at the start of the macro step
        source = self._previous if system.mode == "jacobi" else self.values
        self._steppers = [port.slave.stepper(source, port.input_index,
                                             self.values[port.output_start:port.output_stop])
                          for port in self.ports]
        missing = [r for r in recorded if r not in index]
        if missing:
            raise ScenarioError(f"{system.name}: cannot record {', '.join(missing)}: not an output")
        self.recorded_signals = [Signal(r, signals[r].unit, signals[r].display_unit, signals[r].description,
                                        0.0, signals[r].display_factor) for r in recorded]
        self.record_index = np.array([index[r] for r in recorded], dtype=np.intp)

    def run(self, stop_time: float, recorder: Recorder, start_time: float = 0.0) -> RunOutcome:
        """Step from `start_time` to `stop_time` [s], recording every macro step.

        Never raises for a slave error, the wall-time limit or Ctrl-C: the outcome says how
        the run ended, and every sample up to there is in `recorder`.
        """
        h = self.macro_step
        grid = start_time + h * np.arange(int(round((stop_time - start_time) / h)) + 1)
        for port in self.ports:
            self.values[port.output_start:port.output_stop] = port.slave.get_outputs()
        # Ctrl-C must not land inside an FMU call (a Python FMU would turn it into fmi2Fatal):
        # the handler only asks the loop to stop at the next macro step.
        stop_requested: list = []
        previous_handler = None
        if threading.current_thread() is threading.main_thread():
            previous_handler = signal.signal(signal.SIGINT, lambda *_: stop_requested.append(True))
        wall_start = time.perf_counter()
        status, message = RunStatus.COMPLETED, ""
        try:
            t = self._loop(grid, recorder, stop_time, stop_requested, wall_start)
        except _Stopped as stopped:
            t = stopped.t
            status, message = self._classify(stopped.cause)
        finally:
            if previous_handler is not None:
                signal.signal(signal.SIGINT, previous_handler)
        wall = time.perf_counter() - wall_start
        if self.progress is not None and wall > 1.0:
            self.progress(t, stop_time)
        return RunOutcome(status, t, wall, message, float(start_time))

    def _classify(self, cause: BaseException) -> tuple[RunStatus, str]:
        """Status and message of a run the loop left because of `cause`."""
        if isinstance(cause, KeyboardInterrupt):
            return RunStatus.INTERRUPTED, ""
        if isinstance(cause, _WallTimeLimitExceeded):
            return RunStatus.FAILED, f"wall-time limit of {self.wall_time_limit:g} s exceeded"
        if isinstance(cause, (SlaveError, ScenarioError, OSError, ValueError)):
            return RunStatus.FAILED, str(cause)
        return RunStatus.FAILED, f"{type(cause).__name__}: {cause}"

    def _loop(self, grid: np.ndarray, recorder: Recorder, stop_time: float, stop_requested: list,
              wall_start: float) -> float:
        """The hot loop over the macro steps of `grid`; returns the last time reached [s].

        Raises `_Stopped` with the time and the cause when a step fails, the wall-time
        limit is crossed or Ctrl-C was pressed. Everything it touches per step is bound to
        a local name first; the recorder's block is filled in place and written as it fills.
        """
        h = self.macro_step
        values, previous = self.values, self._previous
        jacobi = self.system.mode == "jacobi"
        plan = [(port.every, port.every * h, step) for port, step in zip(self.ports, self._steppers)]
        row_index = self.record_index
        pacer, progress = self.pacer, self.progress
        block_time, row_values, block_rows = recorder.block_time, recorder.row_values, len(recorder.row_values)
        next_progress = wall_start + 1.0
        wall_deadline = math.inf if self.wall_time_limit is None else wall_start + self.wall_time_limit
        times = grid.tolist()  # Python floats: cheaper to index and to pass than numpy scalars
        t = times[0]
        block_time[0] = t
        values.take(row_index, out=row_values[0])
        fill = 1
        if pacer is not None:
            pacer.start()
        try:
            for k in range(len(times) - 1):
                t = times[k]
                if stop_requested:
                    raise KeyboardInterrupt
                if jacobi:
                    np.copyto(previous, values)
                for every, step_size, step in plan:
                    if not k % every:
                        step(t, step_size)
                t = times[k + 1]
                if fill == block_rows:
                    recorder.write_block(fill)
                    fill = 0
                block_time[fill] = t
                values.take(row_index, out=row_values[fill])
                fill += 1
                if pacer is not None:
                    pacer.wait_next()
                if k % 16 == 0 and time.perf_counter() > wall_deadline:
                    raise _WallTimeLimitExceeded
                if progress is not None and k % 64 == 0:
                    now = time.perf_counter()
                    if now >= next_progress:
                        progress(t, stop_time)
                        next_progress = now + 0.2
        except (Exception, KeyboardInterrupt) as cause:  # the run ends with its summary either way
            raise _Stopped(t, cause) from cause
        finally:
            recorder.write_block(fill)
        return float(t)
