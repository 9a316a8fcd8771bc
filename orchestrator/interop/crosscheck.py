"""Cross-check our master against an independent FMI master: OSP libcosim (libcosimpy).

Both run the same SSP archive. libcosim's fixed-step algorithm steps every slave over the
same interval and then transfers outputs to inputs, i.e. Jacobi; our master runs in
Jacobi mode for the comparison (Gauss-Seidel differs from it by design). The deviation
per signal is max |ours - libcosim| over the run, relative to max |ours|: for Reals,
Integers, Enumerations and Booleans (as 1 and 0) alike; for a String, the number of
samples that differ (and their fraction). A system that records nothing (one FMU without
connections, say) is compared on every output of every component.

libcosim ignores FMI 2.0 Enumeration variables (it logs "Enumeration variable type not
supported" and refuses an SSP connector to one), so recorded Enumerations are left out of
the comparison (the report lists them under ``skipped``) and a connection of Enumerations
is refused with that reason.
"""
from __future__ import annotations

import copy
import tempfile
from pathlib import Path

import numpy as np

from orchestrator.cosim.runner import recorded_references, run_system
from orchestrator.cosim.system import ScenarioError, System
from orchestrator.fmi.model_description import FmuDescription
from orchestrator.interop.ssp import export_ssp, read_ssp, remove_extraction
from orchestrator.paths import component_fmu_path

#: libcosim's observer call per FMI type (an Enumeration is an Integer in libcosim)
_LAST_VALUES = {"Real": "last_real_values", "Integer": "last_integer_values", "Enumeration": "last_integer_values",
                "Boolean": "last_boolean_values", "String": "last_string_values"}


def run_libcosim(ssp_path: Path, system: System, references: list[str], stop_time: float,
                 types: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Values of `references` after each macro step of libcosim, one array per reference
    (`types`: reference -> FMI type, default Real)."""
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
    types = types or {}
    columns = []
    for ref in references:
        owner, signal = system.signal_owner(ref)
        index = execution.slave_index_from_instance_name(owner)
        by_name = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
                   for v in execution.slave_variables(index)}
        columns.append((index, by_name[signal], getattr(observer, _LAST_VALUES[types.get(ref, "Real")])))
    n_steps = int(round(stop_time / step))
    values = {ref: [] for ref in references}
    for _ in range(n_steps):
        execution.step(1)
        for ref, (index, vr, last_values) in zip(references, columns):
            value = last_values(index, [vr])[0]
            values[ref].append(value.decode("utf-8", "replace") if isinstance(value, bytes) else value)
    execution.stop()
    return {ref: np.array(column, dtype=object if types.get(ref) == "String" else None)
            for ref, column in values.items()}


def deviation(ours: np.ndarray, theirs: np.ndarray, kind: str) -> tuple[float, float]:
    """(max abs, relative) deviation of two series of one signal (see the module text)."""
    if kind == "String":
        differing = int(np.count_nonzero(ours != theirs))
        return float(differing), differing / len(ours) if len(ours) else 0.0
    a, b = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
    max_abs = float(np.max(np.abs(a - b)))
    scale = float(np.max(np.abs(a)))
    return max_abs, (max_abs / scale if scale > 0 else max_abs)


def comparable_system(system: System, fmu_dir: Path) -> tuple[System, list[str]]:
    """A copy of `system` that libcosim can run and that records something, and the
    recorded signals left out: without any recorded signal, it records every output;
    recorded Enumerations are dropped (libcosim ignores them)."""
    system = copy.deepcopy(system)
    descriptions = {name: FmuDescription(component_fmu_path(c.fmu, fmu_dir)) for name, c in system.components.items()}

    def type_of(ref: str) -> str | None:
        owner, signal = system.signal_owner(ref)
        variable = descriptions[owner].variables.get(signal)
        return variable.type if variable is not None else None

    if system.converted:
        raise ScenarioError(f"{system.name}: {', '.join(system.converted)} convert a type; libcosim connects "
                            "only variables of one type, so the systems would not be the same")
    for src, dst in system.connections:
        if type_of(src) == "Enumeration" or type_of(dst) == "Enumeration":
            raise ScenarioError(f"{system.name}: {src} -> {dst} connects Enumerations, which libcosim ignores "
                                "(FMI 2.0 Enumeration variables are not supported by it)")
    if not recorded_references(system):
        for name, component in system.components.items():
            component.record = [v.name for v in descriptions[name].model_description.modelVariables
                                if v.causality == "output"]
    skipped = []
    for name, component in system.components.items():
        skipped += [f"{name}.{s}" for s in component.record if type_of(f"{name}.{s}") == "Enumeration"]
        component.record = [s for s in component.record if type_of(f"{name}.{s}") != "Enumeration"]
    used = [ref for t in system.tracking for ref in (t.reference, t.measured, *t.control)]
    used += [ref for p in system.plots for ref in p.get("signals", [])]
    used += [ref for e in system.estimates for ref in e.signals] + [s.signal for s in system.saturation]
    if any(type_of(ref) == "Enumeration" for ref in used):
        raise ScenarioError(f"{system.name}: a metrics section or figure names an Enumeration, which libcosim "
                            "ignores (FMI 2.0 Enumeration variables are not supported by it)")
    if not recorded_references(system):
        raise ScenarioError(f"{system.name}: nothing to compare: no output libcosim can read")
    return system, skipped


def crosscheck(system: System, fmu_dir: Path, stop_time: float | None = None) -> dict:
    """Run `system` in our master (Jacobi) and in libcosim from one SSP file.

    Returns ``{"signals": {ref: {"type": ..., "max_abs": ..., "max_relative": ...}},
    "max_relative_deviation": ..., "steps": ..., "skipped": {ref: reason}}``.
    """
    stop = system.stop_time if stop_time is None else stop_time
    system, skipped = comparable_system(system, fmu_dir)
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
        types = {ref: ours.units[ref].type for ref in references}
        theirs = run_libcosim(ssp_path, ours_system, references, stop, types)
    report = {}
    worst = 0.0
    for ref in references:
        max_abs, relative = deviation(ours.signals[ref][1:], theirs[ref], types[ref])
        report[ref] = {"type": types[ref], "max_abs": max_abs, "max_relative": relative}
        worst = max(worst, relative)
    return {"signals": report, "max_relative_deviation": worst, "steps": len(theirs[references[0]]),
            "skipped": {ref: "Enumeration: libcosim ignores FMI 2.0 Enumeration variables" for ref in skipped}}
