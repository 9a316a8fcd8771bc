"""The FMU's own Linux binary (fmus/binary/pamcosim_fmi2.c) in front of pythonfmu's.

Contracts: every FMU carries both binaries; our binary serves Real values from its store
without changing one value a host sees (the same call sequence through pythonfmu's binary
alone gives bit-identical results, with inputs set between steps, FMU states saved and
restored, a reset); a caller's error is fmi2Error only where our binary
stands in front (pythonfmu alone says OK: the reason it exists).
"""
from __future__ import annotations

import ctypes
import math
import shutil
import zipfile

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from fmus.catalog import CATALOG
from fmus.fmu_binary import BACKEND_SUFFIX

MODELS = [s.model_name for s in CATALOG]


@pytest.mark.parametrize("model", MODELS)
def test_every_fmu_carries_our_binary_in_front_of_pythonfmus(fmu_dir, model):
    with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as archive:
        names = set(archive.namelist())
    assert f"binaries/linux64/{model}.so" in names
    assert f"binaries/linux64/{model}{BACKEND_SUFFIX}" in names
    folder = extract(str(fmu_dir / f"{model}.fmu"))
    try:
        ours = ctypes.CDLL(f"{folder}/binaries/linux64/{model}.so")
        assert hasattr(ours, "pamcosim_attach") and hasattr(ours, "fmi2DoStep")
        assert not hasattr(ours, "finalizePythonInterpreter")  # that is pythonfmu's, behind it
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class Run:
    """One instance loaded through `identifier` (ours: the model name; pythonfmu's alone:
    the model name + ".pythonfmu")."""

    def __init__(self, fmu, md, identifier):
        self.folder = extract(str(fmu))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.folder, modelIdentifier=identifier,
                             instanceName="store")
        self.fmu.instantiate(loggingOn=False)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.folder, ignore_errors=True)


def input_values(md, k):
    """Deterministic inputs of step k within each input's declared range."""
    values = []
    for i, v in enumerate(v for v in md.modelVariables if v.causality == "input" and v.type == "Real"):
        low = float(v.min) if v.min is not None else -1.0
        high = float(v.max) if v.max is not None else low + 2.0
        values.append(low + (high - low) * (0.5 + 0.4 * math.sin(0.37 * k + i)))
    return values


def sequence(run, md):
    """Steps with new inputs each step (read back before the step), a state saved at step 5
    and restored at step 12, a reset and a step after it; every variable of every type read
    after each."""
    by_type = {kind: [v.valueReference for v in md.modelVariables if v.type == kind]
               for kind in ("Real", "Integer", "Boolean", "String")}

    def every_value():
        return [getattr(run.fmu, f"get{kind}")(references) for kind, references in by_type.items() if references]

    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    h = float(md.defaultExperiment.stepSize) if md.defaultExperiment and md.defaultExperiment.stepSize else 0.005
    seen, t, saved = [], 0.0, None
    for k in range(20):
        if inputs:
            run.fmu.setReal(inputs, input_values(md, k))
            seen.append(run.fmu.getReal(inputs))  # read back before the step
        if k == 5:
            saved = (run.fmu.getFMUstate(), t)
        if k == 12:
            state, t = saved
            run.fmu.setFMUstate(state)
            seen.append(every_value())
        run.fmu.doStep(t, h)
        t += h
        seen.append(every_value())
    run.fmu.reset()
    seen.append(every_value())
    run.fmu.setupExperiment(startTime=0.0)
    run.fmu.enterInitializationMode()
    run.fmu.exitInitializationMode()
    if inputs:
        run.fmu.setReal(inputs, input_values(md, 3))
    run.fmu.doStep(0.0, h)
    seen.append(every_value())
    return seen


@pytest.mark.parametrize("model", MODELS)
def test_the_store_is_invisible_to_the_host(fmu_dir, model):
    fmu = fmu_dir / f"{model}.fmu"
    md = read_model_description(str(fmu))
    results = {}
    for identifier in (model, model + ".pythonfmu"):
        run = Run(fmu, md, identifier)
        try:
            results[identifier] = sequence(run, md)
        finally:
            run.close()
    assert results[model] == results[model + ".pythonfmu"]


def test_a_caller_error_is_fmi2error_only_through_our_binary(fmu_dir):
    fmu = fmu_dir / "PamSpringGearArm.fmu"
    md = read_model_description(str(fmu))
    statuses = {}
    for identifier in ("PamSpringGearArm", "PamSpringGearArm.pythonfmu"):
        run = Run(fmu, md, identifier)
        try:
            run.fmu.getReal([10 ** 6])
            statuses[identifier] = 0
        except FMICallException as error:
            statuses[identifier] = error.status
        finally:
            run.close()
    assert statuses == {"PamSpringGearArm": 3, "PamSpringGearArm.pythonfmu": 0}
