"""Run a scenario end to end: slaves, master, recorder, ``summary.json``, plots.

Every run writes one folder: ``results.csv``, ``summary.json`` and ``*.png``. The summary
is written however the run ends (completed, slave error, Ctrl-C).
"""
from __future__ import annotations

import json
import math
import platform
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Optional

import numpy as np

from orchestrator.cosim import metrics, plots
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.master import Master
from orchestrator.cosim.recorder import Recorder
from orchestrator.cosim.run_folder import claim, explain_undefined
from orchestrator.cosim.slave import Slave, SlaveError
from orchestrator.cosim.system import ScenarioError, System
from orchestrator.fmi.values import ParameterValueError, resolve_parameters
from orchestrator.paths import component_fmu_path
from orchestrator.signals import Signal


@dataclass
class RunResult:
    """A finished (or stopped) run.

    Attributes
    ----------
    time : ndarray
        Recorded times [s].
    signals : dict of str -> ndarray
        Every recorded signal in SI units, by reference ("inst.signal" or source name).
    units : dict of str -> Signal
    summary : dict
        The content of ``summary.json``.
    out_dir : Path
    """

    time: np.ndarray
    signals: dict
    units: dict
    summary: dict
    out_dir: Path
    figures: list = field(default_factory=list)

    @property
    def completed(self) -> bool:
        return self.summary["status"] == "completed"


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    found = {"python": platform.python_version()}
    for package in ("pam-cosim", "fmpy", "pythonfmu", "numpy", "scipy", "control", "numba", "pyserial"):
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = None
    return found


def recorded_references(system: System) -> list[str]:
    """Every connected signal, every tracked/plotted signal, every `record` entry, once each."""
    refs: list[str] = []

    def add(ref):
        if ref not in refs:
            refs.append(ref)

    for src, _ in system.connections:
        add(src)
    for tracked in system.tracking:
        for ref in (tracked.reference, tracked.measured, *tracked.control):
            add(ref)
    for plot in system.plots:
        for ref in plot.get("signals", []):
            add(ref)
    for section in system.estimates:
        for ref in section.signals:
            add(ref)
    for section in system.saturation:
        add(section.signal)
    for name, component in system.components.items():
        for signal in component.record:
            add(f"{name}.{signal}")
    return refs


def make_fmu_slaves(system: System, fmu_dir: Path, replace: Mapping[str, Slave]) -> dict:
    """One `FmuSlave` per component not in `replace`, with the inputs/outputs the run needs."""
    needed_out: dict[str, list] = {n: [] for n in system.components}
    needed_in: dict[str, list] = {n: [] for n in system.components}
    for ref in recorded_references(system):
        owner, signal = system.signal_owner(ref)
        if signal not in needed_out[owner]:
            needed_out[owner].append(signal)
    for _, dst in system.connections:
        owner, signal = system.signal_owner(dst)
        needed_in[owner].append(signal)
    slaves = {}
    for name, component in system.components.items():
        if name in replace:
            slaves[name] = replace[name]
            continue
        path = component_fmu_path(component.fmu, fmu_dir)
        if not path.is_file():
            raise SlaveError(f"FMU not found: {path} (run `pamcosim build`)")
        slaves[name] = FmuSlave(name, path, component.step, needed_in[name], needed_out[name])
        try:
            component.parameters = resolve_parameters(name, slaves[name].model_description, component.parameters)
        except ParameterValueError as error:
            raise ScenarioError(str(error)) from None
    return slaves


