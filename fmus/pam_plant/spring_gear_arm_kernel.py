"""Compiled right-hand side, PWM valve timing and event-exact RK4 of the spring-gear arm.

models.md C. Loaded through `fmus.common.jit_cache.load_kernel`;
`fmus.pam_plant.spring_gear_arm` is the Python interface.

State (11): ``[θ1, θ2, θ1', θ2', p1, p2, phase, d_in1, d_out1, d_in2, d_out2]``:
joint angles [rad] (θ1 absolute, θ2 relative) and rates [rad/s], absolute PAM
pressures [Pa], the time since the current PWM period started [s] and the four
duty cycles latched at that period start (inlet/exhaust of PAM 1, then PAM 2).
Only the first `ODE_SIZE` entries are integrated.

Parameter vector: the `spring_gear_kinematics.mechanism_vector` followed by
`PLANT_LAYOUT` (built by the interface module).
"""
from __future__ import annotations

import numpy as np
from numba import carray, cfunc, njit
from numba.extending import register_jitable

from fmus.common import planar_two_link
from fmus.common import spring_gear_kinematics as sgk
from fmus.common.compiled_step import (LEFT, PLANT_STEP_ROUNDED, PLANT_VECTOR_SIZE, SIGNATURE as STEP_SIGNATURE,
                                       plant_control_size, plant_step_begins, plant_step_ends)
from fmus.common.friction import end_stop_torque, smooth_friction
from fmus.common.input_limits import DIVERGED, clamp_inputs
from fmus.common.pam import (PASCAL_PER_BAR, dmsp_elastic_energy, dmsp_static_force,
                             dmsp_volume, dmsp_volume_rate)
from fmus.common.pneumatics import chamber_gas_energy, chamber_pressure_rate, orifice_mass_flow
from fmus.common.rk4 import all_finite, rk4_stage, rk4_update, substep_count

PLANT_LAYOUT = (
    "supply_pressure_absolute", "atmospheric_pressure", "inlet_conductance", "exhaust_conductance",
    "critical_pressure_ratio", "laminar_pressure_ratio", "chamber_base_volume", "polytropic_index",
    "pam_coefficient_a1", "pam_coefficient_a2", "pam_coefficient_a3", "pam_coefficient_a4",
    "pam_coefficient_a5", "pam_coefficient_a6", "pam_coefficient_a7", "pam_coefficient_a8",
    "pam_viscous_friction", "pam_coulomb_friction", "pam_friction_velocity_scale",
    "joint1_viscous_friction", "joint2_viscous_friction",
    "joint1_coulomb_friction", "joint2_coulomb_friction", "joint_friction_velocity_scale",
    "joint1_lower_limit", "joint2_lower_limit", "joint1_upper_limit", "joint2_upper_limit",
    "end_stop_stiffness", "end_stop_damping", "end_stop_transition",
    "pwm_period", "valve_opening_delay", "valve_closing_delay", "integration_step",
)
_INDEX = {name: sgk.MECHANISM_VECTOR_SIZE + i for i, name in enumerate(PLANT_LAYOUT)}
VECTOR_SIZE = sgk.MECHANISM_VECTOR_SIZE + len(PLANT_LAYOUT)
SUPPLY = _INDEX["supply_pressure_absolute"]
ATMOSPHERE = _INDEX["atmospheric_pressure"]
INLET_CONDUCTANCE = _INDEX["inlet_conductance"]
EXHAUST_CONDUCTANCE = _INDEX["exhaust_conductance"]
CRITICAL_RATIO = _INDEX["critical_pressure_ratio"]
LAMINAR_RATIO = _INDEX["laminar_pressure_ratio"]
BASE_VOLUME = _INDEX["chamber_base_volume"]
POLYTROPIC_INDEX = _INDEX["polytropic_index"]
PAM_COEFFICIENTS = _INDEX["pam_coefficient_a1"]
PAM_VISCOUS = _INDEX["pam_viscous_friction"]
PAM_COULOMB = _INDEX["pam_coulomb_friction"]
PAM_FRICTION_SCALE = _INDEX["pam_friction_velocity_scale"]
JOINT_VISCOUS = _INDEX["joint1_viscous_friction"]
JOINT_COULOMB = _INDEX["joint1_coulomb_friction"]
JOINT_FRICTION_SCALE = _INDEX["joint_friction_velocity_scale"]
LOWER_LIMIT = _INDEX["joint1_lower_limit"]
UPPER_LIMIT = _INDEX["joint1_upper_limit"]
STOP_STIFFNESS = _INDEX["end_stop_stiffness"]
STOP_DAMPING = _INDEX["end_stop_damping"]
STOP_TRANSITION = _INDEX["end_stop_transition"]
PWM_PERIOD = _INDEX["pwm_period"]
OPENING_DELAY = _INDEX["valve_opening_delay"]
CLOSING_DELAY = _INDEX["valve_closing_delay"]
INTEGRATION_STEP = _INDEX["integration_step"]

