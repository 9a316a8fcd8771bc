"""PdFfPwmController FMU through fmpy: contract, co-simulation = core, state, errors, scenarios."""
import math

import numpy as np
import pytest
from fmpy import read_model_description

from fmus.pd_ff_pwm.cascade import PdFfPwmController
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.runner import run_system
from orchestrator.cosim.slave import SlaveError
from orchestrator.cosim.system import load_scenario

pytestmark = pytest.mark.numerics

MEASUREMENTS = ["joint1_angle", "joint2_angle", "pam1_pressure", "pam2_pressure"]
OUTPUTS = ["pam1_inlet_duty", "pam1_exhaust_duty", "pam2_inlet_duty", "pam2_exhaust_duty",
           "pam1_pressure_reference", "pam2_pressure_reference", "pam1_pressure_feedforward",
           "pam2_pressure_feedforward", "joint1_reference", "joint2_reference"]
DUTIES = OUTPUTS[:4]


@pytest.fixture()
def controller_fmu(fmu_dir):
    return fmu_dir / "PdFfPwmController.fmu"


def start(path, step_size=0.005, parameters=None, inputs=MEASUREMENTS):
    slave = FmuSlave("controller", path, step_size, list(inputs), OUTPUTS)
    slave.setup(0.0, parameters or {})
    return slave


def measurement(k):
    """Plausible measured angles [rad] and gauge pressures [Pa] around the seed-001 trajectory."""
    return [2.0 + 0.2 * math.sin(0.03 * k), -0.2 + 0.3 * math.sin(0.021 * k),
            3e5 + 1.5e5 * math.sin(0.05 * k), 2.5e5 + 1e5 * math.cos(0.04 * k)]


def run_steps(slave, first, count, step_size=0.005, inputs=measurement):
    rows = []
    for k in range(first, first + count):
        slave.set_inputs(inputs(k))
        slave.do_step(k * step_size, step_size)
        rows.append(np.array(slave.get_outputs(), dtype=float))
    return np.array(rows)


def core_outputs(core):
    return core.outputs.values.tolist()  # duties, pressure references, feed-forwards, joint references


def test_model_description_declares_the_signals_in_si(controller_fmu):
    variables = {v.name: v for v in read_model_description(str(controller_fmu)).modelVariables}
    for name, unit, display in (("joint1_angle", "rad", "deg"), ("pam2_pressure", "Pa", "bar")):
        assert (variables[name].causality, variables[name].unit, variables[name].displayUnit) == ("input", unit, display)
    for name in DUTIES:
        assert (variables[name].causality, variables[name].unit) == ("output", "1")
    for name, unit in (("pam1_pressure_reference", "Pa"), ("pam2_pressure_feedforward", "Pa"),
                       ("joint2_reference", "rad")):
        assert (variables[name].causality, variables[name].unit) == ("output", unit)
    assert (variables["parameter_set"].type, variables["parameter_set"].start) == ("String", "tuned")
    assert (variables["mode"].type, variables["mode"].start) == ("String", "cascade")
    # the gains keep the paper's units, declared as FMI units with their factor to SI
    md = read_model_description(str(controller_fmu))
    units = {u.name: u for u in md.unitDefinitions}
    assert (variables["joint1_kp"].unit, variables["joint2_kd"].unit) == ("bar/deg", "bar.s/deg")
    kp_unit, kd_unit = units["bar/deg"].baseUnit, units["bar.s/deg"].baseUnit
    assert (kp_unit.kg, kp_unit.m, kp_unit.s, kp_unit.rad) == (1, -1, -2, -1)  # Pa/rad
    assert (kd_unit.kg, kd_unit.m, kd_unit.s, kd_unit.rad) == (1, -1, -1, -1)  # Pa s/rad
    assert kp_unit.factor == pytest.approx(1e5 / math.radians(1.0), rel=1e-15) == kd_unit.factor
    assert variables["pam1_k_inner"].unit == "1/s" and variables["sample_time"].start == "0.005"
    assert variables["model_link2_inertia"].unit == "kg.m2"


def test_fmu_cosimulation_equals_the_pure_core(controller_fmu):
    slave = start(controller_fmu)
    rows = run_steps(slave, 0, 300)
    slave.terminate()
    core = PdFfPwmController()
    expected = []
    for k in range(300):
        y = measurement(k)
        core.step(y[:2], y[2:])
        expected.append(core_outputs(core))
    assert np.array_equal(rows, np.array(expected))


