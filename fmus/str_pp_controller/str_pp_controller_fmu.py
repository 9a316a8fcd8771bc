"""FMU wrapper: StrPpController, the seed-000 self-tuning pole-placement controller
(core: fmus.str_pp_controller.str_pp)."""
import math

import numpy as np

from fmus.fmu_base import PamFmuBase
from fmus.str_pp_controller import str_pp
from pythonfmu import DefaultExperiment

_THETA_PARAMETERS = ("a1_initial", "a2_initial", "b1_initial", "b2_initial")


class StrPpController(PamFmuBase):
    """STR-PP of one link: reference and measured angle in, valve voltage out.

    The controller samples at t0 + k * sample_time whatever the communication step: a
    step from t to t + h runs every sample instant in [t, t + h) with the inputs held at
    t, so with h = sample_time (Gauss-Seidel, controller before plant) the command of
    sample k drives the plant over [t_k, t_k+1]. Inside, the ARX model is in deg and
    volts of deviation from voltage_centre (seed 000); on the wire angles are rad.
    """

    description = ("Seed-000 (Ahn & Anh 2007) self-tuning pole-placement controller: RLS estimate of a "
                   "2nd-order ARX link model (deg, V deviation from the valve centre), pole placement "
                   "at alpha (double), alpha +- j omega, integral action, saturated valve voltage.")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        a1, a2, b1, b2 = str_pp.TABLE1_THETA["link1"]
        self.add_real("sample_time", "parameter", "s", "Controller sample time Ts", start=0.01, display_unit="s")
        self.add_real("forgetting_factor", "parameter", "1", "RLS forgetting factor lambda in (0, 1]", start=0.99)
        self.add_real("alpha", "parameter", "1", "Desired closed-loop poles: alpha (double) and alpha +- j omega "
                      "(z-plane)", start=0.5)
        self.add_real("omega", "parameter", "1", "Imaginary part of the desired complex pole pair (z-plane)",
                      start=0.1)
        self.add_real("a1_initial", "parameter", "1", "Initial ARX a1 (default seed 000 Table 1, link 1)", start=a1)
        self.add_real("a2_initial", "parameter", "1", "Initial ARX a2", start=a2)
        self.add_real("b1_initial", "parameter", "1", "Initial ARX b1 [deg/V]", start=b1)
        self.add_real("b2_initial", "parameter", "1", "Initial ARX b2 [deg/V]", start=b2)
        self.add_real("initial_covariance", "parameter", "1", "RLS start covariance P(0) = p0 I, p0 > 0",
                      start=1.0)
        self.add_real("trace_bound", "parameter", "1", "RLS covariance trace bound (inf: none)", start=1e3)
        self.add_real("voltage_centre", "parameter", "V", "Valve voltage of zero deviation (closed centre)",
                      start=5.0)
        self.add_real("voltage_min", "parameter", "V", "Lowest valve voltage command (saturation)", start=4.5)
        self.add_real("voltage_max", "parameter", "V", "Highest valve voltage command (saturation)", start=5.5)
        self.add_boolean("prefilter", "parameter", "2-DOF reference prefilter cancelling the zero of B "
                         "(bypassed while that zero is outside the unit circle)", start=False)
        self.add_string("rls_form", "parameter", "RLS implementation: covariance or ud (Bierman)",
                        start="covariance")
        self.add_real("rls_dead_zone", "parameter", "rad", "RLS dead zone: samples whose a-priori angle "
                      "prediction error is within it do not update the estimate (about 2-3 times the sensor "
                      "noise or quantisation; 0: update on every sample)", start=0.0)
        self.add_real("reference_angle", "input", "rad", "Reference joint angle (deviation from the operating point)")
        self.add_real("measured_angle", "input", "rad", "Measured joint angle (deviation from the operating point)")
        self.add_real("valve_voltage", "output", "V", "Proportional valve command", start=5.0,
                      variability="discrete")
        for name, description in (
            ("a1_estimate", "RLS estimate of a1"),
            ("a2_estimate", "RLS estimate of a2"),
            ("b1_estimate", "RLS estimate of b1 [deg/V]"),
            ("b2_estimate", "RLS estimate of b2 [deg/V]"),
            ("q0", "Controller parameter q0' in force [V/deg]"),
            ("q2", "Controller parameter q2' in force [V/deg]"),
            ("beta", "Reference gain beta in force [V/deg]"),
            ("gamma", "Controller parameter gamma in force"),
            ("design_held", "1 while the pole-placement design is ill-conditioned and the last good one is used"),
            ("prefilter_active", "1 while the reference goes through the prefilter"),
        ):
            self.add_real(name, "output", "1", description, variability="discrete")
        self.add_real("prediction_error", "output", "rad", "A-priori RLS prediction error of the angle",
                      variability="discrete")
        self.core = None
        self._next_sample = 0
        self._warned_long_step = False

    def initialize(self):
        try:
            self.core = str_pp.StrPpController(
                sample_time=self.sample_time, forgetting_factor=self.forgetting_factor,
                alpha=self.alpha, omega=self.omega,
                initial_theta=tuple(getattr(self, name) for name in _THETA_PARAMETERS),
                initial_covariance=self.initial_covariance, trace_bound=self.trace_bound,
                voltage_centre=self.voltage_centre, voltage_min=self.voltage_min, voltage_max=self.voltage_max,
                prefilter=bool(self.prefilter), rls_form=str(self.rls_form),
                rls_dead_zone=math.degrees(self.rls_dead_zone))
        except ValueError as error:
            raise ValueError(str(error).replace("initial_theta", "(" + ", ".join(_THETA_PARAMETERS) + ")")) from None
        self._next_sample = 0
        self._warned_long_step = False
        self._log_core_warnings()
        self._publish()

    def _sample_instant(self, index: int) -> float:
        return self._start_time + index * self.core.sample_time

    def step(self, current_time, step_size):
        for name in ("reference_angle", "measured_angle"):
            value = getattr(self, name)
            if not math.isfinite(value):
                return self.error(f"{name} is not finite ({value!r}); step refused, state unchanged")
        end = current_time + step_size
        tolerance = 1e-9 * max(1.0, abs(end))
        reference_deg = math.degrees(self.reference_angle)
        measured_deg = math.degrees(self.measured_angle)
        saved_state, saved_index = self.core.get_state(), self._next_sample
        try:
            while self._sample_instant(self._next_sample) < end - tolerance:
                self.core.step(reference_deg, measured_deg)
                self._next_sample += 1
        except Exception as error:  # any failure: the state goes back to the step's start
            self.core.set_state(saved_state)
            self._next_sample = saved_index
            return self.error(f"controller sample at t = {self._sample_instant(saved_index)!r} s refused: {error}")
        if self._next_sample - saved_index > 1 and not self._warned_long_step:
            self._warned_long_step = True
            self.warn(f"communication step {step_size!r} s spans {self._next_sample - saved_index} samples of "
                      f"sample_time {self.core.sample_time!r} s: they all use the inputs held at the step start")
        self._log_core_warnings()
        self._publish()
        return True

    def _log_core_warnings(self):
        for message in self.core.pop_warnings():
            self.warn(message)

    def _publish(self):
        out = self.core.outputs
        self.valve_voltage = out.valve_voltage
        self.a1_estimate, self.a2_estimate, self.b1_estimate, self.b2_estimate = out.a1, out.a2, out.b1, out.b2
        self.q0, self.q2, self.beta, self.gamma = out.q0, out.q2, out.beta, out.gamma
        self.prediction_error = math.radians(out.prediction_error)
        self.design_held = float(out.design_held)
        self.prefilter_active = float(out.prefilter_active)

    def core_state(self):
        return {"controller": self.core.get_state().tolist(), "next_sample": self._next_sample,
                "warned_long_step": self._warned_long_step}

    def restore_core_state(self, state):
        self.core.set_state(np.array(state["controller"], dtype=float))
        self._next_sample = int(state["next_sample"])
        self._warned_long_step = bool(state["warned_long_step"])
