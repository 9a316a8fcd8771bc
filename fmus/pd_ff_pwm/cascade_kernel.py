"""Compiled sample of the seed-001 PD + feed-forward cascade (numba; no FMI).

One call runs one controller sample: the input checks, the feed-forward lookup, the outer
PD loop per joint, the inner pressure loop per PAM (seed 001 eqs. 28-32) and the stall
watch of the supply. `fmus.pd_ff_pwm.cascade` (the controller) and
`fmus.pd_ff_pwm.pressure_regulator` (the valve model) are the Python interfaces; they
load this module through `fmus.common.jit_cache.load_kernel`. Everything here is
ordinary float arithmetic in the order of the formulas as written, so that a sample gives
the same bits as the same formulas evaluated by CPython: no fast-math (no fused
multiply-add, no reassociation), ``math.exp`` is the C library's as in CPython, a division
by zero raises ZeroDivisionError as there, and `python_max`/`python_min` keep the builtins'
choice between equal values (the sign of a zero).

Units: angles in the loops deg, pressures bar (gauge unless ``absolute``), rates per s;
the outputs in the store SI (Pa gauge, rad).

Three float64 arrays carry everything:

- ``constants``: the controller's parameters (`SAMPLE_TIME` ... `REGULATOR_SIZE`), then the
  two regulators' vectors (`R_K_INNER` ... `R_TABLES` layout, `PressureRegulator.vector`;
  PAM 1 then PAM 2);
- ``table``: the offline feed-forward, one row per sample, columns `TABLE_COLUMNS`
  (a single unused row without a table);
- ``store``: the controller state (the first `STATE_SIZE` entries, the layout of
  `PdFfPwmController.get_state`), then the per-sample exchange with the Python side
  (`EXTRA_FEEDFORWARD`, `EXTRA_FEEDFORWARD_RATE` in; the `REPORT_*` values of a warning out).

A sample returns 0, a positive sum of event bits (warnings the Python side words), or
``-input_fault(...)`` for an input it refuses, before anything in the store is touched.
"""
from __future__ import annotations

import math

from numba import carray, cfunc, njit
from numba.extending import register_jitable

from fmus.common.compiled_step import LEFT, SIGNATURE as STEP_SIGNATURE, TAKEN, TIME, starts_where_the_last_ended

PASCAL_PER_BAR = 1e5
#: rad per deg
DEGREE = math.pi / 180.0

# ---------------------------------------------------------------- supply watch (the stall of a muscle)
# The controller clips p_ref to its own supply pressure, but the rig's supply may be lower (a
# regulator set to 5 bar g under a controller told 6); then a muscle asked for more stalls below
# p_ref with its inlet open. Reported once: PAM i's inlet open on every sample for STALL_TIME,
# p_ref above the measured pressure by more than STALL_ERROR throughout, and the pressure risen
# by less than STALL_RISE.
#: how long the inlet stays open without effect before the watch reports [s]
STALL_TIME = 0.2
#: p_ref - p that counts as asking for more [bar]
STALL_ERROR = 0.1
#: largest pressure rise over STALL_TIME of a stalled muscle [bar]
STALL_RISE = 0.02

# ---------------------------------------------------------------- regulator vector (one PAM)
R_K_INNER = 0            # k_inner of eq. (28) [1/s]
R_ATMOSPHERE = 1         # absolute ambient pressure [bar]
R_SUPPLY_ABSOLUTE = 2    # absolute supply pressure [bar]
R_INLET_BETA = 3         # beta of eq. (30), inflating [-]
R_EXHAUST_BETA = 4       # beta of eq. (30), deflating [-]
R_MINIMUM_DUTY = 5       # td / T of eq. (31) [-]
R_TOLERANCE_BAND = 6     # delta of eq. (32) [bar]
R_TABLE_SIZE = 7         # n: entries of each table below (the origin included)
R_TABLES = 8             # |u| [n], |alpha| inlet [n], |alpha| exhaust [n] [-, 1/s, 1/s]