ODE_SIZE = 6
STATE_SIZE = 11
PHASE = 6
LATCHED_DUTIES = 7
INPUT_SIZE = 4
OUTPUT_SIZE = 6
#: layout of the work vector `advance` reads and writes (offsets into it): the state, the
#: inputs as received, the outputs after the step; then its scratch: the state at the step's
#: start, the sanitised duties, the RK4 stages and the open windows of the four valves
INPUTS = STATE_SIZE
OUTPUTS = INPUTS + INPUT_SIZE
START = OUTPUTS + OUTPUT_SIZE
DUTIES = START + STATE_SIZE
STAGES = DUTIES + INPUT_SIZE           # k1, k2, k3, k4, stage: ODE_SIZE each
VALVES = STAGES + 5 * ODE_SIZE         # open flags, window starts, window ends: 4 each
WORK_SIZE = VALVES + 3 * 4
#: valve switching instants closer than this are merged [s]
EVENT_TOLERANCE = 1e-12


@register_jitable
def valve_open_window(duty, period, opening_delay, closing_delay):
    """Interval of a PWM period during which an on/off valve is open (models.md C.4).

    The command is high on [0, d T); the valve is open on
    ``[t_open, min(d T + t_close, T))``, and never if ``d T <= t_open``.

    Parameters
    ----------
    duty : float
        Latched duty cycle d in [0, 1] [-].
    period : float
        PWM period T [s].
    opening_delay, closing_delay : float
        t_open, t_close [s] (seed 001 Sec. 4.1: 1.7 ms, 2 ms).

    Returns
    -------
    tuple of float
        (start, end) [s] from the period start; (-1, -1) if the valve stays shut.
    """
    on_time = duty * period
    if on_time <= opening_delay:
        return -1.0, -1.0
    return opening_delay, min(on_time + closing_delay, period)