def run_system(system: System, out_dir: Path, fmu_dir: Path, *, stop_time: Optional[float] = None,
               replace: Optional[Mapping[str, Slave]] = None, real_time: bool = False,
               rt_priority: int = 0, progress: Optional[Callable[[float, float], None]] = None,
               plot: bool = True, wall_time_limit: Optional[float] = None) -> RunResult:
    """Set up every slave, run, and write ``results.csv``, ``summary.json`` and the plots.

    `replace` maps component names to slaves that take their place (a HIL rig); those get
    no parameters from the scenario (a rig has its own). `real_time` paces every macro step
    to the wall clock (`orchestrator.cosim.pacing.RealTimePacer`); it is implied by `replace`.
    `rt_priority` (1-99, needs the privilege) runs the paced loop, and only the loop, under
    SCHED_FIFO with that priority; a refusal raises `RealTimeSchedulingRefused` before it.
    `wall_time_limit` [s] ends a run that takes longer with an error status (`Master`).
    Errors in the scenario or in slave set-up raise (`ScenarioError`, `SlaveError`) before
    anything runs; errors while running end the run with a status in the summary.
    """
    replace = dict(replace or {})
    stop = system.stop_time if stop_time is None else float(stop_time)
    if not stop > 0:
        raise ScenarioError(f"stop time must be > 0 s, got {stop}")
    if rt_priority and not (real_time or replace):
        raise ScenarioError("a real-time priority needs a paced run (real time or a HIL rig)")
    slaves = make_fmu_slaves(system, fmu_dir, replace)
    with ExitStack() as held:
        try:
            out_dir = held.enter_context(claim(out_dir))
        except ScenarioError:
            _terminate(replace.values())  # a rig's port is open: it goes to its safe state
            raise
        return _run_claimed(system, slaves, out_dir, stop, replace, real_time, rt_priority, progress, plot,
                            wall_time_limit)


def _terminate(slaves) -> None:
    for slave in slaves:
        try:
            slave.terminate()
        except Exception:
            pass


