"""Compiled right-hand side and RK4 integrator of the antagonistic PAM arm (models.md B).

Loaded through `fmus.common.jit_cache.load_kernel` so its machine code persists
across FMU extractions; `fmus.pam_plant.antagonistic_arm` is the Python interface.

State (12): ``[xv1, xv1', pA1, pB1, xv2, xv2', pA2, pB2, q1, q2, q1', q2']``: spool
positions normalised to [-1, 1] and their rates [1/s], absolute chamber pressures
[Pa], joint angles [rad] (q2 relative to link 1) and rates [rad/s].

Parameter vector: `PARAMETER_LAYOUT` (built by the interface module; pairs of
per-joint entries are adjacent so joint j reads ``index + j``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc, njit
from numba.extending import register_jitable

from fmus.common import planar_two_link
from fmus.common.compiled_step import (LEFT, PLANT_STEP_ROUNDED, PLANT_VECTOR_SIZE, SIGNATURE as STEP_SIGNATURE,
                                       plant_control_size, plant_step_begins, plant_step_ends)
from fmus.common.friction import end_stop_torque, smooth_friction
from fmus.common.input_limits import DIVERGED, clamp_inputs
from fmus.common.pam import mas_force, mas_volume, mas_volume_rate
from fmus.common.pneumatics import (chamber_gas_energy, chamber_pressure_rate,
                                    orifice_mass_flow, series_conductance)
from fmus.common.rk4 import all_finite, rk4_stage, rk4_update, substep_count

PARAMETER_LAYOUT = (
    "supply_pressure_absolute", "atmospheric_pressure", "valve_max_conductance",
    "critical_pressure_ratio", "laminar_pressure_ratio",
    "valve1_null_leakage", "valve2_null_leakage", "tube1_conductance", "tube2_conductance",
    "spool_natural_frequency", "spool_damping_ratio",
    "pam_force_area_a", "pam_force_area_b", "pam_rest_length", "pam_initial_contraction",
    "pulley_radius", "chamber_base_volume", "polytropic_index",
    "joint1_viscous_friction", "joint2_viscous_friction",
    "joint1_coulomb_friction", "joint2_coulomb_friction", "friction_velocity_scale",
    "joint1_limit", "joint2_limit", "end_stop_stiffness", "end_stop_damping", "end_stop_transition",
    "m11_constant", "m12_constant", "m22", "coupling", "first_moment_1", "first_moment_2",
    "gravity", "integration_step",
)
_INDEX = {name: i for i, name in enumerate(PARAMETER_LAYOUT)}
SUPPLY = _INDEX["supply_pressure_absolute"]
ATMOSPHERE = _INDEX["atmospheric_pressure"]
VALVE_CONDUCTANCE = _INDEX["valve_max_conductance"]
CRITICAL_RATIO = _INDEX["critical_pressure_ratio"]
LAMINAR_RATIO = _INDEX["laminar_pressure_ratio"]
NULL_LEAKAGE = _INDEX["valve1_null_leakage"]
TUBE_CONDUCTANCE = _INDEX["tube1_conductance"]
SPOOL_FREQUENCY = _INDEX["spool_natural_frequency"]
SPOOL_DAMPING = _INDEX["spool_damping_ratio"]
AREA_A = _INDEX["pam_force_area_a"]
AREA_B = _INDEX["pam_force_area_b"]
REST_LENGTH = _INDEX["pam_rest_length"]
INITIAL_CONTRACTION = _INDEX["pam_initial_contraction"]
PULLEY_RADIUS = _INDEX["pulley_radius"]
BASE_VOLUME = _INDEX["chamber_base_volume"]
POLYTROPIC_INDEX = _INDEX["polytropic_index"]
VISCOUS = _INDEX["joint1_viscous_friction"]
COULOMB = _INDEX["joint1_coulomb_friction"]
FRICTION_SCALE = _INDEX["friction_velocity_scale"]
JOINT_LIMIT = _INDEX["joint1_limit"]
STOP_STIFFNESS = _INDEX["end_stop_stiffness"]
STOP_DAMPING = _INDEX["end_stop_damping"]
STOP_TRANSITION = _INDEX["end_stop_transition"]
M11_CONSTANT = _INDEX["m11_constant"]
M12_CONSTANT = _INDEX["m12_constant"]
M22 = _INDEX["m22"]
COUPLING = _INDEX["coupling"]
FIRST_MOMENT_1 = _INDEX["first_moment_1"]
FIRST_MOMENT_2 = _INDEX["first_moment_2"]
GRAVITY = _INDEX["gravity"]
INTEGRATION_STEP = _INDEX["integration_step"]

STATE_SIZE = 12
INPUT_SIZE = 2
OUTPUT_SIZE = 8
#: layout of the work vector `advance` reads and writes (offsets into it): the state, the
#: inputs as received, the outputs after the step; then its scratch: the state at the step's
#: start, the sanitised voltages and the RK4 stages
INPUTS = STATE_SIZE
OUTPUTS = INPUTS + INPUT_SIZE
START = OUTPUTS + OUTPUT_SIZE
VOLTAGES = START + STATE_SIZE
STAGES = VOLTAGES + INPUT_SIZE         # k1, k2, k3, k4, stage: STATE_SIZE each
WORK_SIZE = STAGES + 5 * STATE_SIZE
#: centre voltage of the 5/3 valve [V]; also what a non-finite command becomes
CENTRE_VOLTAGE = 5.0
MAX_VOLTAGE = 10.0


@njit(error_model="numpy", inline="always")
def _joint_rates_and_torque(j, x, voltage, prm, dx):
    """Spool, valve flows and chamber pressures of joint j; returns its PAM torque [N m]."""
    o = 4 * j
    spool = x[o]
    spool_rate = x[o + 1]
    p_a = x[o + 2]
    p_b = x[o + 3]
    p_supply = prm[SUPPLY]
    p_atm = prm[ATMOSPHERE]
    b = prm[CRITICAL_RATIO]
    r_lam = prm[LAMINAR_RATIO]

    # models.md B.2 spool: 2nd order towards sat((U - 5)/5)
    command = (voltage - CENTRE_VOLTAGE) / CENTRE_VOLTAGE
    command = min(1.0, max(-1.0, command))
    w = prm[SPOOL_FREQUENCY]
    dx[o] = spool_rate
    dx[o + 1] = w * w * (command - spool) - 2.0 * prm[SPOOL_DAMPING] * w * spool_rate

    # smooth zero-lap edges s(x) = (x + sqrt(x^2 + xL^2))/2: P->A and B->R open with s(xv),
    # A->R and P->B with s(-xv); each in series with the chamber's tubing
    leak = prm[NULL_LEAKAGE + j]
    root = math.sqrt(spool * spool + leak * leak)
    c_max = prm[VALVE_CONDUCTANCE]
    c_tube = prm[TUBE_CONDUCTANCE + j]
    c_forward = series_conductance(c_max * 0.5 * (root + spool), c_tube)
    c_reverse = series_conductance(c_max * 0.5 * (root - spool), c_tube)
    mdot_a = (orifice_mass_flow(c_forward, p_supply, p_a, b, r_lam)
              - orifice_mass_flow(c_reverse, p_a, p_atm, b, r_lam))
    mdot_b = (orifice_mass_flow(c_reverse, p_supply, p_b, b, r_lam)
              - orifice_mass_flow(c_forward, p_b, p_atm, b, r_lam))

    # PAM A contracts as q grows: eps_A = eps0 + r q/L0, eps_B = eps0 - r q/L0
    q = x[8 + j]
    rate = x[10 + j]
    length = prm[REST_LENGTH]
    radius = prm[PULLEY_RADIUS]
    area_a = prm[AREA_A]
    area_b = prm[AREA_B]
    base = prm[BASE_VOLUME]
    n = prm[POLYTROPIC_INDEX]
    eps_a = prm[INITIAL_CONTRACTION] + radius * q / length
    eps_b = prm[INITIAL_CONTRACTION] - radius * q / length
    eps_rate = radius * rate / length
    dx[o + 2] = chamber_pressure_rate(
        p_a, mas_volume(eps_a, length, area_a, area_b, base),
        mas_volume_rate(eps_a, eps_rate, length, area_a, area_b), mdot_a, n)
    dx[o + 3] = chamber_pressure_rate(
        p_b, mas_volume(eps_b, length, area_a, area_b, base),
        mas_volume_rate(eps_b, -eps_rate, length, area_a, area_b), mdot_b, n)

    limit = prm[JOINT_LIMIT + j]
    return (radius * (mas_force(p_a - p_atm, eps_a, area_a, area_b)
                      - mas_force(p_b - p_atm, eps_b, area_a, area_b))
            - smooth_friction(rate, prm[VISCOUS + j], prm[COULOMB + j], prm[FRICTION_SCALE])
            + end_stop_torque(q, rate, -limit, limit, prm[STOP_STIFFNESS], prm[STOP_DAMPING], prm[STOP_TRANSITION]))


@njit(error_model="numpy", inline="always")
def derivatives_into(x, voltages, prm, dx):
    """Write dx/dt of the 12 states into `dx` for valve voltages held at `voltages` [V].

    Inlined into its callers (`advance` calls it four times per RK4 sub-step; a call
    of its own, with its arrays passed field by field, costs about a tenth of the step).
    """
    tau1 = _joint_rates_and_torque(0, x, voltages[0], prm, dx)
    tau2 = _joint_rates_and_torque(1, x, voltages[1], prm, dx)
    q1 = x[8]
    q2 = x[9]
    w1 = x[10]
    w2 = x[11]
    m11, m12, m22 = planar_two_link.mass_matrix(
        math.cos(q2), prm[M11_CONSTANT], prm[M12_CONSTANT], prm[M22], prm[COUPLING])
    c1, c2 = planar_two_link.coriolis_torques(math.sin(q2), w1, w2, prm[COUPLING])
    g1, g2 = planar_two_link.gravity_torques(q1, q2, prm[GRAVITY], prm[FIRST_MOMENT_1],
                                             prm[FIRST_MOMENT_2])
    a1, a2 = planar_two_link.solve_mass_matrix(m11, m12, m22, tau1 - c1 - g1, tau2 - c2 - g2)
    dx[8] = w1
    dx[9] = w2
    dx[10] = a1
    dx[11] = a2


@njit(cache=True, error_model="numpy")
def derivatives(x, voltages, prm):
    """dx/dt of the 12 states (new array) for valve voltages `voltages` [V]."""
    dx = np.empty(STATE_SIZE)
    derivatives_into(x, voltages, prm, dx)
    return dx


@register_jitable
def outputs_into(x, prm, y):
    """Write the outputs into `y`: q1, q2 [rad], q1', q2' [rad/s], pA1, pB1, pA2, pB2 gauge [Pa]."""
    p_atm = prm[ATMOSPHERE]
    y[0] = x[8]
    y[1] = x[9]
    y[2] = x[10]
    y[3] = x[11]
    y[4] = x[2] - p_atm
    y[5] = x[3] - p_atm
    y[6] = x[6] - p_atm
    y[7] = x[7] - p_atm


@njit(cache=True, error_model="numpy")
def outputs(x, prm):
    """Outputs (new array): q1, q2 [rad], q1', q2' [rad/s], pA1, pB1, pA2, pB2 gauge [Pa]."""
    y = np.empty(OUTPUT_SIZE)
    outputs_into(x, prm, y)
    return y


@njit(cache=True, error_model="numpy")
def advance(work, dt, prm):
    """Integrate the state in `work` in place over `dt` [s] with its (sanitised) voltages held.

    `work` is the plant's work vector (layout: `INPUTS`, `OUTPUTS`, ..., `WORK_SIZE`
    entries): the state and the valve voltages [V] are read from it, the state and the
    outputs after the step are written to it, nothing is allocated. Voltages are clamped
    to [0, 10] V, a non-finite one becomes 5 V (closed centre). Classical RK4 with
    n = ceil(dt / integration_step) equal sub-steps.

    Returns
    -------
    int
        Status word (`fmus.common.input_limits`): the non-finite and clamped inputs, and
        ``DIVERGED`` if the integration produced a non-finite state, which is then put back
        as it was before the call (the outputs are those of that state).
    """
    x = work[:STATE_SIZE]
    voltages = work[VOLTAGES:VOLTAGES + INPUT_SIZE]
    status = clamp_inputs(work[INPUTS:INPUTS + INPUT_SIZE], 0.0, MAX_VOLTAGE, CENTRE_VOLTAGE, voltages)
    start = work[START:START + STATE_SIZE]
    start[:] = x
    n = substep_count(dt, prm[INTEGRATION_STEP])
    h = dt / n if n > 0 else 0.0
    k1 = work[STAGES:STAGES + STATE_SIZE]
    k2 = work[STAGES + STATE_SIZE:STAGES + 2 * STATE_SIZE]
    k3 = work[STAGES + 2 * STATE_SIZE:STAGES + 3 * STATE_SIZE]
    k4 = work[STAGES + 3 * STATE_SIZE:STAGES + 4 * STATE_SIZE]
    stage = work[STAGES + 4 * STATE_SIZE:STAGES + 5 * STATE_SIZE]
    for _ in range(n):
        # the four stages in one loop, so that `derivatives_into` is inlined once (four
        # copies would add a third to the compile time): k_s = f(point_s), point_1 = x,
        # point_s+1 = x + (h/2, h/2, h)_s k_s
        for s in range(4):
            k = work[STAGES + s * STATE_SIZE:STAGES + (s + 1) * STATE_SIZE]
            derivatives_into(x if s == 0 else stage, voltages, prm, k)
            if s < 3:
                rk4_stage(x, k, h if s == 2 else 0.5 * h, stage)
        rk4_update(x, k1, k2, k3, k4, h)
    if not all_finite(x):
        x[:] = start
        status |= DIVERGED
    outputs_into(x, prm, work[OUTPUTS:OUTPUTS + OUTPUT_SIZE])
    return status


@njit(cache=True, error_model="numpy")
def stored_energy(x, prm):
    """Kinetic + gravity + gas energy [J]; constant with closed valves and no friction."""
    q1 = x[8]
    q2 = x[9]
    m11, m12, m22 = planar_two_link.mass_matrix(
        math.cos(q2), prm[M11_CONSTANT], prm[M12_CONSTANT], prm[M22], prm[COUPLING])
    energy = planar_two_link.kinetic_energy(m11, m12, m22, x[10], x[11])
    energy += planar_two_link.gravity_potential(q1, q2, prm[GRAVITY], prm[FIRST_MOMENT_1],
                                                prm[FIRST_MOMENT_2])
    length = prm[REST_LENGTH]
    radius = prm[PULLEY_RADIUS]
    for j in range(2):
        stroke = radius * x[8 + j] / length
        for side in range(2):
            eps = prm[INITIAL_CONTRACTION] + (stroke if side == 0 else -stroke)
            volume = mas_volume(eps, length, prm[AREA_A], prm[AREA_B], prm[BASE_VOLUME])
            energy += chamber_gas_energy(x[4 * j + 2 + side], volume, prm[POLYTROPIC_INDEX],
                                         prm[ATMOSPHERE])
    return energy


@njit(cache=True, error_model="numpy")
def chamber_volumes(x, prm):
    """Volumes [m^3] of the chambers in state order (A1, B1, A2, B2)."""
    volumes = np.empty(4)
    length = prm[REST_LENGTH]
    for j in range(2):
        stroke = prm[PULLEY_RADIUS] * x[8 + j] / length
        volumes[2 * j] = mas_volume(prm[INITIAL_CONTRACTION] + stroke, length, prm[AREA_A],
                                    prm[AREA_B], prm[BASE_VOLUME])
        volumes[2 * j + 1] = mas_volume(prm[INITIAL_CONTRACTION] - stroke, length, prm[AREA_A],
                                        prm[AREA_B], prm[BASE_VOLUME])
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
