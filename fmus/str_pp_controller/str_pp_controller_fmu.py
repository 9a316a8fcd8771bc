"""FMU wrapper: StrPpController, the seed-000 self-tuning pole-placement controller
(core: fmus.str_pp_controller.str_pp)."""
import math

import numpy as np

from fmus.fmu_base import PamFmuBase
from fmus.str_pp_controller import str_pp
from pythonfmu import DefaultExperiment


class StrPpController(PamFmuBase):
    """STR-PP of one link: reference and measured angle in, valve voltage out.

    The controller samples at t0 + k * sample_time whatever the communication step
    (`PamFmuBase.run_samples`). Inside, the ARX model is in deg and
    volts of deviation from voltage_centre (seed 000); on the wire angles are rad.
    """

    description = ("Seed-000 (Ahn & Anh 2007) self-tuning pole-placement controller: RLS estimate of a "
                   "2nd-order ARX link model (deg, V deviation from the valve centre), pole placement "
                   "at alpha (double), alpha +- j omega, integral action, saturated valve voltage.")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for p in str_pp.PARAMETERS:
            self.add_parameter(p)
        prefilter, rls_form = str_pp.SETTINGS["prefilter"], str_pp.SETTINGS["rls_form"]
        self.add_boolean("prefilter", "parameter", prefilter[1], start=prefilter[0])
        self.add_string("rls_form", "parameter", rls_form[1], start=rls_form[0])
        self.add_real("reference_angle", "input", "rad", "Reference joint angle (deviation from the operating point)")
        self.add_real("measured_angle", "input", "rad", "Measured joint angle (deviation from the operating point)")
        self.add_real("valve_voltage", "output", "V", "Proportional valve command (within voltage_min.."
                      "voltage_max)", start=str_pp.DEFAULTS["voltage_centre"], variability="discrete",
                      minimum=0.0, maximum=10.0)
        for name, unit, description in (
            ("a1_estimate", "1", "RLS estimate of a1"),
            ("a2_estimate", "1", "RLS estimate of a2"),
            ("b1_estimate", "deg/V", "RLS estimate of b1"),
            ("b2_estimate", "deg/V", "RLS estimate of b2"),
            ("q0", "V/deg", "Controller parameter q0' in force"),
            ("q2", "V/deg", "Controller parameter q2' in force"),
            ("beta", "V/deg", "Reference gain beta in force"),
            ("gamma", "1", "Controller parameter gamma in force"),
        ):
            self.add_real(name, "output", unit, description, variability="discrete")
        self.add_boolean("design_held", "output", "True while the pole-placement design is ill-conditioned and "
                         "the last good one is used")
        self.add_boolean("prefilter_active", "output", "True while the reference goes through the prefilter")
        self.add_real("prediction_error", "output", "rad", "A-priori RLS prediction error of the angle",
                      variability="discrete")
        self.core = None
        self._next_sample = 0

    def initialize(self):
        try:
            self.core = str_pp.StrPpController(
                sample_time=self.sample_time, forgetting_factor=self.forgetting_factor,
                alpha=self.alpha, omega=self.omega,
                initial_theta=tuple(getattr(self, name) for name in str_pp.THETA_PARAMETERS),
                initial_covariance=self.initial_covariance, trace_bound=self.trace_bound,
                voltage_centre=self.voltage_centre, voltage_min=self.voltage_min, voltage_max=self.voltage_max,
                prefilter=bool(self.prefilter), rls_form=str(self.rls_form),
                rls_dead_zone=math.degrees(self.rls_dead_zone))
        except ValueError as error:
            raise ValueError(str(error).replace("initial_theta", "(" + ", ".join(str_pp.THETA_PARAMETERS) + ")")) from None
        self._next_sample = 0
        self._log_core_warnings()
        self._publish()

    def _sample_instant(self, index: int) -> float:
        return self._start_time + index * self.core.sample_time

    def step(self, current_time, step_size):
        for name in ("reference_angle", "measured_angle"):
            value = getattr(self, name)
            if not math.isfinite(value):
                return self.error(f"{name} is not finite ({value!r}); step refused, state unchanged")
        reference_deg = math.degrees(self.reference_angle)
        measured_deg = math.degrees(self.measured_angle)
        if not self.run_samples(current_time, step_size, next_index=lambda: self._next_sample,
                                instant=self._sample_instant, sample=lambda: self._sample(reference_deg, measured_deg),
                                sample_time=self.core.sample_time, save=self._save, restore=self._restore):
            return False
        self._log_core_warnings()
        self._publish()
        return True

    def _sample(self, reference_deg: float, measured_deg: float) -> None:
        self.core.step(reference_deg, measured_deg)
        self._next_sample += 1

    def _save(self):
        return self.core.snapshot(), self._next_sample

    def _restore(self, saved):
        self.core.restore_snapshot(saved[0])
        self._next_sample = saved[1]

    def _log_core_warnings(self):
        for message in self.core.pop_warnings():
            self.warn(message)

    def _publish(self):
        out = self.core.outputs
        self.valve_voltage = out.valve_voltage
        self.a1_estimate, self.a2_estimate, self.b1_estimate, self.b2_estimate = out.a1, out.a2, out.b1, out.b2
        self.q0, self.q2, self.beta, self.gamma = out.q0, out.q2, out.beta, out.gamma
        self.prediction_error = math.radians(out.prediction_error)
        self.design_held = bool(out.design_held)
        self.prefilter_active = bool(out.prefilter_active)

    def core_state(self):
        return {"controller": self.core.get_state().tolist(), "next_sample": self._next_sample}

    def restore_core_state(self, state):
        self.core.set_state(np.array(state["controller"], dtype=float))
        self._next_sample = int(state["next_sample"])