def test_fmu_samples_at_its_own_sample_time(controller_fmu):
    hold = lambda k: measurement(k // 2)  # noqa: E731  inputs held over two controller samples
    reference = start(controller_fmu)
    at_sample_time = run_steps(reference, 0, 100, inputs=hold)
    reference.terminate()
    slave = start(controller_fmu, step_size=0.01)
    coarse = run_steps(slave, 0, 50, step_size=0.01)
    messages = slave.messages
    slave.terminate()
    assert np.array_equal(coarse, at_sample_time[1::2])
    assert any(status == "warning" and "spans 2 samples" in text for status, text in messages)


def test_fmu_state_replay_is_bit_identical(controller_fmu):
    slave = start(controller_fmu, parameters={"parameter_set": "paper"})
    run_steps(slave, 0, 100)
    state = slave.get_state()
    serialized = slave._fmu.serializeFMUstate(state)
    first = run_steps(slave, 100, 100)
    slave.set_state(state)
    second = run_steps(slave, 100, 100)
    slave.set_state(slave._fmu.deSerializeFMUstate(serialized))
    third = run_steps(slave, 100, 100)
    slave.terminate()
    assert np.array_equal(first, second) and np.array_equal(first, third)


@pytest.mark.parametrize("bad_input, value", [("joint2_angle", math.nan), ("pam1_pressure", math.inf)])
def test_fmu_refuses_a_bad_measurement_closes_the_valves_and_keeps_its_state(controller_fmu, bad_input, value):
    clean = start(controller_fmu)
    expected = run_steps(clean, 0, 60)
    clean.terminate()
    slave = start(controller_fmu)
    before = run_steps(slave, 0, 30)
    assert before[-1, :4].any()  # some valve is open before the fault
    values = measurement(30)
    values[MEASUREMENTS.index(bad_input)] = value
    slave.set_inputs(values)
    with pytest.raises(SlaveError, match=bad_input):
        slave.do_step(30 * 0.005, 0.005)
    refused = np.array(slave.get_outputs())
    assert np.array_equal(refused[:4], np.zeros(4))  # all valves commanded closed
    after = run_steps(slave, 30, 30)  # the host may go on: the state is the one before the fault
    slave.terminate()
    assert np.array_equal(np.vstack([before, after]), expected)


@pytest.mark.parametrize("parameters, name", [
    ({"joint1_kp": -0.1}, "joint1_kp"),
    ({"mode": "position"}, "mode"),
    ({"parameter_set": "fast"}, "parameter_set"),
    ({"inlet_alpha_2": 0.1}, "inlet_alpha"),
    ({"model_link1_mass": -1.0}, "link1_mass"),
    ({"trajectory": "csv", "trajectory_file": "/nonexistent/trajectory.csv"}, "trajectory_file"),
])
def test_fmu_refuses_invalid_parameters_naming_them(controller_fmu, parameters, name):
    slave = FmuSlave("controller", controller_fmu, 0.005, MEASUREMENTS, DUTIES)
    try:
        with pytest.raises(SlaveError, match=name):
            slave.setup(0.0, parameters)
    finally:
        slave.terminate()


def test_fmu_refuses_an_unreachable_trajectory_naming_the_time_and_joint(controller_fmu):
    slave = FmuSlave("controller", controller_fmu, 0.005, MEASUREMENTS, DUTIES)
    try:
        # a 4.5 bar g supply cannot give PAM 1 the 5.13 bar g it needs at theta1 = 93 deg
        with pytest.raises(SlaveError, match=r"unreachable at t = \d\.\d+ s, joint 1 .*above the supply"):
            slave.setup(0.0, {"supply_pressure": 4.5e5})
    finally:
        slave.terminate()


def test_parameter_set_fills_in_only_the_gains_not_set_explicitly(controller_fmu):
    slave = FmuSlave("controller", controller_fmu, 0.005, MEASUREMENTS, DUTIES)
    slave.setup(0.0, {"parameter_set": "paper", "joint2_kfeed": 1.0})
    names = ("joint1_kp", "joint2_kp", "joint1_kfeed", "joint2_kfeed", "pam1_k_inner", "derivative_filter_time")
    references = [slave.variables[n].valueReference for n in names]
    in_use = dict(zip(names, slave._fmu.getReal(references)))
    slave.terminate()
    assert in_use == {"joint1_kp": 0.85, "joint2_kp": 0.4, "joint1_kfeed": 3.5, "joint2_kfeed": 1.0,
                      "pam1_k_inner": 6.0, "derivative_filter_time": 0.0}


# ---------------------------------------------------------------- scenarios on the spring-gear plant

@pytest.fixture(scope="module")
def flagship(fmu_dir, tmp_path_factory):
    result = run_system(load_scenario("pdff-spring-gear"), tmp_path_factory.mktemp("pdff"), fmu_dir, plot=False)
    assert result.completed, result.summary["status"]
    return result


def test_flagship_tracks_the_seed001_trajectories(flagship):
    # issue bound: joint 1 no worse than seed 001's 1.08 deg; joint 2 <= 1.5 deg (models.md F D4)
    tracking = flagship.summary["tracking"]
    assert tracking["joint1"]["window_s"][0] == 2.0
    assert tracking["joint1"]["rmse_deg"] <= 1.08
    assert tracking["joint2"]["rmse_deg"] <= 1.5


def test_flagship_valve_commands_obey_the_valve_rules(flagship):
    signals = flagship.signals
    minimum = 0.002 / 0.02
    for pam in ("pam1", "pam2"):
        inlet, exhaust = signals[f"controller.{pam}_inlet_duty"], signals[f"controller.{pam}_exhaust_duty"]
        assert not np.any((inlet > 0) & (exhaust > 0))
        for duty in (inlet, exhaust):
            assert np.all((duty == 0) | ((duty >= minimum) & (duty <= 1.0)))
            assert np.count_nonzero(duty) > 0
        reference = signals[f"controller.{pam}_pressure_reference"]
        assert reference.min() >= 0.0 and reference.max() <= 6e5


def test_flagship_starts_on_the_trajectory_at_the_feedforward_pressures(flagship):
    # the plant's initial state in the scenario file is the controller's P_ff(0) and theta_d(0)
    signals = flagship.signals
    for j in (1, 2):
        assert signals[f"plant.pam{j}_pressure"][0] == pytest.approx(
            signals[f"controller.pam{j}_pressure_feedforward"][0], abs=1e-6)
        assert signals[f"plant.joint{j}_angle"][0] == pytest.approx(signals[f"controller.joint{j}_reference"][0],
                                                                     abs=1e-12)


def test_loop_started_at_home_with_empty_muscles_converges_without_a_limit_cycle(fmu_dir, tmp_path):
    # models.md D.3 case K: 8 deg and 46 deg initial errors, 0 bar g; the retuned set settles
    result = run_system(load_scenario("pdff-spring-gear-home"), tmp_path, fmu_dir, plot=False)
    assert result.completed
    t = result.time
    late = t >= 4.0  # the second period of the reference
    for j, bound in ((1, 1.5), (2, 2.0)):  # models.md F D4; a limit cycle gives 7-10 deg
        error = np.degrees(result.signals[f"controller.joint{j}_reference"] - result.signals[f"plant.joint{j}_angle"])
        assert abs(error[0]) > 7.5
        assert np.sqrt(np.mean(error[late] ** 2)) <= bound


def test_inner_loop_tracks_the_seed001_slow_sine_within_the_paper_threshold(fmu_dir, tmp_path):
    # models.md F D3: 4 bar p-p at pi/2 rad/s, seed 001's 0.25 bar RMSE threshold
    result = run_system(load_scenario("pdff-pressure-sine"), tmp_path, fmu_dir, plot=False)
    assert result.completed
    pressures = result.summary["pressure_tracking"]
    assert pressures["pam1"]["rmse_bar"] <= 0.25 and pressures["pam2"]["rmse_bar"] <= 0.25


def test_paper_gains_do_not_transfer_to_the_table_c1_plant(fmu_dir, tmp_path):
    # models.md D.3 case A: kfeed 3.5/5 drive p_ref into the supply clip; a 8-19 deg limit cycle
    result = run_system(load_scenario("pdff-spring-gear-paper-gains"), tmp_path, fmu_dir, plot=False)
    assert result.completed
    tracking = result.summary["tracking"]
    assert tracking["joint1"]["rmse_deg"] > 5.0 and tracking["joint2"]["rmse_deg"] > 10.0
    assert np.mean(result.signals["controller.pam1_pressure_reference"] == 6e5) > 0.2


def test_prototype_sensors_cost_the_cascade_little(fmu_dir, tmp_path):
    """pdff-spring-gear-sensors against pdff-spring-gear: models.md D.3 case F (sensors) against
    G (none) differ by 0.002 / 0.007 deg over 2-8 s (0.002 / 0.018 over 0-8 s); the noise
    (0.03 deg) and the 12-bit steps (0.088 deg) are small against the tracking error."""
    clean = run_system(load_scenario("pdff-spring-gear"), tmp_path / "clean", fmu_dir, plot=False).summary
    sensed = run_system(load_scenario("pdff-spring-gear-sensors"), tmp_path / "sensed", fmu_dir,
                        plot=False).summary
    for joint in ("joint1", "joint2"):
        difference = sensed["tracking"][joint]["rmse_deg"] - clean["tracking"][joint]["rmse_deg"]
        assert abs(difference) <= 0.05, (joint, difference)
    assert sensed["tracking"] != clean["tracking"]  # the sensors were in the loop