def _run_claimed(system, slaves, out_dir, stop, replace, real_time, rt_priority, progress, plot,
                 wall_time_limit) -> RunResult:
    """`run_system` once the slaves exist and `out_dir` is held by this run."""
    from orchestrator.cosim.pacing import RealTimePacer, realtime_scheduling

    pacer = None
    try:
        # the rigs last: a rig's watchdog runs from its handshake, so nothing slow (FMU
        # instantiation) may come between the handshake and the first COMMAND
        for name, slave in sorted(slaves.items(), key=lambda item: item[0] in replace):
            slave.setup(0.0, {} if name in replace else system.components[name].parameters)
        master = Master(system, slaves, recorded_references(system), progress=progress,
                        wall_time_limit=wall_time_limit)
        if real_time or replace:
            pacer = master.pacer = RealTimePacer(master.macro_step)
        recorder = Recorder(out_dir / "results.csv", master.recorded_signals)
        try:
            with realtime_scheduling(rt_priority):
                outcome = master.run(stop, recorder)
        finally:
            recorder.close()
    finally:
        _terminate(slaves.values())
    data = recorder.data()
    refs = [s.name for s in master.recorded_signals]
    signals = {ref: data[:, i + 1] for i, ref in enumerate(refs)}
    units = {s.name: s for s in master.recorded_signals}
    summary = {
        "scenario": system.name,
        "description": system.description,
        "status": outcome["status"],
        "stop_time_s": stop,
        "end_time_s": outcome["end_time_s"],
        "wall_time_s": outcome["wall_time_s"],
        "real_time_factor": outcome["real_time_factor"],
        "mode": system.mode,
        "macro_step_s": master.macro_step,
        "samples": int(data.shape[0]),
        "versions": versions(),
        "parameters": {n: c.parameters for n, c in system.components.items() if n not in replace},
        "replaced_by_hil": sorted(replace),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    summary.update(tracking_metrics(system, data[:, 0], signals, units))
    summary.update(estimate_metrics(system, data[:, 0], signals, units))
    summary.update(saturation_metrics(system, data[:, 0], signals, units))
    if pacer is not None:
        summary["real_time"] = {**pacer.summary(), "scheduling": f"SCHED_FIFO {rt_priority}" if rt_priority
                                else "default"}
    for slave in slaves.values():
        statistics = getattr(slave, "statistics", None)
        if callable(statistics):
            summary.setdefault("hil", {})[slave.name] = statistics()
    explain_undefined(summary)
    (out_dir / "summary.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    result = RunResult(data[:, 0], signals, units, summary, out_dir)
    if plot and data.shape[0] > 1:
        result.figures = write_plots(system, result)
    return result


def _after(time_s: np.ndarray, after: float) -> np.ndarray:
    """Mask of the samples with t >= after (to 1 ps)."""
    return time_s >= after - 1e-12


def _between(time_s: np.ndarray, window: tuple) -> np.ndarray:
    """Mask of the samples with t0 <= t <= t1 (to 1 ps)."""
    return (time_s >= window[0] - 1e-12) & (time_s <= window[1] + 1e-12)


def _window_s(time_s: np.ndarray, after: float) -> list:
    return [float(after), float(time_s[-1]) if time_s.size else None]


def _unit_key(signal: Signal) -> str:
    return signal.shown_unit.replace("/", "_per_")


def tracking_metrics(system: System, time_s: np.ndarray, signals: dict, units: dict) -> dict:
    """``tracking`` / ``pressure_tracking`` sections: rmse, max |e|, overshoot per tracked signal.

    Keys carry the display unit (``rmse_deg``, ``rmse_bar``); metrics use the samples with
    t >= `after` of the tracked entry (stated in ``window_s``). With an ``overshoot_window``
    the overshoot is taken over that window only; with a ``hold_window`` [t0, t1] (a hold
    of the reference) the entry adds ``hold_mean_error_<unit>`` = mean of r - y over it (the
    offset) and ``hold_max_abs_error_<unit>`` = max |r - y| over it.
    """
    sections: dict = {}
    for tracked in system.tracking:
        measured = units[tracked.measured]
        factor = measured.display_factor
        unit = _unit_key(measured)
        mask = _after(time_s, tracked.after)
        r = signals[tracked.reference][mask] * factor
        y = signals[tracked.measured][mask] * factor
        in_window = _between(time_s, tracked.overshoot_window) if tracked.overshoot_window else mask
        entry = {
            f"rmse_{unit}": metrics.rmse(r, y),
            f"max_abs_error_{unit}": metrics.max_abs_error(r, y),
            "overshoot_pct": metrics.overshoot_pct(signals[tracked.reference][in_window] * factor,
                                                   signals[tracked.measured][in_window] * factor),
            "window_s": _window_s(time_s, tracked.after),
            "reference": tracked.reference,
            "measured": tracked.measured,
        }
        if tracked.overshoot_window:
            entry["overshoot_window_s"] = list(tracked.overshoot_window)
        if tracked.hold_window:
            hold = _between(time_s, tracked.hold_window)
            r_hold, y_hold = signals[tracked.reference][hold] * factor, signals[tracked.measured][hold] * factor
            entry[f"hold_mean_error_{unit}"] = metrics.mean_error(r_hold, y_hold)
            entry[f"hold_max_abs_error_{unit}"] = metrics.max_abs_error(r_hold, y_hold)
            entry["hold_window_s"] = list(tracked.hold_window)
        sections.setdefault(tracked.group, {})[tracked.name] = entry
    for group in sections:
        sections[group]["note"] = "metrics over window_s of each entry (samples with t >= window start)"
    return sections


def estimate_metrics(system: System, time_s: np.ndarray, signals: dict, units: dict) -> dict:
    """``estimates`` section: one entry per ``[estimates.<name>]`` of the scenario.

    Over the samples with t >= `after`, with theta(k) the row of the entry's signals at
    sample k (display units) and theta_ref its ``reference`` (or, without one, the mean of
    each signal over the window, written ``"reference": "window mean"``):

    - ``parameter_rms_deviation``: sqrt(mean over samples and signals of (theta - theta_ref)^2),
      `metrics.parameter_rms_deviation` (models.md A.9 "param RMS dev");
    - ``max_abs_deviation``: max over samples and signals of |theta - theta_ref|;
    - with a reference: ``relative_error_final`` = ||theta(end) - theta_ref|| / ||theta_ref||
      and ``relative_error_max`` (its largest value in the window), and with a
      ``settle_tolerance`` ``settling_time_s``, the first time from which that relative
      error stays <= the tolerance to the end (`metrics.settling_time`; null: not settled).
    """
    entries: dict = {}
    for section in system.estimates:
        mask = _after(time_s, section.after)
        theta = np.column_stack([signals[ref][mask] * units[ref].display_factor for ref in section.signals])
        entry = {
            "parameter_rms_deviation": metrics.parameter_rms_deviation(theta, section.reference),
            "max_abs_deviation": metrics.max_abs_parameter_deviation(theta, section.reference),
        }
        if section.reference is not None and theta.shape[0]:
            relative = metrics.relative_parameter_error(theta, section.reference)
            entry["relative_error_final"] = float(relative[-1])
            entry["relative_error_max"] = float(relative.max())
            if section.settle_tolerance is not None:
                settled = metrics.settling_time(time_s[mask], relative, section.settle_tolerance)
                entry["settling_time_s"] = settled if math.isfinite(settled) else None
                entry["settle_tolerance"] = section.settle_tolerance
        if section.reference is not None:
            entry["reference"], entry["reference_values"] = "given", list(section.reference)
        else:
            means = theta.mean(axis=0).tolist() if theta.shape[0] else [float("nan")] * theta.shape[1]
            entry["reference"], entry["reference_values"] = "window mean", means
        entry["window_s"] = _window_s(time_s, section.after)
        entry["signals"] = list(section.signals)
        entries[section.name] = entry
    if not entries:
        return {}
    entries["note"] = ("over window_s: parameter_rms_deviation = sqrt(mean over samples and signals of "
                       "(estimate - reference)^2); relative errors use Euclidean norms over the signals")
    return {"estimates": entries}


def saturation_metrics(system: System, time_s: np.ndarray, signals: dict, units: dict) -> dict:
    """``saturation`` section: one entry per ``[saturation.<name>]`` of the scenario.

    Over the samples with t >= `after`, on the signal in its display unit:
    ``saturated_fraction`` (share of samples within `tolerance` of `low` or `high`,
    `metrics.saturated_fraction`; default tolerance 1e-9 (high - low)) and
    ``total_variation_<unit>`` = sum |u(k+1) - u(k)| (`metrics.total_variation`).
    """
    entries: dict = {}
    for section in system.saturation:
        signal = units[section.signal]
        mask = _after(time_s, section.after)
        u = signals[section.signal][mask] * signal.display_factor
        tolerance = section.tolerance if section.tolerance is not None else 1e-9 * (section.high - section.low)
        entries[section.name] = {
            "saturated_fraction": metrics.saturated_fraction(u, section.low, section.high, tolerance),
            f"total_variation_{_unit_key(signal)}": metrics.total_variation(u),
            "low": section.low,
            "high": section.high,
            "tolerance": tolerance,
            "window_s": _window_s(time_s, section.after),
            "signal": section.signal,
        }
    if not entries:
        return {}
    entries["note"] = ("over window_s: saturated_fraction = share of samples at low or high (within tolerance); "
                       "total_variation = sum of |u(k+1) - u(k)|")
    return {"saturation": entries}


def write_plots(system: System, result: RunResult) -> list[Path]:
    figures = []
    t = result.time
    for tracked in system.tracking:
        ref, meas = result.units[tracked.reference], result.units[tracked.measured]
        controls = [(result.units[c], plots.display(result.units[c], result.signals[c])) for c in tracked.control]
        figures.append(plots.tracking_figure(
            result.out_dir / f"{tracked.group}_{tracked.name}.png", f"{system.name}: {tracked.name}", t,
            (ref, plots.display(ref, result.signals[tracked.reference])),
            (meas, plots.display(meas, result.signals[tracked.measured])), controls))
    for spec in system.plots:
        series = [(result.units[r], plots.display(result.units[r], result.signals[r])) for r in spec["signals"]]
        figures.append(plots.signals_figure(result.out_dir / spec.get("file", "signals.png"),
                                            spec.get("title", system.name), t, series))
    if not figures:
        series = [(result.units[r], plots.display(result.units[r], result.signals[r])) for r in result.signals]
        figures.append(plots.signals_figure(result.out_dir / "signals.png", system.name, t, series))
    return figures


#: the summary.json sections that hold metrics
SUMMARY_METRICS_GROUPS = ("tracking", "pressure_tracking", "estimates", "saturation")
#: numbers in those sections that repeat the scenario's settings rather than measure the run
_SETTINGS_KEYS = {"settle_tolerance", "low", "high", "tolerance"}


def scalar_metrics(summary: dict) -> dict:
    """Every number a run measured, flat: ``"tracking.joint1.rmse_deg" -> 0.75`` (the
    metrics sections in order; the settings they repeat and lists left out)."""
    found = {}
    for group in SUMMARY_METRICS_GROUPS:
        for name, entry in summary.get(group, {}).items():
            if not isinstance(entry, dict):
                continue
            for key, value in entry.items():
                if isinstance(value, str) and value in ("inf", "-inf", "nan"):
                    value = float(value)
                if isinstance(value, (int, float)) and not isinstance(value, bool) and key not in _SETTINGS_KEYS:
                    found[f"{group}.{name}.{key}"] = float(value)
    return found


def json_safe(value):
    """JSON has no inf/NaN: write them as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value
