"""Test FMU: a proportional angle controller, u = centre + kp (reference - measured).

The output of a step is computed from the input at the step's start, as a sampled
controller does. `fail_time` makes the step starting at or after it raise (to test
error handling); `step_delay` sleeps in every step (to test interruption)."""
import time

from fmus.fmu_base import PamFmuBase


class PControllerTest(PamFmuBase):
    description = "Test-only proportional controller for the master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_real("kp", "parameter", "1", "Gain [V/rad] (tunable: read at every step)", start=2.0,
                      variability="tunable")
        self.add_real("reference", "parameter", "rad", "Constant reference", start=0.05)
        self.add_real("voltage_centre", "parameter", "V", "Output at zero error", start=5.0)
        self.add_real("fail_time", "parameter", "s", "Steps starting at t >= fail_time raise (< 0: never)",
                      start=-1.0, display_unit="s")
        self.add_real("step_delay", "parameter", "s", "Wall-clock sleep per step", start=0.0, display_unit="s")
        self.add_real("measured_angle", "input", "rad", "Measured angle", start=0.0)
        self.add_real("valve_voltage", "output", "V", "Command")

    def _law(self):
        return self.voltage_centre + self.kp * (self.reference - self.measured_angle)

    def initialize(self):
        self.valve_voltage = self._law()

    def step(self, current_time, step_size):
        if self.fail_time >= 0 and current_time >= self.fail_time - 1e-12:
            raise RuntimeError(f"injected failure at t = {current_time}")
        if self.step_delay > 0:
            time.sleep(self.step_delay)
        self.valve_voltage = self._law()
        return True
