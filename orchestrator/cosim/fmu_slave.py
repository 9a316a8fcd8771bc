"""`FmuSlave`: an FMI 2.0 co-simulation FMU loaded by fmpy, behind the `Slave` interface.

The friendly fmpy layer (`FMU2Slave`) is used for the life cycle; the per-step hot path
(`FmuSlave.stepper`) calls the raw ctypes functions with value-reference and value arrays
allocated once, which numpy views share, so a step allocates nothing.
"""
from __future__ import annotations

import atexit
import ctypes
from collections import deque
import shutil
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from fmpy import extract
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from orchestrator.cosim.slave import Slave, SlaveError, check_stepper_arguments
from orchestrator.fmi.archive import check_archive
from orchestrator.fmi.model_description import FmuDescription, ModelDescriptionError, signal_of

#: one extraction per FMU file, shared by its instances and kept until the process ends:
#: all pythonfmu FMUs share one interpreter, so the first pam-cosim FMU loaded provides the
#: `fmus` package (from its resources folder) to every later one; deleting that folder
#: after its instance is freed would break the imports of FMUs instantiated afterwards.
_EXTRACTED: dict = {}


def _acquire_extraction(path: Path) -> str:
    key = str(path.resolve()), path.stat().st_mtime_ns
    if key not in _EXTRACTED:
        _EXTRACTED[key] = extract(key[0])
    return _EXTRACTED[key]


def extraction_count() -> int:
    """How many FMU files this process has unpacked (each once, see `_acquire_extraction`)."""
    return len(_EXTRACTED)


@atexit.register
def _remove_extractions() -> None:
    for folder in _EXTRACTED.values():
        shutil.rmtree(folder, ignore_errors=True)
    _EXTRACTED.clear()


_STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}