# ---------------------------------------------------------------- controller constants
SAMPLE_TIME = 0          # Ts [s]
FILTER_TIME = 1          # tau_d of the error-rate filter [s]
SUPPLY = 2               # gauge supply [bar]: p_ref within [0, supply]
ATMOSPHERE = 3           # absolute ambient pressure [bar]: a pressure at or below -ATMOSPHERE is vacuum
KP = 4                   # kp of joints 1, 2 [bar/deg]
KD = 6                   # kd of joints 1, 2 [bar.s/deg]
KFEED = 8                # kfeed of joints 1, 2 [-]
RATE_FEEDFORWARD = 10    # 1: add kfeed dP_ff/dt (pressure mode: the demand's rate) to eq. (28); 0: not
ONLINE_FEEDFORWARD = 11  # 1: the feed-forward is EXTRA_FEEDFORWARD* of the store (trajectory inputs); 0: the table
FRICTION = 12            # 1: add EXTRA_FEEDFORWARD* (the friction model) to the table's values; 0: not
STALL_SAMPLES = 13       # samples of an open inlet without effect that make a stall
REGULATOR_SIZE = 14      # length of one regulator vector
REGULATORS = 15          # the regulator vectors of PAM 1 and PAM 2
CONTROLLER_CONSTANTS = REGULATORS

# ---------------------------------------------------------------- table columns
P_FF = 0                 # P_ff of joints 1, 2 [bar g]
P_FF_RATE = 2            # dP_ff/dt [bar/s]
ANGLE = 4                # theta_d [rad]
TABLE_COLUMNS = 6

# ---------------------------------------------------------------- store
SAMPLE_INDEX = 0         # k of the next sample
HISTORY = 1              # samples seen, 0, 1 or 2 (2: two or more)
WARNED_TABLE_END = 2     # 1 once the sample past the table's end was reported
WARNED_UNREACHABLE = 3   # 1 once an unreachable reference input was reported (set by the Python side)
WARNED_SUPPLY = 4        # 1 once a p_ref above the supply was reported
PREVIOUS_ERROR = 5       # e of the last sample, joints 1, 2 [deg]
ERROR_RATE = 7           # filtered e' of the last sample [deg/s]
PREVIOUS_DEMAND = 9      # demand of the last sample: rad (trajectory inputs) or bar (pressure mode)
OLDER_DEMAND = 11        # the one before [rad]
PREVIOUS_FEEDFORWARD = 13  # online feed-forward of the last sample [bar]
DUTIES = 15              # pam1 inlet, pam1 exhaust, pam2 inlet, pam2 exhaust [-]
PRESSURE_REFERENCES = 19  # p_ref of PAMs 1, 2 [Pa g]
PRESSURE_FEEDFORWARDS = 21  # P_ff of PAMs 1, 2 [Pa g]
JOINT_REFERENCES = 23    # theta_d of joints 1, 2 at the next sample instant [rad]
OUTPUTS = DUTIES         # the 10 outputs, DUTIES ... JOINT_REFERENCES
OUTPUT_SIZE = 10
STALL_WARNED = 25        # 1 once a stall was reported
STALL_STREAK = 26        # samples in the current stall candidate of PAMs 1, 2
STALL_START = 28         # measured pressure when it began [bar]
STATE_SIZE = 30
EXTRA_FEEDFORWARD = 30   # in: pressure [bar] the Python side adds (friction) or gives (online), PAMs 1, 2
EXTRA_FEEDFORWARD_RATE = 32  # in: its rate [bar/s]
REPORT_SUPPLY_DEMAND = 34    # out: the p_ref asked for above the supply [bar g]
REPORT_STALL_REFERENCE = 35  # out: p_ref of the stalled muscle [bar g]
REPORT_STALL_MEASURED = 36   # out: its measured pressure [bar g]
STORE_SIZE = 37

# ---------------------------------------------------------------- event bits of a sample
TABLE_END = 1            # the first sample past the end of the table
SUPPLY_WARNING = 2       # p_ref above the supply (<< pam: PAM 1 or 2)
STALL_WARNING = 8        # a muscle stalls below p_ref with its inlet open (<< pam)

