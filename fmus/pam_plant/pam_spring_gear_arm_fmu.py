"""FMU wrapper: PamSpringGearArm, the seed-001 spring-gear PAM arm with PWM on/off valves
(core: fmus.pam_plant.spring_gear_arm)."""
import math

import numpy as np
from pythonfmu import DefaultExperiment

from fmus.fmu_base import PamFmuBase
from fmus.pam_plant import spring_gear_arm
from fmus.pam_plant.spring_gear_arm import SpringGearArm

_OUTPUT_DESCRIPTIONS = {
    "joint1_angle": "Joint 1 angle theta1 (absolute)", "joint2_angle": "Joint 2 angle theta2 (relative to link 1)",
    "joint1_velocity": "Joint 1 rate", "joint2_velocity": "Joint 2 rate",
    "pam1_pressure": "Gauge pressure of PAM 1 (its contraction lowers theta1)",
    "pam2_pressure": "Gauge pressure of PAM 2 (its contraction raises theta2)",
}


class PamSpringGearArm(PamFmuBase):
    """Spring-gear arm of models.md C: four PWM duty cycles in, joint angles, rates and the two
    muscle pressures out. The PWM waveform is generated inside, as the rig's timer would."""

    description = ("Seed-001 2-DOF arm with one DMSP-5 muscle (eq. 1, Table 3) and one spring per joint, "
                   "epicyclic gear at joint 1 and gears 3/4 at joint 2 (models.md C, Table C1); per muscle an "
                   "inlet and an exhaust on/off valve driven by PWM from duty-cycle inputs (latched at each "
                   "period start, 1.7/2 ms valve delays); RK4 split exactly at every valve switching instant.")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.005)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for parameter in spring_gear_arm.PARAMETERS:
            self.add_real(parameter.name, "parameter", parameter.unit, parameter.description,
                          start=parameter.default)
        for name in SpringGearArm.input_names:
            pam, valve = name.split("_")[:2]
            self.add_real(name, "input", "1", f"PWM duty cycle of the {valve} valve of {pam.upper()}, 0-1 "
                          "(clamped), latched at each PWM period start", start=0.0)
        for name, unit in zip(SpringGearArm.output_names, SpringGearArm.output_units):
            self.add_real(name, "output", unit, _OUTPUT_DESCRIPTIONS[name])
        self.core = None
        self._inputs = np.zeros(4)
        self._warned_clamped = set()

    def initialize(self):
        self.core = SpringGearArm({p.name: getattr(self, p.name) for p in spring_gear_arm.PARAMETERS})
        self._warned_clamped = set()
        self._publish(self.core.outputs())

    def _publish(self, outputs):
        for name, value in zip(SpringGearArm.output_names, outputs):
            setattr(self, name, float(value))

    def step(self, current_time, step_size):
        for index, name in enumerate(SpringGearArm.input_names):
            value = getattr(self, name)
            if not math.isfinite(value):
                return self.error(f"{name} is not finite ({value!r}); step refused, state unchanged")
            self._inputs[index] = value
        self._publish(self.core.step(current_time, step_size, self._inputs))
        for name in self.core.last_clamped_inputs:
            if name not in self._warned_clamped:
                self._warned_clamped.add(name)
                self.warn(f"{name} = {getattr(self, name)!r} is outside 0-1 and is clamped "
                          "(logged once per input)")
        return True

    def core_state(self):
        return {"state": self.core.get_state().tolist(), "warned_clamped": sorted(self._warned_clamped)}

    def restore_core_state(self, state):
        self.core.set_state(state["state"])
        self._warned_clamped = set(state["warned_clamped"])