class FmuSlave(Slave):
    """One instance of an FMU.

    Parameters
    ----------
    name : str
        Instance name in the system (also the FMI instance name).
    path : str or Path
        The .fmu file.
    step_size : float
        Communication step of this instance [s].
    inputs, outputs : sequence of str, optional
        Real variables exchanged with the master, in vector order (default: every Real
        input, every Real output).
    """

    def __init__(self, name: str, path, step_size: float, inputs: Sequence[str] | None = None,
                 outputs: Sequence[str] | None = None):
        self.name = name
        self.path = Path(path)
        if not self.path.is_file():
            raise SlaveError(f"{name}: FMU not found: {self.path} (run `pamcosim build`)")
        if not step_size > 0:
            raise SlaveError(f"{name}: communication step must be > 0 s, got {step_size!r}")
        self.step_size = float(step_size)
        check_archive(self.path)
        self.description = FmuDescription(self.path)
        self.model_description = self.description.model_description
        self.variables = self.description.variables
        reals = [v for v in self.model_description.modelVariables if v.type == "Real"]
        in_names = list(inputs) if inputs is not None else [v.name for v in reals if v.causality == "input"]
        out_names = list(outputs) if outputs is not None else [v.name for v in reals if v.causality == "output"]
        try:
            self.inputs = tuple(signal_of(self.model_description, self._variable(n, "input")) for n in in_names)
            self.outputs = tuple(signal_of(self.model_description, self._variable(n, ("output", "local")))
                                 for n in out_names)
        except ModelDescriptionError as error:
            raise SlaveError(f"{name}: {error}") from None
        #: the FMU's log, (status, message); bounded so a chatty FMU cannot grow it forever
        self.messages: deque = deque(maxlen=10000)
        self._fmu = None
        self._unzip_dir = None

    def _variable(self, name: str, causality):
        if name not in self.variables:
            raise SlaveError(f"{self.name}: no variable {name!r} in {self.path.name}")
        variable = self.variables[name]
        allowed = (causality,) if isinstance(causality, str) else causality
        if variable.type != "Real":
            raise SlaveError(f"{self.name}.{name} is {variable.type}, only Real signals can be connected")
        if variable.causality not in allowed:
            raise SlaveError(f"{self.name}.{name} has causality {variable.causality}, expected {'/'.join(allowed)}")
        return variable

    def parameter_names(self) -> list[str]:
        return self.description.parameter_names()

    # ------------------------------------------------------------------ life cycle
    def _on_log(self, env, instance, status, category, message):
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append((_STATUS.get(status, str(status)), text))

    def last_error(self) -> str:
        for status, text in reversed(self.messages):
            if status in ("error", "fatal", "discard"):
                return text
        return ""

    def setup(self, start_time: float, parameters: Mapping[str, object]) -> None:
        self._unzip_dir = _acquire_extraction(self.path)
        md = self.model_description
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip_dir,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:
            # no instance exists: terminate/free must not be called on it (that segfaults)
            fmu, self._fmu = self._fmu, None
            fmu.freeLibrary()
            raise SlaveError(f"{self.name}: fmi2Instantiate failed for {self.path.name}: "
                             f"{self.last_error() or 'no message logged'}") from None
        self._fmu.setupExperiment(startTime=start_time)
        try:
            for name, value in parameters.items():
                self.set_parameter(name, value)
            self._fmu.enterInitializationMode()
            for signal in self.inputs:
                self._fmu.setReal([self.variables[signal.name].valueReference], [signal.start])
            self._fmu.exitInitializationMode()
        except SlaveError:
            raise
        except Exception as error:
            raise SlaveError(f"{self.name}: initialisation failed: {self.last_error() or error}") from None
        errors = [t for s, t in self.messages if s in ("error", "fatal")]
        if errors:
            raise SlaveError(f"{self.name}: {errors[-1]}")
        self._prepare_hot_path()

    def set_parameter(self, name: str, value) -> None:
        """Set a parameter (or input start value) by name, with its type checked."""
        variable = self.variables.get(name)
        if variable is None or variable.causality not in ("parameter", "input"):
            known = ", ".join(sorted(self.parameter_names()))
            raise SlaveError(f"{self.name}: unknown parameter {name!r} (parameters: {known})")
        vr = [variable.valueReference]
        try:
            if variable.type == "Real":
                self._fmu.setReal(vr, [float(value)])
            elif variable.type in ("Integer", "Enumeration"):
                if isinstance(value, bool) or int(value) != float(value):
                    raise ValueError
                self._fmu.setInteger(vr, [int(value)])
            elif variable.type == "Boolean":
                if not isinstance(value, (bool, int)) or value not in (0, 1, True, False):
                    raise ValueError
                self._fmu.setBoolean(vr, [bool(value)])
            else:
                self._fmu.setString(vr, [str(value)])
        except (TypeError, ValueError):
            raise SlaveError(f"{self.name}.{name}: value {value!r} is not a valid {variable.type}") from None

    def _raw_functions(self) -> tuple:
        """fmi2SetReal, fmi2GetReal and fmi2DoStep as the ctypes functions of the FMU's
        shared library: the only place that reaches below fmpy's `FMU2Slave` methods.

        fmpy loads the library as `FMU2Slave.dll` (a `ctypes.CDLL`, public) and gives each
        FMI function found there its argument and result types; ctypes caches those function
        objects on the CDLL, so ``dll.fmi2DoStep`` is the typed function fmpy itself calls.
        Calling it directly skips fmpy's per-call wrapper (logging, exception on a bad
        status); the callers check the status themselves (`_raise_status`).
        """
        dll = self._fmu.dll
        functions = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
        if any(f.argtypes is None for f in functions):  # not prepared by fmpy: refuse, do not guess
            raise SlaveError(f"{self.name}: fmpy did not prepare the FMI functions of {self.path.name}")
        return functions

    def _untyped_functions(self) -> tuple:
        """fmi2SetReal, fmi2GetReal and fmi2DoStep of the same library without argument types,
        for the stepper: it passes only C values (``c_void_p``, ``c_size_t``, ctypes arrays and
        pointers, the times as ``c_double``, 1 as int), so ctypes has no argument types to check;
        the result is ctypes' default int, the fmi2Status."""
        dll = self._fmu.dll
        return tuple(type(f)((f.__name__, dll)) for f in self._raw_functions())

    def _prepare_hot_path(self) -> None:
        n_in, n_out = len(self.inputs), len(self.outputs)
        self._in_vr = (ctypes.c_uint * max(n_in, 1))(*[self.variables[s.name].valueReference for s in self.inputs])
        self._out_vr = (ctypes.c_uint * max(n_out, 1))(*[self.variables[s.name].valueReference for s in self.outputs])
        self._in_buf = (ctypes.c_double * max(n_in, 1))()
        self._out_buf = (ctypes.c_double * max(n_out, 1))()
        # numpy views sharing the ctypes buffers
        self._input_values = np.ctypeslib.as_array(self._in_buf)[:n_in]
        self._output_values = np.ctypeslib.as_array(self._out_buf)[:n_out]
        self._set_real, self._get_real, self._do_step = self._raw_functions()
        self._component = self._fmu.component
        self._n_in, self._n_out = n_in, n_out
        self._fetch_outputs()

    def _raise_status(self, function: str, status: int, current_time: float | None = None) -> None:
        """Raise the `SlaveError` for a failed raw call (status > fmi2Warning)."""
        message = self.last_error() or "no message logged"
        when = f" at t = {current_time:.6g} s" if current_time is not None else ""
        raise SlaveError(f"{self.name}: {function}{when} returned {_STATUS.get(status, status)}: {message}")

    def _fetch_outputs(self) -> None:
        """Read the FMU's outputs into the output buffer (raw fmi2GetReal)."""
        if self._n_out:
            status = self._get_real(self._component, self._out_vr, self._n_out, self._out_buf)
            if status > 1:
                self._raise_status("fmi2GetReal", status)

    def _bind_outputs(self, view: np.ndarray) -> None:
        """Let fmi2GetReal write straight into `view` (a contiguous float64 slice of the
        master's value vector, one element per output), so outputs need no copy."""
        if self._n_out:
            view[:] = self._output_values
            self._out_buf = view.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
            self._out_owner = view  # keeps the memory alive
        self._output_values = view

    # ------------------------------------------------------------------ Slave interface
    def stepper(self, source: np.ndarray, input_index: np.ndarray, outputs: np.ndarray):
        """The raw FMI calls on preallocated buffers (see `Slave.stepper`): the inputs are
        gathered straight into the ctypes input buffer, fmi2GetReal writes into `outputs`,
        and a step allocates nothing."""
        check_stepper_arguments(self, source, input_index, outputs)
        self._bind_outputs(outputs)
        set_real, get_real, do_step = self._untyped_functions()
        # every argument already a C value: ctypes passes them without converting anything
        component = ctypes.c_void_p(self._component)
        n_in, n_out = self._n_in, self._n_out
        in_count, out_count = ctypes.c_size_t(n_in), ctypes.c_size_t(n_out)
        in_vr, in_buf, in_view = self._in_vr, self._in_buf, self._input_values
        out_vr, out_buf = self._out_vr, self._out_buf
        double = ctypes.c_double
        fail, take = self._raise_status, source.take

        def step(t: float, h: float) -> None:
            if n_in:
                take(input_index, out=in_view)
                if (status := set_real(component, in_vr, in_count, in_buf)) > 1:
                    fail("fmi2SetReal", status, t)
            if (status := do_step(component, double(t), double(h), 1)) > 1:  # 1: fmi2Boolean (int)
                fail("doStep", status, t)
            if n_out and (status := get_real(component, out_vr, out_count, out_buf)) > 1:
                fail("fmi2GetReal", status, t)

        return step

    def set_inputs(self, values: Sequence[float]) -> None:
        self._input_values[:] = values
        if self._n_in:
            status = self._set_real(self._component, self._in_vr, self._n_in, self._in_buf)
            if status > 1:
                self._raise_status("fmi2SetReal", status)

    def do_step(self, current_time: float, step_size: float) -> None:
        status = self._do_step(self._component, current_time, step_size, 1)
        if status > 1:
            self._raise_status("doStep", status, current_time)

    def get_outputs(self) -> Sequence[float]:
        self._fetch_outputs()
        return self._output_values

    def get_state(self):
        return self._fmu.getFMUstate()

    def set_state(self, state) -> None:
        self._fmu.setFMUstate(state)

    def terminate(self) -> None:
        if self._fmu is not None:
            fmu, self._fmu = self._fmu, None
            try:
                fmu.terminate()
            except Exception:
                pass
            try:
                fmu.freeInstance()
            except Exception:
                pass
        self._unzip_dir = None