@njit(error_model="numpy", inline="always")
def _dynamics(x, prm, coefficients):
    """Joint accelerations and the transmission data the chamber equations reuse."""
    theta1 = x[0]
    theta2 = x[1]
    rate1 = x[2]
    rate2 = x[3]
    p_atm = prm[ATMOSPHERE]
    rest = prm[sgk.PAM_REST_LENGTH]
    eps1, lever1, slope1 = sgk.joint1_transmission(theta1, prm)
    eps2, lever2, slope2 = sgk.joint2_transmission(theta2, prm)
    # PAM length rate per joint rate [m/rad]: generalised force = F * arm (virtual work, C.3)
    arm1 = rest * slope1
    arm2 = rest * slope2
    force1 = max(0.0, dmsp_static_force(eps1, (x[4] - p_atm) / PASCAL_PER_BAR, coefficients))
    force2 = max(0.0, dmsp_static_force(eps2, (x[5] - p_atm) / PASCAL_PER_BAR, coefficients))
    pam_friction1 = smooth_friction(arm1 * rate1, prm[PAM_VISCOUS], prm[PAM_COULOMB],
                                    prm[PAM_FRICTION_SCALE])
    pam_friction2 = smooth_friction(arm2 * rate2, prm[PAM_VISCOUS], prm[PAM_COULOMB],
                                    prm[PAM_FRICTION_SCALE])
    torque1 = ((force1 - pam_friction1) * arm1 + sgk.spring1(theta1, prm)[1]
               - smooth_friction(rate1, prm[JOINT_VISCOUS], prm[JOINT_COULOMB], prm[JOINT_FRICTION_SCALE])
               + end_stop_torque(theta1, rate1, prm[LOWER_LIMIT], prm[UPPER_LIMIT],
                                 prm[STOP_STIFFNESS], prm[STOP_DAMPING], prm[STOP_TRANSITION]))
    torque2 = ((force2 - pam_friction2) * arm2 + sgk.spring2(theta2, prm)[1]
               - smooth_friction(rate2, prm[JOINT_VISCOUS + 1], prm[JOINT_COULOMB + 1],
                                 prm[JOINT_FRICTION_SCALE])
               + end_stop_torque(theta2, rate2, prm[LOWER_LIMIT + 1], prm[UPPER_LIMIT + 1],
                                 prm[STOP_STIFFNESS], prm[STOP_DAMPING], prm[STOP_TRANSITION]))
    m11, m12, m22 = sgk.mass_matrix(theta2, prm)
    c1, c2 = sgk.coriolis_torques(theta2, rate1, rate2, prm)
    g1, g2 = sgk.gravity_torques(theta1, theta2, prm)
    acc1, acc2 = planar_two_link.solve_mass_matrix(m11, m12, m22, torque1 - c1 - g1, torque2 - c2 - g2)
    return acc1, acc2, eps1, slope1, eps2, slope2


@njit(cache=True, error_model="numpy")
def joint_accelerations(x, prm):
    """Forward dynamics: (θ1'', θ2'') [rad/s^2] at the state `x` (valves play no role)."""
    coefficients = prm[PAM_COEFFICIENTS:PAM_COEFFICIENTS + 8]
    acc1, acc2, _, _, _, _ = _dynamics(x, prm, coefficients)
    return acc1, acc2


@njit(error_model="numpy", inline="always")
def derivatives_into(x, valves, prm, coefficients, dx):
    """Write d/dt of the 6 ODE states into `dx` with valve flags `valves` (1 open, 0 shut).

    `valves` = [inlet 1, exhaust 1, inlet 2, exhaust 2]; with inlet and exhaust of
    one PAM open together, both flows act (two independent 2/2 valves).

    Inlined into its callers (`advance` calls it four times per RK4 sub-step; a call
    of its own, with its arrays passed field by field, costs about a tenth of the step).
    """
    acc1, acc2, eps1, slope1, eps2, slope2 = _dynamics(x, prm, coefficients)
    p_supply = prm[SUPPLY]
    p_atm = prm[ATMOSPHERE]
    b = prm[CRITICAL_RATIO]
    r_lam = prm[LAMINAR_RATIO]
    rest = prm[sgk.PAM_REST_LENGTH]
    base = prm[BASE_VOLUME]
    n = prm[POLYTROPIC_INDEX]
    for j in range(2):
        p = x[4 + j]
        mass_flow = 0.0
        if valves[2 * j] > 0.0:
            mass_flow += orifice_mass_flow(prm[INLET_CONDUCTANCE], p_supply, p, b, r_lam)
        if valves[2 * j + 1] > 0.0:
            mass_flow -= orifice_mass_flow(prm[EXHAUST_CONDUCTANCE], p, p_atm, b, r_lam)
        eps = eps1 if j == 0 else eps2
        eps_rate = (slope1 * x[2]) if j == 0 else (slope2 * x[3])
        dx[4 + j] = chamber_pressure_rate(
            p, dmsp_volume(eps, rest, base, coefficients),
            dmsp_volume_rate(eps, eps_rate, rest, coefficients), mass_flow, n)
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = acc1
    dx[3] = acc2


@njit(cache=True, error_model="numpy")
def derivatives(x, valves, prm):
    """d/dt of the 6 ODE states (new array) for valve flags `valves`."""
    dx = np.empty(ODE_SIZE)
    derivatives_into(x, valves, prm, prm[PAM_COEFFICIENTS:PAM_COEFFICIENTS + 8], dx)
    return dx


