"""Cross-check our master against an independent C++ FMI master: OSP libcosim (libcosimpy)
or Ecos (ecospy).

Each runs the same SSP archive. The fixed-step algorithms of both step every slave over the
same interval and then transfer outputs to inputs, i.e. Jacobi; our master runs in Jacobi
mode for the comparison (Gauss-Seidel differs from it by design). The deviation per signal
is max |ours - theirs| over the run, relative to max |ours|.

libcosim applies every inline parameter binding of the SSP. Ecos gathers the bindings into
named parameter sets and applies one only when `init` is given its name; our exports put
every binding in one set named after the system (`orchestrator.interop.ssp.parameter_set_name`).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from orchestrator.cosim.runner import recorded_references, run_system
from orchestrator.interop.ssp import export_ssp, parameter_set_name, read_ssp, remove_extraction
from orchestrator.cosim.system import ScenarioError, System, load_scenario, scenario_names

#: the independent masters `crosscheck` can compare with
MASTERS = ("libcosim", "ecos")


def closed_loop_scenarios() -> list[str]:
    """Every shipped scenario with a controller in it (feedback through FMUs)."""
    return [name for name in scenario_names()
            if any("Controller" in c.fmu for c in load_scenario(name).components.values())]


def single_step(system: System, master: str) -> float:
    """The one communication step [s] of all components (the SSP loaders of both masters
    have one step for the whole system, so components with different steps cannot be compared)."""
    steps = {c.step for c in system.components.values()}
    if len(steps) != 1:
        raise ScenarioError(f"{system.name}: components have different steps {sorted(steps)}; {master}'s SSP "
                            "loader has one step for all, so the systems would not be the same")
    return steps.pop()


def run_libcosim(ssp_path: Path, system: System, references: list[str], stop_time: float) -> np.ndarray:
    """Values of `references` after each macro step of libcosim, shape (steps, len(references))."""
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError:
        raise ScenarioError("libcosimpy is not installed: pip install 'pam-cosim[interop]'") from None
    step = single_step(system, "libcosim")
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp_path), int(round(step * 1e9)))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    columns = []
    for ref in references:
        owner, signal = system.signal_owner(ref)
        index = execution.slave_index_from_instance_name(owner)
        by_name = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
                   for v in execution.slave_variables(index)}
        columns.append((index, by_name[signal]))
    n_steps = int(round(stop_time / step))
    values = np.empty((n_steps, len(references)))
    for k in range(n_steps):
        execution.step(1)
        for j, (index, vr) in enumerate(columns):
            values[k, j] = observer.last_real_values(index, [vr])[0]
    execution.stop()
    return values


def run_ecos(ssp_path: Path, system: System, references: list[str], stop_time: float) -> np.ndarray:
    """Values of `references` after each macro step of Ecos, shape (steps, len(references)).

    Ecos runs in this process, so its FMUs find Python as in any Python program (the host
    environment of `pamcosim host-env` is for hosts that are not Python programs)."""
    try:
        from ecospy import EcosLib, EcosSimulation
    except ImportError:
        raise ScenarioError("ecospy is not installed: pip install 'pam-cosim[interop]'") from None
    except OSError as error:  # its binary links libtbb.so.12
        raise ScenarioError(f"ecospy cannot load its library ({error}); on Debian: apt-get install libtbb12") from None
    step = single_step(system, "Ecos")
    EcosLib.set_log_level("warn")
    simulation = EcosSimulation(step_size=step, ssp_path=str(ssp_path))
    try:
        if not simulation.init(parameter_set=parameter_set_name(system)):
            raise ScenarioError(f"Ecos could not initialise {ssp_path.name}: {EcosLib.get_last_error()}")
        identifiers = ["::".join(system.signal_owner(ref)) for ref in references]
        n_steps = int(round(stop_time / step))
        values = np.empty((n_steps, len(references)))
        for k in range(n_steps):
            simulation.step(1)
            values[k] = [simulation.get_real(identifier) for identifier in identifiers]
        simulation.terminate()
    finally:
        simulation.free()
    return values


def crosscheck(system: System, fmu_dir: Path, stop_time: float | None = None, master: str = "libcosim") -> dict:
    """Run `system` in our master (Jacobi) and in `master` (one of `MASTERS`) from one SSP file.

    Returns ``{"master": ..., "signals": {ref: {"max_abs": ..., "max_relative": ...}},
    "max_relative_deviation": ..., "steps": ...}``.
    """
    if master not in MASTERS:
        raise ScenarioError(f"unknown master {master!r}; choose one of {', '.join(MASTERS)}")
    stop = system.stop_time if stop_time is None else stop_time
    with tempfile.TemporaryDirectory(prefix="pamcosim_crosscheck_") as tmp:
        tmp = Path(tmp)
        ssp_path = export_ssp(system, tmp / f"{system.name}.ssp", fmu_dir)
        ours_system = read_ssp(ssp_path)
        ours_system.mode = "jacobi"
        try:
            ours = run_system(ours_system, tmp / "ours", fmu_dir, stop_time=stop, plot=False)
        finally:
            remove_extraction(ours_system)
        if not ours.completed:
            raise ScenarioError(f"our master did not complete: {ours.summary['status']}")
        references = recorded_references(ours_system)
        run_theirs = run_libcosim if master == "libcosim" else run_ecos
        theirs = run_theirs(ssp_path, ours_system, references, stop)
    report = {}
    worst = 0.0
    for j, ref in enumerate(references):
        a = ours.signals[ref][1:]
        b = theirs[:, j]
        max_abs = float(np.max(np.abs(a - b)))
        scale = float(np.max(np.abs(a)))
        relative = max_abs / scale if scale > 0 else max_abs
        report[ref] = {"max_abs": max_abs, "max_relative": relative}
        worst = max(worst, relative)
    return {"master": master, "signals": report, "max_relative_deviation": worst, "steps": len(theirs)}