#: input_fault codes 1..6 name these inputs (not finite); 7, 8: PAM 1, 2 at or below vacuum
INPUT_NAMES = ("joint1_angle", "joint2_angle", "pam1_pressure", "pam2_pressure", "demand 1", "demand 2")
VACUUM_FAULT = 7
# The entry points are compiled for float64 inputs and arrays (signatures given, so ints,
# bools and other floats convert on the call, as Python's arithmetic would take them)
INPUTS = ", ".join(["float64"] * len(INPUT_NAMES))


@register_jitable
def python_max(a, b):
    """``max(a, b)`` as Python's builtin: `a` unless ``b > a``."""
    return b if b > a else a


@register_jitable
def python_min(a, b):
    """``min(a, b)`` as Python's builtin: `a` unless ``b < a``."""
    return b if b < a else a


@njit("float64(float64, float64)", cache=True)
def clip_pressure(pressure, supply):
    """`pressure` clipped to [0, supply] [bar]."""
    return python_min(python_max(pressure, 0.0), supply)


# ---------------------------------------------------------------- valve model, eqs. (28)-(32)
@njit("float64(float64, float64[:], float64[:])", cache=True)
def interpolate(x, xp, fp):
    """``numpy.interp(x, xp, fp)`` for one float `x`, bit for bit (`xp` strictly increasing).

    Below ``xp[0]`` ``fp[0]``, from ``xp[-1]`` on ``fp[-1]``; inside, the segment's slope
    times the offset plus its start value, numpy's operations in numpy's order.
    """
    if x != x:
        return x
    n = xp.shape[0]
    if x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    low, high = 0, n  # bisection: j is the last index with xp[j] <= x
    while low < high:
        middle = (low + high) // 2
        if x < xp[middle]:
            high = middle
        else:
            low = middle + 1
    j = low - 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if value != value:  # numpy's fallback for a non-finite slope
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if value != value and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


@register_jitable
def _tables(regulator):
    """The |u|, inlet |alpha| and exhaust |alpha| tables of a regulator vector."""
    n = int(regulator[R_TABLE_SIZE])
    return (regulator[R_TABLES:R_TABLES + n], regulator[R_TABLES + n:R_TABLES + 2 * n],
            regulator[R_TABLES + 2 * n:R_TABLES + 3 * n])


@register_jitable
def _upstream(regulator, inflating, pressure):
    """(p_up [bar a], exp(-beta p_r)) of eq. (30) at gauge pressure `pressure` [bar]."""
    absolute = pressure + regulator[R_ATMOSPHERE]
    if inflating:
        supply = regulator[R_SUPPLY_ABSOLUTE]
        return supply, math.exp(-regulator[R_INLET_BETA] * absolute / supply)
    return absolute, math.exp(-regulator[R_EXHAUST_BETA] * regulator[R_ATMOSPHERE] / absolute)


@njit("float64(float64[:], float64, float64)", cache=True)
def pressure_rate(regulator, duty, pressure):
    """Pressure rate eq. (30) predicts at duty u in [-1, 1] (> 0 inlet) and gauge `pressure` [bar/s]."""
    duties, inlet, exhaust = _tables(regulator)
    inflating = duty >= 0.0
    alpha = interpolate(abs(duty), duties, inlet if inflating else exhaust)
    upstream, decay = _upstream(regulator, inflating, pressure)
    return (alpha if inflating else -alpha) * upstream * decay


@njit("float64(float64[:], float64, float64)", cache=True)
def duty_for_rate(regulator, rate, pressure):
    """Inverse of eq. (30): the duty u in [-1, 1] whose predicted rate is `rate` [bar/s]."""
    duties, inlet, exhaust = _tables(regulator)
    inflating = rate >= 0.0
    upstream, decay = _upstream(regulator, inflating, pressure)
    alpha_required = abs(rate) / (upstream * decay)
    table = inlet if inflating else exhaust
    if alpha_required >= table[table.shape[0] - 1]:
        magnitude = duties[duties.shape[0] - 1]
    else:
        magnitude = interpolate(alpha_required, table, duties)
    return magnitude if inflating else -magnitude


