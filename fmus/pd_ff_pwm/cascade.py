"""PD + feed-forward cascade with an inner PWM pressure loop, seed 001 (pure core, no FMI).

Per controller sample k at ``t_k = start_time + k sample_time`` (models.md D.1, D.2):

1. outer loop, per joint i (angles in **deg**, pressures in **bar g**):
   ``e_i = theta_d,i - theta_m,i``; ``e_i'`` a backward difference through a first-order
   filter of time constant tau_d;
   ``p_ref,i = clip(kfeed_i P_ff,i + s_i (kp_i e_i + kd_i e_i'), 0, supply)``,
   ``s_1 = -1`` (PAM 1 contraction lowers theta_1), ``s_2 = +1``;
2. inner loop, per PAM: `PressureRegulator` with
   ``P_req = kfeed_i P_ff,i' + k_inner,i (p_ref,i - p_i)`` (the rate term optional),
   eq. (30) inverted to a duty, dead time (31), tolerance band (32), one valve at a time.

P_ff comes from the offline `FeedforwardTable` of the reference trajectory (seed 001
Sec. 3.2; ``trajectory`` = "cosine" or "csv"), or is computed online from reference
inputs (``trajectory`` = "inputs"; rates and accelerations by backward differences).
A per-muscle friction model (`friction_adaptation.MuscleFriction`: identified values, or
adapted online with ``friction_adaptation``) adds its pressure and rate to P_ff when it has
anything to add; otherwise nothing changes. Warnings (once each): a p_ref asked for above the
supply, and a muscle that stalls below p_ref with its inlet open (`supply_monitor`).
``mode = "pressure"`` bypasses the outer loop: the inner loops track pressure demands
given as inputs (seed 001 Figs. 10-11), with their backward-difference rate as the rate
feed-forward.

Interface units are SI (rad, Pa gauge); ``parameter_set`` "tuned" (models.md D.3 case F)
or "paper" (seed 001 Sec. 4.2 as printed) gives the gains that are not set explicitly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from fmus.common import spring_gear_kinematics as sgk
from fmus.common.parameters import Parameter, resolve_parameters
from fmus.common.pneumatics import ATMOSPHERIC_PRESSURE, SUPPLY_PRESSURE_MAX, SUPPLY_PRESSURE_MIN
from fmus.pd_ff_pwm.feedforward import MODEL_PARAMETERS, TORQUE_RATIOS, FeedforwardModel, FeedforwardTable
from fmus.pd_ff_pwm.friction_adaptation import (ADAPTATION_SWITCH, ESTIMATE_NAMES, FRICTION_PARAMETERS,
                                                MuscleFriction)
from fmus.pd_ff_pwm.pressure_regulator import (SEED001_DUTY_GRID, SEED001_EXHAUST_ALPHA, SEED001_INLET_ALPHA,
                                               PressureRegulator)
from fmus.pd_ff_pwm.supply_monitor import SupplyMonitor
from fmus.pd_ff_pwm.trajectory import SEED001_TRAJECTORY, CosineTrajectory, CsvTrajectory

__all__ = ["CONTROLLER_PARAMETERS", "PARAMETER_SETS", "MODES", "TRAJECTORIES", "TEXT_SETTINGS",
           "SWITCH_SETTINGS", "MECHANISM_PREFIX", "PdFfPwmController", "CascadeOutputs"]

_INF = math.inf
_DEG = math.pi / 180.0
PASCAL_PER_BAR = 1e5
MODES = ("cascade", "pressure")
TRAJECTORIES = ("cosine", "csv", "inputs")
#: PAM i contraction moves joint i by s_i (models.md D.1)
JOINT_SIGNS = (-1.0, 1.0)
#: controller and FMU names of the parameters of the controller's own arm model
MECHANISM_PREFIX = "model_"

CONTROLLER_PARAMETERS = (
    Parameter("sample_time", "s", "controller sample time (seed 001: 5 ms)", 0.005, 0.0, _INF, True),
    Parameter("joint1_kp", "bar/deg", "kp of joint 1: pressure correction per deg of error", 0.25, 0.0),
    Parameter("joint2_kp", "bar/deg", "kp of joint 2", 0.15, 0.0),
    Parameter("joint1_kd", "bar.s/deg", "kd of joint 1: pressure correction per deg/s of error rate", 0.02, 0.0),
    Parameter("joint2_kd", "bar.s/deg", "kd of joint 2", 0.015, 0.0),
    Parameter("joint1_kfeed", "1", "feed-forward gain kfeed of joint 1", 1.0, 0.0),
    Parameter("joint2_kfeed", "1", "feed-forward gain kfeed of joint 2", 1.0, 0.0),
    Parameter("derivative_filter_time", "s", "tau_d of the first-order filter on the error difference (0: none)",
              0.06, 0.0),
    Parameter("pam1_k_inner", "1/s", "inner-loop gain k_inner of PAM 1, eq. (28)", 30.0, 0.0),
    Parameter("pam2_k_inner", "1/s", "inner-loop gain k_inner of PAM 2, eq. (28)", 30.0, 0.0),
    Parameter("supply_pressure", "Pa", "gauge supply pressure: p_ref and P_ff stay within [0, supply]", 6e5,
              SUPPLY_PRESSURE_MIN, SUPPLY_PRESSURE_MAX),
    Parameter("atmospheric_pressure", "Pa", "absolute ambient pressure of eq. (30)", ATMOSPHERIC_PRESSURE,
              0.0, _INF, True),
    Parameter("tolerance_band", "Pa", "delta of eq. (32): valves closed while |p_ref - p| <= delta", 5e3, 0.0),
    Parameter("valve_dead_time", "s", "td of eq. (31): a nonzero duty is at least td / pwm_period", 2e-3, 0.0),
    Parameter("pwm_period", "s", "PWM period T of the plant's valves", 0.02, 0.0, _INF, True),
    Parameter("inlet_beta", "1", "beta of eq. (30) for inflation", 1.92),
    Parameter("exhaust_beta", "1", "beta of eq. (30) for deflation", 1.8),
    *(Parameter(f"duty_grid_{i + 1}", "1", f"duty |u| of entry {i + 1} of the alpha tables", d, 0.0, 1.0, True)
      for i, d in enumerate(SEED001_DUTY_GRID)),
    *(Parameter(f"inlet_alpha_{i + 1}", "1/s", f"alpha of eq. (30) at duty +duty_grid_{i + 1} (inlet valve)", a)
      for i, a in enumerate(SEED001_INLET_ALPHA)),
    *(Parameter(f"exhaust_alpha_{i + 1}", "1/s", f"alpha of eq. (30) at duty -duty_grid_{i + 1} (exhaust valve)", a)
      for i, a in enumerate(SEED001_EXHAUST_ALPHA)),
    Parameter("joint1_trajectory_start", "rad", "cosine trajectory: theta1d(0) (models.md C.1: 123 deg)",
              SEED001_TRAJECTORY["joint1"][0] * _DEG),
    Parameter("joint1_trajectory_amplitude", "rad", "cosine trajectory: A1 in theta1d = start - A1 (1 - cos w t) "
              "(15 deg)", SEED001_TRAJECTORY["joint1"][1] * _DEG),
    Parameter("joint2_trajectory_start", "rad", "cosine trajectory: theta2d(0) (8 deg)",
              SEED001_TRAJECTORY["joint2"][0] * _DEG),
    Parameter("joint2_trajectory_amplitude", "rad", "cosine trajectory: A2 (20 deg)",
              SEED001_TRAJECTORY["joint2"][1] * _DEG),
    Parameter("trajectory_angular_frequency", "rad/s", "cosine trajectory: w (pi/2 rad/s)",
              SEED001_TRAJECTORY["angular_frequency"], 0.0, _INF, True),
    Parameter("trajectory_duration", "s", "cosine trajectory: length of the offline feed-forward table; "
              "reference and feed-forward hold their last values after it", 20.0, 0.0, _INF, True),
    *FRICTION_PARAMETERS,
)

#: string settings: name -> (default, allowed values or None for free text, description)
TEXT_SETTINGS = {
    "mode": ("cascade", MODES, "'cascade' (joint tracking) or 'pressure' (inner loops track pressure demands)"),
    "trajectory": ("cosine", TRAJECTORIES, "joint reference: 'cosine' (parameters), 'csv' (trajectory_file) or "
                   "'inputs' (joint*_angle_demand, feed-forward online)"),
    "trajectory_file": ("", None, "csv trajectory: file with columns time [s], joint1_angle, joint2_angle"),
    "trajectory_unit": ("deg", ("deg", "rad"), "csv trajectory: unit of the angle columns"),
    "torque_ratio": ("link", TORQUE_RATIOS, "PAM-1 torque ratio of the feed-forward: 'link' T1/T2 (models.md C.3) "
                     "or 'paper' (T1+T2)/T2 (seed 001 eq. 16)"),
    "parameter_set": ("tuned", ("tuned", "paper"), "defaults of the gains not set explicitly: 'tuned' "
                      "(models.md D.3 case F) or 'paper' (seed 001 Sec. 4.2)"),
}
#: boolean settings: name -> (default, description)
SWITCH_SETTINGS = {
    "pressure_rate_feedforward": (True, "add kfeed dP_ff/dt (pressure mode: the demand's rate) to eq. (28)"),
    "friction_compensation": (False, "feed-forward adds the model's joint and PAM friction"),
    **ADAPTATION_SWITCH,
}

#: gains (and the two gain-like switches) each parameter set gives unless set explicitly
PARAMETER_SETS = {
    "tuned": {"joint1_kp": 0.25, "joint2_kp": 0.15, "joint1_kd": 0.02, "joint2_kd": 0.015,
              "joint1_kfeed": 1.0, "joint2_kfeed": 1.0, "derivative_filter_time": 0.06,
              "pam1_k_inner": 30.0, "pam2_k_inner": 30.0, "pressure_rate_feedforward": True},
    "paper": {"joint1_kp": 0.85, "joint2_kp": 0.4, "joint1_kd": 0.04, "joint2_kd": 0.03,
              "joint1_kfeed": 3.5, "joint2_kfeed": 5.0, "derivative_filter_time": 0.0,
              "pam1_k_inner": 6.0, "pam2_k_inner": 6.0, "pressure_rate_feedforward": False},
}

_MECHANISM_NAMES = {MECHANISM_PREFIX + p.name: p.name for p in sgk.MECHANISM_PARAMETERS}
_MODEL_NAMES = {MECHANISM_PREFIX + p.name: p.name for p in MODEL_PARAMETERS}
_REAL_NAMES = {p.name for p in CONTROLLER_PARAMETERS}


@dataclass
class CascadeOutputs:
    """Controller outputs after a sample, SI (duties [-], pressures [Pa gauge], angles [rad]).

    ``joint_references`` are the reference angles at the *next* sample instant, the end
    of the interval over which the duties are applied, so that they pair with the
    angles measured then; ``pressure_references`` and ``pressure_feedforwards`` are the
    values this sample used (0 for the feed-forward and joint references in pressure mode).
    """

    duties: list          # [pam1 inlet, pam1 exhaust, pam2 inlet, pam2 exhaust]
    pressure_references: list
    pressure_feedforwards: list
    joint_references: list


def _text(name, value):
    default, allowed, _ = TEXT_SETTINGS[name]
    value = default if value is None else value
    if not isinstance(value, str):
        raise ValueError(f"parameter {name!r} must be a string, got {value!r}")
    if allowed is not None and value not in allowed:
        raise ValueError(f"parameter {name!r} must be one of {', '.join(allowed)}, got {value!r}")
    return value


class PdFfPwmController:
    """Seed-001 PD + feed-forward cascade for the 2-DOF spring-gear arm (module docstring).

    Parameters
    ----------
    settings : mapping, optional
        Explicit values by name: `CONTROLLER_PARAMETERS` (SI, as there), `TEXT_SETTINGS`,
        `SWITCH_SETTINGS`, and the controller's arm model as ``model_<name>`` for every
        `spring_gear_kinematics.MECHANISM_PARAMETERS` and `feedforward.MODEL_PARAMETERS`
        entry. The gains of ``PARAMETER_SETS[parameter_set]`` fill in what is not given.
    start_time : float
        t_0 of the sample grid [s].

    Raises
    ------
    ValueError
        An unknown or invalid setting, named in the message; `feedforward.TrajectoryError`
        (a ValueError) for a reference the arm cannot follow, naming the time and the joint.
    """

    def __init__(self, settings: Mapping[str, object] | None = None, start_time: float = 0.0) -> None:
        settings = dict(settings or {})
        parameter_set = _text("parameter_set", settings.pop("parameter_set", None))
        given = dict(PARAMETER_SETS[parameter_set])
        given.update(settings)
        known = _REAL_NAMES | set(TEXT_SETTINGS) | set(SWITCH_SETTINGS) | set(_MECHANISM_NAMES) | set(_MODEL_NAMES)
        unknown = sorted(set(given) - known)
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)}")
        if not math.isfinite(start_time):
            raise ValueError(f"start time must be finite, got {start_time!r}")
        values = resolve_parameters(CONTROLLER_PARAMETERS,
                                    overrides={k: v for k, v in given.items() if k in _REAL_NAMES})
        self.parameter_set = parameter_set
        self.parameters = values
        self.mode = _text("mode", given.get("mode"))
        self.trajectory_kind = _text("trajectory", given.get("trajectory"))
        self.switches = {}
        for name, (default, _) in SWITCH_SETTINGS.items():
            value = given.get(name, default)
            if not isinstance(value, (bool, int)) or value not in (0, 1):
                raise ValueError(f"parameter {name!r} must be a boolean, got {value!r}")
            self.switches[name] = bool(value)
        self.sample_time = values["sample_time"]
        self.start_time = float(start_time)
        self._supply = values["supply_pressure"] / PASCAL_PER_BAR
        self._atmosphere = values["atmospheric_pressure"] / PASCAL_PER_BAR
        self._kp = (values["joint1_kp"], values["joint2_kp"])
        self._kd = (values["joint1_kd"], values["joint2_kd"])
        self._kfeed = (values["joint1_kfeed"], values["joint2_kfeed"])
        self._tau = values["derivative_filter_time"]
        self._rate_feedforward = self.switches["pressure_rate_feedforward"]
        self.regulators = tuple(PressureRegulator(
            k_inner=values[f"pam{j}_k_inner"],
            duty_grid=[values[f"duty_grid_{i + 1}"] for i in range(len(SEED001_DUTY_GRID))],
            inlet_alpha=[values[f"inlet_alpha_{i + 1}"] for i in range(len(SEED001_INLET_ALPHA))],
            exhaust_alpha=[values[f"exhaust_alpha_{i + 1}"] for i in range(len(SEED001_EXHAUST_ALPHA))],
            inlet_beta=values["inlet_beta"], exhaust_beta=values["exhaust_beta"],
            supply_pressure=self._supply, atmospheric_pressure=self._atmosphere,
            valve_dead_time=values["valve_dead_time"], pwm_period=values["pwm_period"],
            tolerance_band=values["tolerance_band"] / PASCAL_PER_BAR) for j in (1, 2))
        self.model = FeedforwardModel(
            mechanism={_MECHANISM_NAMES[k]: v for k, v in given.items() if k in _MECHANISM_NAMES},
            model={_MODEL_NAMES[k]: v for k, v in given.items() if k in _MODEL_NAMES},
            friction_compensation=self.switches["friction_compensation"],
            torque_ratio=_text("torque_ratio", given.get("torque_ratio")), supply_pressure=self._supply)
        self.table = None
        if self.mode == "cascade" and self.trajectory_kind != "inputs":
            if self.trajectory_kind == "cosine":
                trajectory = CosineTrajectory(
                    (values["joint1_trajectory_start"], values["joint2_trajectory_start"]),
                    (values["joint1_trajectory_amplitude"], values["joint2_trajectory_amplitude"]),
                    values["trajectory_angular_frequency"])
                end_time = self.start_time + values["trajectory_duration"]
            else:
                file = _text("trajectory_file", given.get("trajectory_file"))
                if not file:
                    raise ValueError("parameter 'trajectory_file' must name a CSV file when trajectory = 'csv'")
                trajectory = CsvTrajectory(file, _text("trajectory_unit", given.get("trajectory_unit")))
                end_time = max(trajectory.end_time, self.start_time + self.sample_time)
            self.table = FeedforwardTable(self.model, trajectory, self.start_time, end_time, self.sample_time)
        self.friction = None  # the per-muscle friction model, when it has anything to add
        friction_values = {p.name: values[p.name] for p in FRICTION_PARAMETERS}
        if self.switches["friction_adaptation"] or any(friction_values[name] for name in ESTIMATE_NAMES):
            if self.table is None:
                raise ValueError("the per-muscle friction model (pam*_viscous_friction, pam*_coulomb_friction, "
                                 "friction_adaptation) needs mode 'cascade' with trajectory 'cosine' or 'csv'")
            self.friction = MuscleFriction(friction_values, self.switches["friction_adaptation"], self.model,
                                           self.table)
        self.supply_monitor = SupplyMonitor(self.sample_time, self._supply)
        self._warnings: list = []
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to sample 0: no error history, valves closed."""
        self.sample_index = 0
        self._previous_error = [0.0, 0.0]          # deg
        self._error_rate = [0.0, 0.0]              # filtered, deg/s
        self._previous_demand = [0.0, 0.0]         # rad (cascade, inputs) or bar (pressure mode)
        self._older_demand = [0.0, 0.0]            # rad, one sample before that
        self._previous_feedforward = [0.0, 0.0]    # bar, online feed-forward of the last sample
        self._history = 0                          # samples seen (0, 1, 2+): which differences exist
        self._warned_table_end = False
        self._warned_unreachable = False
        self._warned_supply = False
        self.supply_monitor.reset()
        if self.friction is not None:
            self.friction.reset()
        self.outputs = CascadeOutputs([0.0] * 4, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
        self._set_initial_outputs()

    def _set_initial_outputs(self) -> None:
        if self.table is not None:
            friction = self.friction.feedforward(0)[0] if self.friction is not None else (0.0, 0.0)
            for j in range(2):
                feedforward = self.table.pressures[j][0] + friction[j]
                self.outputs.pressure_feedforwards[j] = feedforward * PASCAL_PER_BAR
                self.outputs.pressure_references[j] = self._clip(self._kfeed[j] * feedforward) * PASCAL_PER_BAR
                self.outputs.joint_references[j] = self.table.angles[j][0]

    _STATE_LISTS = ("_previous_error", "_error_rate", "_previous_demand", "_older_demand", "_previous_feedforward")

    def get_state(self) -> list:
        """Every internal value as a flat list of floats (restored by `set_state`)."""
        state = [float(self.sample_index), float(self._history), float(self._warned_table_end),
                 float(self._warned_unreachable), float(self._warned_supply)]
        for name in self._STATE_LISTS:
            state.extend(getattr(self, name))
        out = self.outputs
        state.extend(out.duties + out.pressure_references + out.pressure_feedforwards + out.joint_references)
        state.extend(self.supply_monitor.get_state())
        if self.friction is not None:
            state.extend(self.friction.get_state())
        return state

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from `get_state`."""
        state = [float(v) for v in state]
        friction_size = self.friction.state_size if self.friction is not None else 0
        expected = 5 + 2 * len(self._STATE_LISTS) + 10 + SupplyMonitor.STATE_SIZE + friction_size
        if len(state) != expected or not all(math.isfinite(v) for v in state):
            raise ValueError(f"controller state must be {expected} finite numbers, got {len(state)}")
        self.sample_index = int(state[0])
        self._history = int(state[1])
        self._warned_table_end = bool(state[2])
        self._warned_unreachable = bool(state[3])
        self._warned_supply = bool(state[4])
        position = 5
        for name in self._STATE_LISTS:
            setattr(self, name, state[position:position + 2])
            position += 2
        values = state[position:position + 10]
        self.outputs = CascadeOutputs(values[0:4], values[4:6], values[6:8], values[8:10])
        position += 10
        self.supply_monitor.set_state(state[position:position + SupplyMonitor.STATE_SIZE])
        if self.friction is not None:
            self.friction.set_state(state[position + SupplyMonitor.STATE_SIZE:])

    def snapshot(self) -> tuple:
        """The state `step` changes, cheaply copied (for going back after a refused step;
        `get_state` is the complete, serialisable form)."""
        out, monitor = self.outputs, self.supply_monitor
        return (self.sample_index, self._history, self._warned_table_end, self._warned_unreachable,
                self._warned_supply, self._previous_error[:], self._error_rate[:], self._previous_demand[:],
                self._older_demand[:], self._previous_feedforward[:], out.duties[:], out.pressure_references[:],
                out.pressure_feedforwards[:], out.joint_references[:], monitor.warned, monitor.streak[:],
                monitor.streak_start[:], self.friction.get_state() if self.friction is not None else None)

    def restore_snapshot(self, snapshot: tuple) -> None:
        """Go back to a `snapshot`."""
        (self.sample_index, self._history, self._warned_table_end, self._warned_unreachable, self._warned_supply,
         self._previous_error, self._error_rate, self._previous_demand, self._older_demand,
         self._previous_feedforward, duties, references, feedforwards, joint_references, warned, streak,
         streak_start, friction) = snapshot
        self.outputs = CascadeOutputs(duties, references, feedforwards, joint_references)
        monitor = self.supply_monitor
        monitor.warned, monitor.streak, monitor.streak_start = warned, streak, streak_start
        if friction is not None:
            self.friction.set_state(friction)

    @property
    def friction_estimates(self) -> list:
        """The per-muscle friction model in use: c_1, c_2 [N.s/m], Fc_1, Fc_2 [N] (`ESTIMATE_NAMES`)."""
        if self.friction is None:
            return [0.0] * 4
        (c1, fc1), (c2, fc2) = self.friction.estimates
        return [float(c1), float(c2), float(fc1), float(fc2)]

    def pop_warnings(self) -> list:
        """Warnings raised since the last call (messages), then forgotten."""
        if not self._warnings:
            return []
        warnings, self._warnings = self._warnings, []
        return warnings

    @property
    def has_warnings(self) -> bool:
        """Whether `pop_warnings` has anything to give."""
        return bool(self._warnings)

    def next_sample_index(self) -> int:
        """k of the next sample (the one `step` runs)."""
        return self.sample_index

    def sample_instant(self, index: int) -> float:
        """t_k of sample `index` [s]."""
        return self.start_time + index * self.sample_time

    # ------------------------------------------------------------------ one sample
    def _clip(self, pressure: float) -> float:
        return min(max(pressure, 0.0), self._supply)

    def step(self, joint_angles: Sequence[float], pam_pressures: Sequence[float],
             demands: Sequence[float] = (0.0, 0.0)) -> CascadeOutputs:
        """Run sample k (at `sample_instant(k)`) and advance to k + 1.

        Parameters
        ----------
        joint_angles : pair of float
            Measured theta_1 (absolute), theta_2 (relative) [rad].
        pam_pressures : pair of float
            Measured gauge pressures of PAM 1 and PAM 2 [Pa].
        demands : pair of float
            ``trajectory = "inputs"``: the joint reference angles [rad]; pressure mode: the
            pressure demands [Pa gauge]; ignored otherwise.

        Raises
        ------
        ValueError
            A non-finite input, or a pressure at or below vacuum; the state is unchanged.
        """
        theta1, theta2 = joint_angles
        p1, p2 = pam_pressures
        demand1, demand2 = demands
        isfinite = math.isfinite
        if not (isfinite(theta1) and isfinite(theta2) and isfinite(p1) and isfinite(p2) and isfinite(demand1)
                and isfinite(demand2)):
            for name, value in (("joint1_angle", theta1), ("joint2_angle", theta2), ("pam1_pressure", p1),
                                ("pam2_pressure", p2), ("demand 1", demand1), ("demand 2", demand2)):
                if not isfinite(value):
                    raise ValueError(f"{name} is not finite ({value!r})")
        measured = (p1 / PASCAL_PER_BAR, p2 / PASCAL_PER_BAR)
        vacuum = -self._atmosphere
        if measured[0] <= vacuum or measured[1] <= vacuum:
            j = 0 if measured[0] <= vacuum else 1
            raise ValueError(f"pam{j + 1}_pressure = {pam_pressures[j]!r} Pa gauge is at or below vacuum")
        out = self.outputs
        if self.mode == "pressure":
            self._pressure_sample(measured, demands)
        else:
            self._cascade_sample((theta1, theta2), measured, demands)
        self._history = min(self._history + 1, 2)
        self.sample_index += 1
        return out

    def _pressure_sample(self, measured, demands) -> None:
        out = self.outputs
        for j in range(2):
            reference = self._clip(demands[j] / PASCAL_PER_BAR)
            rate = 0.0
            if self._rate_feedforward and self._history:
                rate = (reference - self._previous_demand[j]) / self.sample_time
            self._previous_demand[j] = reference
            out.duties[2 * j], out.duties[2 * j + 1] = self.regulators[j].valve_duties(reference, measured[j], rate)
            self._watch_supply(j, reference, measured[j])
            out.pressure_references[j] = reference * PASCAL_PER_BAR
            out.pressure_feedforwards[j] = 0.0
            out.joint_references[j] = 0.0

    def _cascade_sample(self, angles, measured, demands) -> None:
        out = self.outputs
        if self.table is not None:
            feedforward, feedforward_rate, reference, next_reference = self._table_values()
            if self.friction is not None:
                self.friction.observe(angles, measured)
                friction, friction_rate = self.friction.feedforward(self.sample_index)
                feedforward = [feedforward[j] + friction[j] for j in range(2)]
                feedforward_rate = [feedforward_rate[j] + friction_rate[j] for j in range(2)]
        else:
            feedforward, feedforward_rate, reference = self._online_values(demands)
            next_reference = reference
        first = self._history == 0
        tau, ts, supply = self._tau, self.sample_time, self._supply
        previous_error, error_rates = self._previous_error, self._error_rate
        kp, kd, kfeed, rate_feedforward = self._kp, self._kd, self._kfeed, self._rate_feedforward
        duties = out.duties
        for j in (0, 1):
            error = (reference[j] - angles[j]) / _DEG
            if first:
                error_rate = 0.0
            else:  # backward difference through tau_d e' + e' = de/dt, backward Euler
                error_rate = (tau * error_rates[j] + (error - previous_error[j])) / (tau + ts)
            previous_error[j] = error
            error_rates[j] = error_rate
            correction = kp[j] * error + kd[j] * error_rate
            demand = kfeed[j] * feedforward[j] + JOINT_SIGNS[j] * correction
            if demand > supply and not self._warned_supply:
                self._warned_supply = True
                self._warnings.append(f"t = {self.sample_instant(self.sample_index):.4f} s: PAM {j + 1} asks for "
                                      f"p_ref = {demand:.3f} bar g, above the supply of {supply:g} bar g; "
                                      "clipped to the supply (reported once)")
            pressure_reference = min(max(demand, 0.0), supply)  # `_clip`
            rate = kfeed[j] * feedforward_rate[j] if rate_feedforward else 0.0
            duties[2 * j], duties[2 * j + 1] = self.regulators[j].valve_duties(pressure_reference, measured[j], rate)
            self._watch_supply(j, pressure_reference, measured[j])
            out.pressure_references[j] = pressure_reference * PASCAL_PER_BAR
            out.pressure_feedforwards[j] = feedforward[j] * PASCAL_PER_BAR
            out.joint_references[j] = next_reference[j]

    def _watch_supply(self, j, reference, measured) -> None:
        warning = self.supply_monitor.observe(j, reference, measured, self.outputs.duties[2 * j])
        if warning is not None:
            self._warnings.append(f"t = {self.sample_instant(self.sample_index):.4f} s: {warning}")

    def _table_values(self):
        table = self.table
        last = len(table) - 1
        k = self.sample_index
        if k > last:
            if not self._warned_table_end:
                self._warned_table_end = True
                self._warnings.append(f"t = {self.sample_instant(k):.4f} s is past the end of the feed-forward "
                                      f"table ({self.sample_instant(last):.4f} s): reference and feed-forward hold "
                                      "their last values")
            k = last
            rates = (0.0, 0.0)
        else:
            rates = (table.pressure_rates[0][k], table.pressure_rates[1][k])
        following = min(k + 1, last)
        return ((table.pressures[0][k], table.pressures[1][k]), rates,
                (table.angles[0][k], table.angles[1][k]), (table.angles[0][following], table.angles[1][following]))

    def _online_values(self, demands):
        ts = self.sample_time
        history = self._history
        rates, accelerations = [0.0, 0.0], [0.0, 0.0]
        for j in range(2):
            if history >= 1:
                rates[j] = (demands[j] - self._previous_demand[j]) / ts
            if history >= 2:
                accelerations[j] = (demands[j] - 2.0 * self._previous_demand[j] + self._older_demand[j]) / (ts * ts)
        p1, p2, eps1, eps2, f1, f2 = self.model.pressures(demands, rates, accelerations)
        feedforward = [p1, p2]
        for j, (pressure, eps, force) in enumerate(((p1, eps1, f1), (p2, eps2, f2))):
            problem = self.model.problem(j + 1, pressure, eps, force)
            if problem is not None:
                if not self._warned_unreachable:
                    self._warned_unreachable = True
                    self._warnings.append(f"reference input unreachable at t = {self.sample_instant(self.sample_index):.4f}"
                                          f" s, joint {j + 1}: {problem}; feed-forward clipped to [0, supply] "
                                          "(reported once)")
                feedforward[j] = self._clip(pressure)
        feedforward_rate = [0.0, 0.0]
        for j in range(2):
            if history >= 1:
                feedforward_rate[j] = (feedforward[j] - self._previous_feedforward[j]) / ts
            self._older_demand[j] = self._previous_demand[j]
            self._previous_demand[j] = demands[j]
            self._previous_feedforward[j] = feedforward[j]
        return feedforward, feedforward_rate, tuple(demands)
