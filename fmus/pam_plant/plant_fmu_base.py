"""The FMI layer shared by the wrappers of the `KernelPlant` cores (PamAntagonisticArm,
PamSpringGearArm): outputs through the sensor model, stepping with finite-input check and
clamp warnings, state."""
import math
from operator import attrgetter

import numpy as np

from fmus.common import compiled_step as compiled
from fmus.common.pneumatics import ATMOSPHERIC_PRESSURE
from fmus.fmu_base import PamFmuBase
from fmus.fmu_binary import CompiledStep
from fmus.pam_plant.sensors import SEED_PARAMETER, SENSOR_PARAMETERS, Sensors


class PlantFmuBase(PamFmuBase):
    """Wrapper of a `fmus.pam_plant.kernel_plant.KernelPlant` core.

    A subclass sets the class attributes below and implements `register_parameters`,
    `input_description` and `make_core`. Variables are registered in the order
    parameters, sensor parameters (`fmus.pam_plant.sensors`), inputs
    (`core_class.input_names`), outputs. The outputs are what the sensors measure:
    the core's true outputs unless a sensor parameter is set.

    Attributes
    ----------
    core_class : type
        The plant core; its `input_names`, `output_names` and `output_units` are the
        FMU's inputs and outputs.
    output_descriptions : dict
        Output name -> description for the model description.
    input_unit : str
        Unit of every input, as the FMU declares it ("V", "1").
    input_start : float
        Start value of every input (valves closed), in `input_unit`.
    input_range : str
        The range the core clamps inputs to, for the warning ("0-10 V").
    input_bounds : (float, float)
        The same range as numbers, declared as the inputs' min/max.
    """

    core_class: type
    output_descriptions: dict
    input_unit: str
    input_start: float
    input_range: str
    input_bounds: tuple

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_parameters()
        for parameter in SENSOR_PARAMETERS:
            self.add_parameter(parameter)
        self.add_integer(SEED_PARAMETER, "parameter", "Seed of the sensor noise generator (reproducible runs)",
                         start=0)
        for name in self.core_class.input_names:
            self.add_real(name, "input", self.input_unit, self.input_description(name), start=self.input_start,
                          minimum=self.input_bounds[0], maximum=self.input_bounds[1])
        for name, unit in zip(self.core_class.output_names, self.core_class.output_units):
            # a gauge pressure cannot go below vacuum
            self.add_real(name, "output", unit, self.output_descriptions[name],
                          minimum=-ATMOSPHERIC_PRESSURE if unit == "Pa" else None)
        self.core = None
        self.sensors = None
        read = attrgetter(*self.core_class.input_names)
        #: the input attributes as a tuple, in `core_class.input_names` order
        self._read_inputs = read if len(self.core_class.input_names) > 1 else (lambda fmu: (read(fmu),))
        self._output_names = self.core_class.output_names
        self._set_attributes = self.__dict__.update
        self._step_core = None        # the core's `step_in_place`
        self._measure = None          # the sensors' `measure`, None when they pass the true outputs
        self._warned_clamped = set()

    def register_parameters(self):
        """Register the parameter variables (override)."""
        raise NotImplementedError

    def input_description(self, name):
        """Description of the input `name` for the model description (override)."""
        raise NotImplementedError

    def make_core(self):
        """Build the core from the parameter variables (override)."""
        raise NotImplementedError

    def initialize(self):
        self.core = self.make_core()
        self.sensors = Sensors(self.core_class.output_names, self.angle_noise_std, self.angle_resolution,
                               self.pressure_noise_std, int(getattr(self, SEED_PARAMETER)))
        self._step_core = self.core.step_in_place
        self._measure = self.sensors.measure if self.sensors.active else None
        self._warned_clamped = set()
        self._publish(self.core.outputs())

    def _publish(self, true_outputs):
        """Set the output attributes to what the sensors measure of `true_outputs`."""
        measured = true_outputs if self._measure is None else self._measure(true_outputs)
        self._set_attributes(zip(self._output_names, measured.tolist()))

    def step(self, current_time, step_size):
        values = self._read_inputs(self)
        # one test for the usual case: a NaN or an infinity makes the sum non-finite (a sum
        # that overflows from finite inputs is told apart by the exact test)
        if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
            name, value = next((n, v) for n, v in zip(self.core_class.input_names, values) if not math.isfinite(v))
            return self.error(f"{name} is not finite ({value!r}); step refused, state unchanged")
        self._publish(self._step_core(current_time, step_size, values))
        if self.core.last_clamped_inputs:
            self._warn_clamped(self.core.last_clamped_inputs)
        return True

    def compiled_step(self):
        """The kernel's ``fmu_step`` (`fmus.common.compiled_step.plant_step`) when the sensors
        pass the true outputs; None with a sensor model (its noise is drawn in Python)."""
        if self._measure is not None:
            return None
        kernel = self.core.kernel
        work, vector = self.core.kernel_arrays
        names = self.core_class.input_names + self.core_class.output_names
        control = np.zeros(compiled.plant_control_size(kernel.INPUT_SIZE, kernel.OUTPUT_SIZE))
        control[compiled.PLANT_VECTOR_SIZE] = vector.size
        control[compiled.PLANT_SLOTS:] = [self.real_slot(name) for name in names]
        self._compiled_control = control
        # saved when a step is left to Python: the state, the inputs and the outputs of the work vector
        return CompiledStep(kernel.fmu_step.address, (control, work, vector), self.real_volatile_count,
                            (1, kernel.OUTPUTS + kernel.OUTPUT_SIZE, 0))

    def compiled_step_allowed(self):
        """Not while the core still records replaced or clamped inputs of the last step."""
        if self.core.replaced_or_clamped:
            return False
        control = self._compiled_control
        control[compiled.PLANT_STEP_GIVEN], control[compiled.PLANT_STEP_ROUNDED] = self.core.step_rounding
        return True

    def _warn_clamped(self, names):
        for name in names:
            if name not in self._warned_clamped:
                self._warned_clamped.add(name)
                unit = "" if self.input_unit == "1" else f" {self.input_unit}"
                self.warn(f"{name} = {getattr(self, name)!r}{unit} is outside {self.input_range} and is "
                          "clamped (logged once per input)")

    def core_state(self):
        return {"state": self.core.get_state().tolist(), "warned_clamped": sorted(self._warned_clamped),
                "sensors": self.sensors.get_state()}

    def restore_core_state(self, state):
        self.core.set_state(state["state"])
        self._warned_clamped = set(state["warned_clamped"])
        self.sensors.set_state(state["sensors"])