@njit("UniTuple(float64, 2)(float64[:], float64, float64, float64)", cache=True)
def valve_duties(regulator, reference, pressure, reference_rate):
    """(inlet, exhaust) duties of one sample, eqs. (28)-(32): p_ref, measured p [bar g], rate feed-forward [bar/s]."""
    if abs(reference - pressure) <= regulator[R_TOLERANCE_BAND]:  # eq. (32)
        return 0.0, 0.0
    rate = reference_rate + regulator[R_K_INNER] * (reference - pressure)  # eq. (28)
    duty = duty_for_rate(regulator, rate, pressure)
    magnitude = abs(duty)
    if magnitude == 0.0:
        return 0.0, 0.0
    magnitude = python_min(1.0, python_max(magnitude, regulator[R_MINIMUM_DUTY]))  # eq. (31)
    return (magnitude, 0.0) if duty > 0.0 else (0.0, magnitude)


# ---------------------------------------------------------------- one sample
@njit(f"int64(float64[:], {INPUTS})", cache=True)
def input_fault(constants, theta1, theta2, p1, p2, demand1, demand2):
    """0 if the inputs can be sampled; 1 + i for the first input i (`INPUT_NAMES`) that is not
    finite; ``VACUUM_FAULT`` + pam for a PAM pressure [Pa g] at or below vacuum."""
    for i, value in enumerate((theta1, theta2, p1, p2, demand1, demand2)):
        if not math.isfinite(value):
            return 1 + i
    vacuum = -constants[ATMOSPHERE]
    if p1 / PASCAL_PER_BAR <= vacuum:
        return VACUUM_FAULT
    if p2 / PASCAL_PER_BAR <= vacuum:
        return VACUUM_FAULT + 1
    return 0


@register_jitable
def _pam_sample(constants, store, pam, reference, measured, reference_rate):
    """Inner loop of PAM `pam` (0, 1) and its stall watch; p_ref, p [bar g]. Returns event bits."""
    size = int(constants[REGULATOR_SIZE])
    start = REGULATORS + pam * size
    inlet, exhaust = valve_duties(constants[start:start + size], reference, measured, reference_rate)
    store[DUTIES + 2 * pam] = inlet
    store[DUTIES + 2 * pam + 1] = exhaust
    store[PRESSURE_REFERENCES + pam] = reference * PASCAL_PER_BAR
    streak = STALL_STREAK + pam
    if inlet > 0.0 and reference - measured > STALL_ERROR:
        if store[streak] == 0.0:
            store[STALL_START + pam] = measured
        store[streak] += 1.0
    else:
        store[streak] = 0.0
    if store[STALL_WARNED] != 0.0 or store[streak] < constants[STALL_SAMPLES]:
        return 0
    if measured - store[STALL_START + pam] >= STALL_RISE:
        store[streak] = 0.0
        return 0
    store[STALL_WARNED] = 1.0
    store[REPORT_STALL_REFERENCE] = reference
    store[REPORT_STALL_MEASURED] = measured
    return STALL_WARNING << pam


@register_jitable
def _joint_sample(constants, store, joint, sign, reference, angle, measured, feedforward, feedforward_rate,
                  next_reference, first):
    """Outer PD loop of joint `joint` (0, 1; PAM sign s), then the inner loop of its PAM. Returns event bits."""
    tau, ts, supply = constants[FILTER_TIME], constants[SAMPLE_TIME], constants[SUPPLY]
    kfeed = constants[KFEED + joint]
    error = (reference - angle) / DEGREE
    if first:
        error_rate = 0.0
    else:  # backward difference through tau_d e' + e' = de/dt, backward Euler
        error_rate = (tau * store[ERROR_RATE + joint] + (error - store[PREVIOUS_ERROR + joint])) / (tau + ts)
    store[PREVIOUS_ERROR + joint] = error
    store[ERROR_RATE + joint] = error_rate
    correction = constants[KP + joint] * error + constants[KD + joint] * error_rate
    demand = kfeed * feedforward + sign * correction
    events = 0
    if demand > supply and store[WARNED_SUPPLY] == 0.0:
        store[WARNED_SUPPLY] = 1.0
        store[REPORT_SUPPLY_DEMAND] = demand
        events = SUPPLY_WARNING << joint
    rate = kfeed * feedforward_rate if constants[RATE_FEEDFORWARD] != 0.0 else 0.0
    events |= _pam_sample(constants, store, joint, python_min(python_max(demand, 0.0), supply), measured, rate)
    store[PRESSURE_FEEDFORWARDS + joint] = feedforward * PASCAL_PER_BAR
    store[JOINT_REFERENCES + joint] = next_reference
    return events


