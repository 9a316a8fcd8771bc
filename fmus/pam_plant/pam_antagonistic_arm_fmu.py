"""FMU wrapper: PamAntagonisticArm, the physical 2-axis antagonistic PAM arm
(core: fmus.pam_plant.antagonistic_arm)."""
import math

import numpy as np
from pythonfmu import DefaultExperiment

from fmus.fmu_base import PamFmuBase
from fmus.pam_plant import antagonistic_arm
from fmus.pam_plant.antagonistic_arm import AntagonisticArm

_OUTPUT_DESCRIPTIONS = {
    "joint1_angle": "Joint 1 angle", "joint2_angle": "Joint 2 angle, relative to link 1",
    "joint1_velocity": "Joint 1 rate", "joint2_velocity": "Joint 2 rate",
    "pam1a_pressure": "Gauge pressure of PAM A of joint 1 (raises q1)",
    "pam1b_pressure": "Gauge pressure of PAM B of joint 1",
    "pam2a_pressure": "Gauge pressure of PAM A of joint 2 (raises q2)",
    "pam2b_pressure": "Gauge pressure of PAM B of joint 2",
}
_SET_DEPENDENT = set().union(*antagonistic_arm.PARAMETER_SETS.values())


class PamAntagonisticArm(PamFmuBase):
    """Antagonistic PAM arm of models.md B: two valve voltages in, joint angles, rates and the
    four muscle pressures out.

    `parameter_set` chooses the defaults (P-cal or P-nom); every physical parameter the
    host sets overrides its set value, the others keep it.
    """

    description = ("Physical 2-axis antagonistic PAM arm (seed 000 rig, models.md B): per joint a 5/3 "
                   "proportional valve (0-10 V, 5 V closed centre, 2nd-order spool, null leakage), tubing, "
                   "two MAS-10 muscles (seed 002 eq. 2.1) on a pulley; coupled planar 2-link dynamics with "
                   "payload; absolute chamber pressures as states; RK4 sub-steps with the input held.")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._explicit = set()
        self.add_string("parameter_set", "parameter", "Default parameter set of models.md B.3: calibrated "
                        "(P-cal, fitted to seed 000 Fig. 9) or nominal (P-nom, realistic valve)",
                        start="calibrated")
        calibrated = antagonistic_arm.resolve("calibrated")
        for parameter in antagonistic_arm.PARAMETERS:
            description = parameter.description
            if parameter.name in _SET_DEPENDENT:
                description += " (start: P-cal; from parameter_set unless set)"
            variable = self.add_real(parameter.name, "parameter", parameter.unit, description,
                                     start=calibrated[parameter.name])
            self._track_explicit_setting(variable)
        for name in AntagonisticArm.input_names:
            self.add_real(name, "input", "V", f"Command of proportional valve {name[5]}: 0-10 V, 5 V = "
                          "closed centre (clamped to 0-10 V)", start=5.0)
        for name, unit in zip(AntagonisticArm.output_names, AntagonisticArm.output_units):
            self.add_real(name, "output", unit, _OUTPUT_DESCRIPTIONS[name])
        self.core = None
        self._inputs = np.full(2, 5.0)
        self._warned_clamped = set()

    def _track_explicit_setting(self, variable):
        plain_setter = variable.setter

        def setter(value):
            plain_setter(value)
            self._explicit.add(variable.name)

        variable.setter = setter

    def initialize(self):
        overrides = {name: getattr(self, name) for name in sorted(self._explicit)}
        self.core = AntagonisticArm(str(self.parameter_set), overrides)
        self._warned_clamped = set()
        self._publish(self.core.outputs())

    def _publish(self, outputs):
        for name, value in zip(AntagonisticArm.output_names, outputs):
            setattr(self, name, float(value))

    def step(self, current_time, step_size):
        for index, name in enumerate(AntagonisticArm.input_names):
            value = getattr(self, name)
            if not math.isfinite(value):
                return self.error(f"{name} is not finite ({value!r}); step refused, state unchanged")
            self._inputs[index] = value
        self._publish(self.core.step(current_time, step_size, self._inputs))
        for name in self.core.last_clamped_inputs:
            if name not in self._warned_clamped:
                self._warned_clamped.add(name)
                self.warn(f"{name} = {getattr(self, name)!r} V is outside 0-10 V and is clamped "
                          "(logged once per input)")
        return True

    def core_state(self):
        return {"state": self.core.get_state().tolist(), "warned_clamped": sorted(self._warned_clamped)}

    def restore_core_state(self, state):
        self.core.set_state(state["state"])
        self._warned_clamped = set(state["warned_clamped"])

    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        state["explicit_parameters"] = sorted(self._explicit)
        return state

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        self._explicit = set(state["explicit_parameters"])
