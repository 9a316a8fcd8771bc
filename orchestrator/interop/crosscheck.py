"""Cross-check our master against an independent FMI master: OSP libcosim (libcosimpy).

Both run the same SSP archive. libcosim's fixed-step algorithm steps every slave over the
same interval and then transfers outputs to inputs, i.e. Jacobi; our master runs in
Jacobi mode for the comparison (Gauss-Seidel differs from it by design). The deviation
per signal is max |ours - libcosim| over the run, relative to max |ours|.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from orchestrator.cosim.runner import recorded_references, run_system
from orchestrator.cosim.system import ScenarioError, System
from orchestrator.interop.ssp import export_ssp, read_ssp, remove_extraction


def run_libcosim(ssp_path: Path, system: System, references: list[str], stop_time: float) -> np.ndarray:
    """Values of `references` after each macro step of libcosim, shape (steps, len(references))."""
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError:
        raise ScenarioError("libcosimpy is not installed: pip install 'pam-cosim[interop]'") from None
    steps = {c.step for c in system.components.values()}
    if len(steps) != 1:
        raise ScenarioError(f"{system.name}: components have different steps {sorted(steps)}; libcosim's SSP "
                            "loader has one step for all, so the systems would not be the same")
    step = steps.pop()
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


def crosscheck(system: System, fmu_dir: Path, stop_time: float | None = None) -> dict:
    """Run `system` in our master (Jacobi) and in libcosim from one SSP file.

    Returns ``{"signals": {ref: {"max_abs": ..., "max_relative": ...}}, "max_relative_deviation": ...}``.
    """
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
        theirs = run_libcosim(ssp_path, ours_system, references, stop)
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
    return {"signals": report, "max_relative_deviation": worst, "steps": len(theirs)}