@register_jitable
def _advance(store):
    store[HISTORY] = python_min(store[HISTORY] + 1.0, 2.0)
    store[SAMPLE_INDEX] += 1.0


@njit(f"int64(float64[:], float64[:, :], float64[:], {INPUTS})", cache=True)
def cascade_sample(constants, table, store, theta1, theta2, p1, p2, demand1, demand2):
    """Sample k = store[SAMPLE_INDEX] in cascade mode, then k + 1: angles [rad], PAM pressures
    [Pa g], demands [rad] (the joint references when the feed-forward is online, else
    unused). Returns event bits, or ``-input_fault`` with the store untouched."""
    fault = input_fault(constants, theta1, theta2, p1, p2, demand1, demand2)
    if fault:
        return -fault
    events = 0
    if constants[ONLINE_FEEDFORWARD] != 0.0:
        feedforward1, feedforward2 = store[EXTRA_FEEDFORWARD], store[EXTRA_FEEDFORWARD + 1]
        rate1, rate2 = store[EXTRA_FEEDFORWARD_RATE], store[EXTRA_FEEDFORWARD_RATE + 1]
        reference1, reference2 = demand1, demand2
        next1, next2 = demand1, demand2
    else:
        last = table.shape[0] - 1
        k = int(store[SAMPLE_INDEX])
        if k > last:  # reference and feed-forward hold their last values
            if store[WARNED_TABLE_END] == 0.0:
                store[WARNED_TABLE_END] = 1.0
                events = TABLE_END
            k = last
            rate1 = rate2 = 0.0
        else:
            rate1, rate2 = table[k, P_FF_RATE], table[k, P_FF_RATE + 1]
        following = min(k + 1, last)
        feedforward1, feedforward2 = table[k, P_FF], table[k, P_FF + 1]
        reference1, reference2 = table[k, ANGLE], table[k, ANGLE + 1]
        next1, next2 = table[following, ANGLE], table[following, ANGLE + 1]
        if constants[FRICTION] != 0.0:
            feedforward1 = feedforward1 + store[EXTRA_FEEDFORWARD]
            feedforward2 = feedforward2 + store[EXTRA_FEEDFORWARD + 1]
            rate1 = rate1 + store[EXTRA_FEEDFORWARD_RATE]
            rate2 = rate2 + store[EXTRA_FEEDFORWARD_RATE + 1]
    first = store[HISTORY] == 0.0
    # PAM i contraction moves joint i by s_i: s_1 = -1 (lowers theta_1), s_2 = +1 (models.md D.1)
    events |= _joint_sample(constants, store, 0, -1.0, reference1, theta1, p1 / PASCAL_PER_BAR, feedforward1, rate1,
                            next1, first)
    events |= _joint_sample(constants, store, 1, 1.0, reference2, theta2, p2 / PASCAL_PER_BAR, feedforward2, rate2,
                            next2, first)
    _advance(store)
    return events


@njit(f"int64(float64[:], float64[:, :], float64[:], {INPUTS})", cache=True)
def pressure_sample(constants, table, store, theta1, theta2, p1, p2, demand1, demand2):
    """Sample k in pressure mode, then k + 1: the inner loops track the pressure demands [Pa g]
    with their backward-difference rate as the rate feed-forward (`table` unused). Returns
    event bits, or ``-input_fault`` with the store untouched."""
    fault = input_fault(constants, theta1, theta2, p1, p2, demand1, demand2)
    if fault:
        return -fault
    events = 0
    supply, ts = constants[SUPPLY], constants[SAMPLE_TIME]
    rate_feedforward = constants[RATE_FEEDFORWARD] != 0.0 and store[HISTORY] != 0.0
    for pam, demand, pressure in ((0, demand1, p1), (1, demand2, p2)):
        reference = clip_pressure(demand / PASCAL_PER_BAR, supply)
        rate = 0.0
        if rate_feedforward:
            rate = (reference - store[PREVIOUS_DEMAND + pam]) / ts
        store[PREVIOUS_DEMAND + pam] = reference
        events |= _pam_sample(constants, store, pam, reference, pressure / PASCAL_PER_BAR, rate)
        store[PRESSURE_FEEDFORWARDS + pam] = 0.0
        store[JOINT_REFERENCES + pam] = 0.0
    _advance(store)
    return events


