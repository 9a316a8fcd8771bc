"""FMU wrapper: PdFfPwmController, the seed-001 PD + feed-forward cascade with a PWM inner
pressure loop for the spring-gear arm (core: fmus.pd_ff_pwm.cascade)."""
import math

from fmus.common import spring_gear_kinematics as sgk
from fmus.fmu_base import PamFmuBase
from fmus.pd_ff_pwm import cascade
from fmus.pd_ff_pwm.feedforward import MODEL_PARAMETERS
from fmus.pd_ff_pwm.friction_adaptation import ESTIMATE_NAMES, FRICTION_PARAMETERS
from pythonfmu import DefaultExperiment

_MEASUREMENTS = ("joint1_angle", "joint2_angle", "pam1_pressure", "pam2_pressure")
_DEMANDS = {"inputs": ("joint1_angle_demand", "joint2_angle_demand"),
            "pressure": ("pam1_pressure_demand", "pam2_pressure_demand")}
_DUTIES = ("pam1_inlet_duty", "pam1_exhaust_duty", "pam2_inlet_duty", "pam2_exhaust_duty")


class PdFfPwmController(PamFmuBase):
    """Seed-001 cascade: joint angles and PAM pressures in, four PWM duty cycles out.

    The controller samples at t0 + k sample_time whatever the communication step
    (`PamFmuBase.run_samples`); a refused sample also commands the valves closed. Inside, angles are deg and pressures bar (seed 001); on the wire rad
    and Pa gauge. `parameter_set` gives every gain that is not set explicitly.
    """

    description = ("Seed-001 PD + feed-forward cascade for the 2-DOF spring-gear PAM arm: offline inverse-dynamics "
                   "feed-forward of the reference (PAM pressures by inverting eq. (1)), PD pressure correction per "
                   "joint, inner pressure loop per PAM (alpha-beta valve model eq. (30) inverted to a PWM duty, dead "
                   "time (31), tolerance band (32), inlet or exhaust valve).")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.005)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for p in cascade.CONTROLLER_PARAMETERS:
            text = p.description
            if p.name in cascade.PARAMETER_SETS["tuned"]:
                text += " (default: from parameter_set)"
            self.track_explicit(self.add_parameter(p, description=text))
        for name, (default, allowed, text) in cascade.TEXT_SETTINGS.items():
            self.track_explicit(self.add_string(name, "parameter", text, start=default))
        for name, (default, text) in cascade.SWITCH_SETTINGS.items():
            if name in cascade.PARAMETER_SETS["tuned"]:
                text += " (default: from parameter_set)"
            self.track_explicit(self.add_boolean(name, "parameter", text, start=default))
        for p in sgk.MECHANISM_PARAMETERS + MODEL_PARAMETERS:
            self.track_explicit(self.add_parameter(p, name=cascade.MECHANISM_PREFIX + p.name,
                                                   description=f"controller's arm model: {p.description}"))
        for name, unit, text in (
            ("joint1_angle", "rad", "Measured joint-1 angle theta1 (absolute)"),
            ("joint2_angle", "rad", "Measured joint-2 angle theta2 (relative to link 1)"),
            ("pam1_pressure", "Pa", "Measured gauge pressure of PAM 1"),
            ("pam2_pressure", "Pa", "Measured gauge pressure of PAM 2"),
            ("joint1_angle_demand", "rad", "Joint-1 reference when trajectory = 'inputs' (else unused)"),
            ("joint2_angle_demand", "rad", "Joint-2 reference when trajectory = 'inputs' (else unused)"),
            ("pam1_pressure_demand", "Pa", "Gauge pressure demand of PAM 1 in pressure mode (else unused)"),
            ("pam2_pressure_demand", "Pa", "Gauge pressure demand of PAM 2 in pressure mode (else unused)"),
        ):
            self.add_real(name, "input", unit, text, start=0.0)
        for name in _DUTIES:
            pam, valve = name.split("_")[0], name.split("_")[1]
            self.add_real(name, "output", "1", f"PWM duty of the {valve} valve of {pam.upper()} (0..1; never "
                          "both valves of one PAM)", variability="discrete", minimum=0.0, maximum=1.0)
        for name, unit, text in (
            ("pam1_pressure_reference", "Pa", "p_ref of PAM 1 used by the last sample (gauge, within [0, supply])"),
            ("pam2_pressure_reference", "Pa", "p_ref of PAM 2 used by the last sample"),
            ("pam1_pressure_feedforward", "Pa", "feed-forward pressure P_ff of PAM 1 of the last sample (gauge; "
             "0 in pressure mode)"),
            ("pam2_pressure_feedforward", "Pa", "feed-forward pressure P_ff of PAM 2 of the last sample"),
            ("joint1_reference", "rad", "joint-1 reference at the next sample instant (0 in pressure mode)"),
            ("joint2_reference", "rad", "joint-2 reference at the next sample instant (0 in pressure mode)"),
            *((f"{p.name}_estimate", p.unit, f"{p.name} of the friction feed-forward in use: the parameter, or "
               "its online estimate when friction_adaptation is on") for p in FRICTION_PARAMETERS[:4]),
        ):
            self.add_real(name, "output", unit, text, variability="discrete")
        self.core = None
        self._demand_names = None

    # ------------------------------------------------------------------ life cycle
    def initialize(self):
        settings = {}
        for p in cascade.CONTROLLER_PARAMETERS:
            settings[p.name] = getattr(self, p.name)
        for name in cascade.TEXT_SETTINGS:
            settings[name] = str(getattr(self, name))
        for name in cascade.SWITCH_SETTINGS:
            settings[name] = bool(getattr(self, name))
        for p in sgk.MECHANISM_PARAMETERS + MODEL_PARAMETERS:
            name = cascade.MECHANISM_PREFIX + p.name
            settings[name] = getattr(self, name)
        for name in cascade.PARAMETER_SETS["tuned"]:
            if name not in self.explicit_parameters:
                del settings[name]
        self.core = cascade.PdFfPwmController(settings, start_time=self._start_time)
        for name in cascade.PARAMETER_SETS["tuned"]:  # show the gains in use
            value = self.core.switches[name] if name in cascade.SWITCH_SETTINGS else self.core.parameters[name]
            setattr(self, name, value)
        if self.core.mode == "pressure":
            self._demand_names = _DEMANDS["pressure"]
        elif self.core.trajectory_kind == "inputs":
            self._demand_names = _DEMANDS["inputs"]
        else:
            self._demand_names = None
        self._publish()

    def step(self, current_time, step_size):
        names = _MEASUREMENTS + (self._demand_names or ())
        for name in names:
            value = getattr(self, name)
            if not math.isfinite(value):
                self._close_valves()
                return self.error(f"{name} is not finite ({value!r}): step refused, valves commanded closed, "
                                  "controller state unchanged")
        core = self.core
        angles = (self.joint1_angle, self.joint2_angle)
        pressures = (self.pam1_pressure, self.pam2_pressure)
        demands = (getattr(self, self._demand_names[0]), getattr(self, self._demand_names[1])) \
            if self._demand_names else (0.0, 0.0)
        if not self.run_samples(current_time, step_size, next_index=lambda: core.sample_index,
                                instant=core.sample_instant, sample=lambda: core.step(angles, pressures, demands),
                                sample_time=core.sample_time, save=core.get_state, restore=core.set_state,
                                refused_note="; valves commanded closed"):
            self._close_valves()
            return False
        for message in core.pop_warnings():
            self.warn(message)
        self._publish()
        return True

    def _close_valves(self):
        for name in _DUTIES:
            setattr(self, name, 0.0)

    def _publish(self):
        out = self.core.outputs
        self.pam1_inlet_duty, self.pam1_exhaust_duty, self.pam2_inlet_duty, self.pam2_exhaust_duty = out.duties
        self.pam1_pressure_reference, self.pam2_pressure_reference = out.pressure_references
        self.pam1_pressure_feedforward, self.pam2_pressure_feedforward = out.pressure_feedforwards
        self.joint1_reference, self.joint2_reference = out.joint_references
        for name, value in zip(ESTIMATE_NAMES, self.core.friction_estimates):  # FRICTION_PARAMETERS order
            setattr(self, f"{name}_estimate", value)

    # ------------------------------------------------------------------ FMU state
    def core_state(self):
        return {"controller": self.core.get_state()}

    def restore_core_state(self, state):
        self.core.set_state(state["controller"])
