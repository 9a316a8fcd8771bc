"""The compiled step: fmi2DoStep of an FMU whose step has a compiled form, taken by the FMU's
own binary without Python (fmus/binary/pamcosim_fmi2.c, fmus/common/compiled_step.py).

Contracts: after the first step the binary takes every ordinary step without calling the
Python slave; a step the compiled form leaves to Python (a non-finite input, an input
clamped to its range, a communication step spanning several controller samples, a step
that does not start where the last ended) is taken by the Python step exactly as without
it: the same statuses, the same log lines and bit-identical values as through pythonfmu's
binary alone, which has no compiled step.
"""
from __future__ import annotations

import math
import shutil
import sys

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

#: the FMUs whose step has a compiled form in their default configuration
COMPILED = ("PamAntagonisticArm", "PamSpringGearArm", "PdFfPwmController")
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
#: inputs of a controller without a declared range: measurements of an arm near its reference
UNDECLARED_RANGE = {"rad": (-0.2, 0.6), "Pa": (1e5, 3e5)}


class Instance:
    """One initialised instance loaded through `identifier` (ours: the model name;
    pythonfmu's binary alone: the model name + ".pythonfmu"), with its log."""

    def __init__(self, fmu, md, identifier):
        self.md = md
        self.folder = extract(str(fmu))
        self.log = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.folder, modelIdentifier=identifier,
                             instanceName="compiled")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.h = float(md.defaultExperiment.stepSize)
        self.inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        self.reals = [v.valueReference for v in md.modelVariables if v.type == "Real"]

    def _on_log(self, env, instance, status, category, message):
        self.log.append((status, message.decode("utf-8", "replace")))

    def do_step(self, t, h):
        """The status of doStep (fmpy raises for discard and worse)."""
        try:
            self.fmu.doStep(t, h)
            return OK
        except FMICallException as error:
            return error.status

    def set_inputs(self, k, override=None):
        """Inputs of step k within each input's declared range; `override` {index: value}."""
        values = []
        for i, v in enumerate(self.inputs):
            low, high = UNDECLARED_RANGE[v.unit] if v.min is None else (float(v.min), float(v.max))
            values.append(low + (high - low) * (0.5 + 0.4 * math.sin(0.37 * k + i)))
        for i, value in (override or {}).items():
            values[i] = value
        self.fmu.setReal([v.valueReference for v in self.inputs], values)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.folder, ignore_errors=True)


def python_step_calls(run):
    """How often the Python slave's `do_step` ran during `run()` (a profile hook on this
    thread, on which the binary calls Python)."""
    calls = 0

    def profile(frame, event, arg):
        nonlocal calls
        code = frame.f_code
        if event == "call" and code.co_name == "do_step" and code.co_filename.endswith("fmu_base.py"):
            calls += 1

    sys.setprofile(profile)
    try:
        run()
    finally:
        sys.setprofile(None)
    return calls


@pytest.mark.parametrize("model", COMPILED)
def test_after_the_first_step_the_binary_takes_every_step_without_python(fmu_dir, model):
    """Python runs the first step (which arms the compiled step) and each step that has
    something to log (a warning: the compiled step leaves it to Python); no other."""
    fmu = fmu_dir / f"{model}.fmu"
    md = read_model_description(str(fmu))
    calls, logged = {}, {}
    for identifier in (model, model + ".pythonfmu"):
        instance = Instance(fmu, md, identifier)
        try:
            logging_steps = []

            def steps():
                t = 0.0
                for k in range(40):
                    instance.set_inputs(k)
                    before = len(instance.log)
                    assert instance.do_step(t, instance.h) == OK
                    if len(instance.log) > before and k > 0:
                        logging_steps.append(k)
                    instance.fmu.getReal(instance.reals)
                    t += instance.h
            calls[identifier] = python_step_calls(steps)
            logged[identifier] = logging_steps
        finally:
            instance.close()
    assert logged[model] == logged[model + ".pythonfmu"] and len(logged[model]) <= 2
    # pythonfmu's binary alone runs Python every step
    assert calls == {model: 1 + len(logged[model]), model + ".pythonfmu": 40}


def bits(values):
    """Values compared bit for bit (a NaN input is equal to itself)."""
    return [float(value).hex() for value in values]


def unusual_steps(instance):
    """Ordinary steps with, in between, every kind of step the compiled form leaves to
    Python; (status, every Real value) after each, and the log."""
    seen, t, h = [], 0.0, instance.h
    top = instance.inputs[0]
    above = float(top.max) + 1.0 if top.max is not None else None
    for k in range(40):
        if k == 10:  # a non-finite input: the step is refused (Discard), then taken with finite ones
            instance.set_inputs(k, {0: math.nan})
            seen.append((instance.do_step(t, h), bits(instance.fmu.getReal(instance.reals))))
        override = {0: above} if k == 20 and above is not None else None  # clamped: a warning (plants)
        instance.set_inputs(k, override)
        step = 2.0 * h if k == 30 else h  # spans two controller samples: a warning (controller)
        seen.append((instance.do_step(t, step), bits(instance.fmu.getReal(instance.reals))))
        t += step
    return seen, instance.log


@pytest.mark.parametrize("model", COMPILED)
def test_a_step_the_compiled_step_leaves_to_python_is_the_python_steps(fmu_dir, model):
    fmu = fmu_dir / f"{model}.fmu"
    md = read_model_description(str(fmu))
    results = {}
    for identifier in (model, model + ".pythonfmu"):
        instance = Instance(fmu, md, identifier)
        try:
            results[identifier] = unusual_steps(instance)
        finally:
            instance.close()
    ours, alone = results[model], results[model + ".pythonfmu"]
    assert ours == alone
    seen, log = ours
    assert seen[10][0] == DISCARD and any("not finite" in text for _, text in log)
    said = "is clamped" if model.startswith("Pam") else "spans 2 samples"  # plants / the controller
    assert any(said in text for status, text in log if status == WARNING), log


@pytest.mark.parametrize("model", COMPILED)
def test_a_step_from_the_wrong_time_after_compiled_steps_is_an_error_naming_both(fmu_dir, model):
    fmu = fmu_dir / f"{model}.fmu"
    md = read_model_description(str(fmu))
    instance = Instance(fmu, md, model)
    try:
        t = 0.0
        for k in range(25):
            instance.set_inputs(k)
            assert instance.do_step(t, instance.h) == OK
            t += instance.h
        assert instance.do_step(t + instance.h, instance.h) == ERROR
        message = instance.log[-1][1]
        assert instance.log[-1][0] == ERROR and f"t = {t + instance.h!r} s" in message and f"t = {t!r} s" in message
    finally:
        instance.close()