# ---------------------------------------------------------------- the FMU's step (`fmus.common.compiled_step`)
# control vector after TIME:
STEP_START_TIME = 1      # t0 of sample 0 [s]: sample k is due at t0 + k Ts
STEP_WARNED_LONG = 2     # 1 once the FMU warned of a communication step spanning several samples
STEP_PRESSURE_MODE = 3   # 1: pressure_sample, 0: cascade_sample
STEP_TABLE_ROWS = 4      # rows of the feed-forward table
STEP_CONSTANTS_SIZE = 5  # entries of the constants
STEP_INPUT_SLOTS = 6     # Real-store slots of theta1, theta2, p1, p2, demand 1, demand 2 (-1: unused, 0)
STEP_OUTPUT_SLOTS = 12   # Real-store slots of the OUTPUT_SIZE outputs, in store order
STEP_CONTROL_SIZE = STEP_OUTPUT_SLOTS + OUTPUT_SIZE


@register_jitable
def _held_input(real, control, i):
    """Input i of the step (`STEP_INPUT_SLOTS` order) from the Real store; 0 where unused."""
    slot = int(control[STEP_INPUT_SLOTS + i])
    return real[slot] if slot >= 0 else 0.0


@cfunc(STEP_SIGNATURE, cache=True)
def fmu_step(arrays, t, h):
    """The FMU's doStep without Python, for a controller whose feed-forward is all in the
    table (no friction model, no trajectory inputs): ``arrays[2]`` the constants,
    ``arrays[3]`` the table, ``arrays[4]`` the store.

    Runs every sample due in [t, t + h) as the wrapper's clock does
    (`fmus.fmu_base.PamFmuBase.run_samples`) and publishes the outputs. Leaves to Python
    a step with a non-finite input, a sample that reports anything (a refused input, a
    warning), and the first step spanning several samples (it warns).
    """
    control = carray(arrays[1], (STEP_CONTROL_SIZE,))
    if not starts_where_the_last_ended(control[TIME], t, h):
        return LEFT
    real = arrays[0]
    constants = carray(arrays[2], (int(control[STEP_CONSTANTS_SIZE]),))
    table = carray(arrays[3], (int(control[STEP_TABLE_ROWS]), TABLE_COLUMNS))
    store = carray(arrays[4], (STORE_SIZE,))
    theta1, theta2 = _held_input(real, control, 0), _held_input(real, control, 1)
    p1, p2 = _held_input(real, control, 2), _held_input(real, control, 3)
    demand1, demand2 = _held_input(real, control, 4), _held_input(real, control, 5)
    if not (math.isfinite(theta1) and math.isfinite(theta2) and math.isfinite(p1) and math.isfinite(p2)
            and math.isfinite(demand1) and math.isfinite(demand2)):
        return LEFT
    end = t + h
    limit = end - 1e-9 * max(1.0, abs(end))
    start, sample_time = control[STEP_START_TIME], constants[SAMPLE_TIME]
    index = int(store[SAMPLE_INDEX])
    count = 0
    while start + index * sample_time < limit:
        if count == 1 and control[STEP_WARNED_LONG] == 0.0:
            return LEFT
        if control[STEP_PRESSURE_MODE] != 0.0:
            events = pressure_sample(constants, table, store, theta1, theta2, p1, p2, demand1, demand2)
        else:
            events = cascade_sample(constants, table, store, theta1, theta2, p1, p2, demand1, demand2)
        if events != 0:
            return LEFT
        index += 1
        count += 1
    for i in range(OUTPUT_SIZE):
        real[int(control[STEP_OUTPUT_SLOTS + i])] = store[OUTPUTS + i]
    control[TIME] = t + h
    return TAKEN