@register_jitable
def outputs_into(x, prm, y):
    """Write the outputs into `y`: θ1, θ2 [rad], θ1', θ2' [rad/s], p1, p2 gauge [Pa]."""
    for i in range(4):
        y[i] = x[i]
    y[4] = x[4] - prm[ATMOSPHERE]
    y[5] = x[5] - prm[ATMOSPHERE]


@njit(cache=True, error_model="numpy")
def outputs(x, prm):
    """Outputs (new array): θ1, θ2 [rad], θ1', θ2' [rad/s], p1, p2 gauge [Pa]."""
    y = np.empty(OUTPUT_SIZE)
    outputs_into(x, prm, y)
    return y


@njit(cache=True, error_model="numpy")
def advance(work, dt, prm):
    """Integrate the state in `work` in place over `dt` [s] with its (sanitised) duty inputs held.

    `work` is the plant's work vector (layout: `INPUTS`, `OUTPUTS`, ..., `WORK_SIZE`
    entries): the state and the duty inputs [-] are read from it, the state and the
    outputs after the step are written to it, nothing is allocated. Duties are clamped to
    [0, 1], a non-finite one becomes 0 (closed). The PWM waveform is generated here: at
    each period start the duties are latched; the step is split exactly at every valve
    switching instant, and each segment between instants is integrated with equal RK4
    sub-steps of at most `integration_step`, the valve flags constant.

    Returns
    -------
    int
        Status word (`fmus.common.input_limits`): the non-finite and clamped inputs, and
        ``DIVERGED`` if the integration produced a non-finite state, which is then put back
        as it was before the call (the outputs are those of that state).
    """
    x = work[:STATE_SIZE]
    duties = work[DUTIES:DUTIES + INPUT_SIZE]
    status = clamp_inputs(work[INPUTS:INPUTS + INPUT_SIZE], 0.0, 1.0, 0.0, duties)
    start = work[START:START + STATE_SIZE]
    start[:] = x
    coefficients = prm[PAM_COEFFICIENTS:PAM_COEFFICIENTS + 8]
    period = prm[PWM_PERIOD]
    t_open = prm[OPENING_DELAY]
    t_close = prm[CLOSING_DELAY]
    max_step = prm[INTEGRATION_STEP]
    k1 = work[STAGES:STAGES + ODE_SIZE]
    k2 = work[STAGES + ODE_SIZE:STAGES + 2 * ODE_SIZE]
    k3 = work[STAGES + 2 * ODE_SIZE:STAGES + 3 * ODE_SIZE]
    k4 = work[STAGES + 3 * ODE_SIZE:STAGES + 4 * ODE_SIZE]
    stage = work[STAGES + 4 * ODE_SIZE:STAGES + 5 * ODE_SIZE]
    valves = work[VALVES:VALVES + 4]
    starts = work[VALVES + 4:VALVES + 8]
    ends = work[VALVES + 8:VALVES + 12]
    remaining = dt
    while remaining > 0.0:
        if x[PHASE] >= period - EVENT_TOLERANCE:
            x[PHASE] = 0.0
            for v in range(4):
                x[LATCHED_DUTIES + v] = duties[v]
        phase = x[PHASE]
        next_event = period
        for v in range(4):
            starts[v], ends[v] = valve_open_window(x[LATCHED_DUTIES + v], period, t_open, t_close)
            if starts[v] >= 0.0:
                if phase + EVENT_TOLERANCE < starts[v] < next_event:
                    next_event = starts[v]
                if phase + EVENT_TOLERANCE < ends[v] < next_event:
                    next_event = ends[v]
        segment = next_event - phase
        last = segment >= remaining - EVENT_TOLERANCE
        if last:
            segment = remaining
        middle = phase + 0.5 * segment
        for v in range(4):
            valves[v] = 1.0 if starts[v] <= middle < ends[v] else 0.0
        n = substep_count(segment, max_step)
        h = segment / n if n > 0 else 0.0
        for _ in range(n):
            # the four stages in one loop, so that `derivatives_into` is inlined once (four
            # copies would add a third to the compile time): k_s = f(point_s), point_1 = x,
            # point_s+1 = x + (h/2, h/2, h)_s k_s
            for s in range(4):
                k = work[STAGES + s * ODE_SIZE:STAGES + (s + 1) * ODE_SIZE]
                derivatives_into(x if s == 0 else stage, valves, prm, coefficients, k)
                if s < 3:
                    rk4_stage(x, k, h if s == 2 else 0.5 * h, stage)
            rk4_update(x, k1, k2, k3, k4, h)
        if last:
            x[PHASE] = phase + segment
            break
        x[PHASE] = next_event
        remaining -= segment
    if not all_finite(x):
        x[:] = start
        status |= DIVERGED
    outputs_into(x, prm, work[OUTPUTS:OUTPUTS + OUTPUT_SIZE])
    return status


@njit(cache=True, error_model="numpy")
def stored_energy(x, prm):
    """Kinetic + spring + PAM elastic + gas + gravity energy [J].

    Constant with closed valves, no friction, the end stops untouched and both
    muscles taut (F_stat > 0).
    """
    coefficients = prm[PAM_COEFFICIENTS:PAM_COEFFICIENTS + 8]
    theta1 = x[0]
    theta2 = x[1]
    m11, m12, m22 = sgk.mass_matrix(theta2, prm)
    energy = planar_two_link.kinetic_energy(m11, m12, m22, x[2], x[3])
    energy += planar_two_link.gravity_potential(theta1, theta2, prm[sgk.GRAVITY],
                                                prm[sgk.FIRST_MOMENT_1], prm[sgk.FIRST_MOMENT_2])
    energy += sgk.spring_energy(theta1, theta2, prm)
    rest = prm[sgk.PAM_REST_LENGTH]
    eps1 = sgk.joint1_transmission(theta1, prm)[0]
    eps2 = sgk.joint2_transmission(theta2, prm)[0]
    for eps, p in ((eps1, x[4]), (eps2, x[5])):
        energy += dmsp_elastic_energy(eps, rest, coefficients)
        energy += chamber_gas_energy(p, dmsp_volume(eps, rest, prm[BASE_VOLUME], coefficients),
                                     prm[POLYTROPIC_INDEX], prm[ATMOSPHERE])
    return energy


@njit(cache=True, error_model="numpy")
def chamber_volumes(x, prm):
    """Volumes [m^3] of PAM 1 and PAM 2 at the state `x`."""
    coefficients = prm[PAM_COEFFICIENTS:PAM_COEFFICIENTS + 8]
    rest = prm[sgk.PAM_REST_LENGTH]
    volumes = np.empty(2)
    volumes[0] = dmsp_volume(sgk.joint1_transmission(x[0], prm)[0], rest, prm[BASE_VOLUME], coefficients)
    volumes[1] = dmsp_volume(sgk.joint2_transmission(x[1], prm)[0], rest, prm[BASE_VOLUME], coefficients)
    return volumes


PLANT_CONTROL_SIZE = plant_control_size(INPUT_SIZE, OUTPUT_SIZE)


@cfunc(STEP_SIGNATURE, cache=True)
def fmu_step(arrays, t, h):
    """The FMU's doStep without Python: ``arrays[2]`` the work vector, ``arrays[3]`` the
    parameter vector (`fmus.common.compiled_step.plant_step_begins`). Both plant kernels
    define it alike: numba does not cache a cfunc that is given ``advance`` as an argument."""
    control = carray(arrays[1], (PLANT_CONTROL_SIZE,))
    work = carray(arrays[2], (WORK_SIZE,))
    if not plant_step_begins(arrays[0], control, work, t, h, INPUTS, INPUT_SIZE):
        return LEFT
    if advance(work, control[PLANT_STEP_ROUNDED], carray(arrays[3], (int(control[PLANT_VECTOR_SIZE]),))) != 0:
        return LEFT
    return plant_step_ends(arrays[0], control, work, t, h, INPUT_SIZE, OUTPUTS, OUTPUT_SIZE)
