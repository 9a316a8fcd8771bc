"""StrPpController FMU through fmpy: contract, sampling, state, errors, scenarios."""
import math

import numpy as np
import pytest
from fmpy import read_model_description

from fmus.pam_plant.link_model import LinkModel, LinkModelParameters
from fmus.str_pp_controller.closed_loop import simulate_closed_loop
from fmus.str_pp_controller.str_pp import TABLE1_THETA, StrPpController
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.runner import run_system
from orchestrator.cosim.slave import SlaveError
from orchestrator.cosim.system import load_scenario, parse_system

pytestmark = pytest.mark.numerics

DIAGNOSTICS = ("a1_estimate", "a2_estimate", "b1_estimate", "b2_estimate", "q0", "q2", "beta", "gamma",
               "prediction_error", "design_held", "prefilter_active")
LINK2_PARAMETERS = dict(zip(("a1_initial", "a2_initial", "b1_initial", "b2_initial"), TABLE1_THETA["link2"]))


@pytest.fixture()
def controller_fmu(fmu_dir):
    return fmu_dir / "StrPpController.fmu"


def start(path, step_size, parameters=None, outputs=("valve_voltage",) + DIAGNOSTICS):
    slave = FmuSlave("controller", path, step_size, ["reference_angle", "measured_angle"], list(outputs))
    slave.setup(0.0, parameters or {})
    return slave


def run_steps(slave, t0, n_steps, step_size, inputs):
    """Step with the given (reference, measured) [rad] per step; return the outputs after each step."""
    rows = []
    for k in range(n_steps):
        slave.set_inputs(inputs(k))
        slave.do_step(t0 + k * step_size, step_size)
        rows.append(np.array(slave.get_outputs(), dtype=float))
    return np.array(rows)


def excitation(k):
    return math.radians(4.0 * math.sin(0.05 * k)), math.radians(3.0 * math.sin(0.045 * k + 0.3))


def test_model_description_declares_the_signals_in_si(controller_fmu):
    variables = {v.name: v for v in read_model_description(str(controller_fmu)).modelVariables}
    for name in ("reference_angle", "measured_angle"):
        assert (variables[name].causality, variables[name].unit, variables[name].displayUnit) == ("input", "rad", "deg")
    assert (variables["valve_voltage"].causality, variables["valve_voltage"].unit) == ("output", "V")
    assert variables["prediction_error"].unit == "rad"
    assert all(variables[name].causality == "output" for name in DIAGNOSTICS)
    assert variables["sample_time"].unit == "s" and variables["sample_time"].start == "0.01"
    assert variables["forgetting_factor"].start == "0.99"
    assert (variables["rls_form"].type, variables["prefilter"].type) == ("String", "Boolean")
    for flag in ("design_held", "prefilter_active"):  # flags are Booleans, not 0/1 Reals
        assert (variables[flag].type, variables[flag].causality, variables[flag].variability) == \
            ("Boolean", "output", "discrete")


def test_fmu_cosimulation_equals_the_pure_core_loop(fmu_dir, tmp_path):
    # one closed loop of the strpp-link2 scenario, against the same loop of the two cores
    system = parse_system({
        "stop_time": 20.0,
        "order": ["controller", "plant"],
        "connections": [["ramp", "controller.reference_angle"], ["plant.joint_angle", "controller.measured_angle"],
                        ["controller.valve_voltage", "plant.valve_voltage"]],
        "components": {
            "controller": {"fmu": "StrPpController", "step": 0.01, "parameters": LINK2_PARAMETERS},
            "plant": {"fmu": "PamLinkModel", "step": 0.01, "parameters": {
                "link": 2, "voltage_min": 4.5, "voltage_max": 5.5, "noise_enabled": True, "noise_power": 0.1,
                "noise_seed": 1}},
        },
        "sources": {"ramp": {"kind": "trapezoid", "unit": "deg", "amplitude": 4.0, "rise_start": 1.0,
                             "rise_end": 5.0, "fall_start": 10.0, "fall_end": 14.0}},
    }, "strpp-core-check")
    result = run_system(system, tmp_path, fmu_dir, plot=False)
    assert result.completed
    core = StrPpController(initial_theta=TABLE1_THETA["link2"])
    plant = LinkModel(LinkModelParameters(link=2, voltage_min=4.5, voltage_max=5.5, noise_enabled=True,
                                          noise_power=0.1, noise_sample_time=0.01, noise_seed=1))
    reference = np.degrees(result.signals["ramp.angle"][:-1])
    pure = simulate_closed_loop(core, plant, reference)
    # row k of the co-simulation is time k Ts: angle y(k); the voltage recorded there is U(k-1)
    assert np.max(np.abs(np.degrees(result.signals["plant.joint_angle"][:-1]) - pure.measured)) <= 1e-9
    assert np.max(np.abs(result.signals["controller.valve_voltage"][1:] - pure.voltage)) <= 1e-9


@pytest.mark.parametrize("step_size", [0.0025, 0.02])
def test_fmu_samples_at_its_own_sample_time(controller_fmu, step_size):
    constant = lambda k: (math.radians(2.0), math.radians(0.5))  # noqa: E731
    reference_slave = start(controller_fmu, 0.01)
    at_sample_time = run_steps(reference_slave, 0.0, 20, 0.01, constant)  # outputs at 0.01, 0.02, ... 0.2 s
    reference_slave.terminate()
    slave = start(controller_fmu, step_size)
    n_steps = int(round(0.2 / step_size))
    outputs = run_steps(slave, 0.0, n_steps, step_size, constant)
    messages = slave.messages
    slave.terminate()
    per_sample = int(round(0.01 / step_size)) if step_size < 0.01 else None
    if per_sample:
        # held between samples, and equal to the Ts-stepped FMU after each sample
        samples = outputs[per_sample - 1::per_sample]
        assert np.array_equal(samples, at_sample_time)
        for k in range(n_steps):
            if k % per_sample:
                assert np.array_equal(outputs[k], outputs[k - 1])
    else:
        ratio = int(round(step_size / 0.01))
        assert np.array_equal(outputs, at_sample_time[ratio - 1::ratio])
        assert any(status == "warning" and "spans 2 samples" in text for status, text in messages)


def test_fmu_state_replay_is_bit_identical(controller_fmu):
    slave = start(controller_fmu, 0.01, dict(LINK2_PARAMETERS, prefilter=True, rls_form="ud"))
    run_steps(slave, 0.0, 100, 0.01, excitation)
    state = slave.get_state()
    serialized = slave._fmu.serializeFMUstate(state)
    first = run_steps(slave, 1.0, 100, 0.01, lambda k: excitation(k + 100))
    slave.set_state(state)
    second = run_steps(slave, 1.0, 100, 0.01, lambda k: excitation(k + 100))
    slave.set_state(slave._fmu.deSerializeFMUstate(serialized))
    third = run_steps(slave, 1.0, 100, 0.01, lambda k: excitation(k + 100))
    slave.terminate()
    assert np.array_equal(first, second) and np.array_equal(first, third)
    # the replayed window switches the Boolean prefilter_active both ways, so the state carries a changing flag
    assert set(first[:, DIAGNOSTICS.index("prefilter_active") + 1]) == {0.0, 1.0}


def test_two_fmu_instances_are_independent(controller_fmu):
    alone = start(controller_fmu, 0.01)
    expected = run_steps(alone, 0.0, 100, 0.01, excitation)
    alone.terminate()
    first, second = start(controller_fmu, 0.01), start(controller_fmu, 0.01, LINK2_PARAMETERS)
    rows = []
    for k in range(100):
        for slave in (second, first):
            slave.set_inputs(excitation(k) if slave is first else excitation(k + 7))
            slave.do_step(k * 0.01, 0.01)
        rows.append(np.array(first.get_outputs(), dtype=float))
    first.terminate()
    second.terminate()
    assert np.array_equal(np.array(rows), expected)


@pytest.mark.parametrize("bad_input", ["reference_angle", "measured_angle"])
def test_fmu_refuses_nan_input_and_keeps_its_state(controller_fmu, bad_input):
    clean = start(controller_fmu, 0.01)
    expected = run_steps(clean, 0.0, 60, 0.01, excitation)
    clean.terminate()
    slave = start(controller_fmu, 0.01)
    before = run_steps(slave, 0.0, 30, 0.01, excitation)
    values = list(excitation(30))
    values[0 if bad_input == "reference_angle" else 1] = math.nan
    slave.set_inputs(values)
    with pytest.raises(SlaveError, match=bad_input):
        slave.do_step(0.30, 0.01)
    assert np.array_equal(np.array(slave.get_outputs()), before[-1])
    after = run_steps(slave, 0.30, 30, 0.01, lambda k: excitation(k + 30))
    slave.terminate()
    assert np.array_equal(np.vstack([before, after]), expected)


@pytest.mark.parametrize(
    "parameters, name",
    [
        (dict(forgetting_factor=1.5), "forgetting_factor"),
        (dict(sample_time=0.0), "sample_time"),
        (dict(voltage_min=5.2), "voltage_min"),
        (dict(rls_form="qr"), "rls_form"),
        (dict(rls_dead_zone=-1e-4), "rls_dead_zone"),
        (dict(b2_initial=-1.5), "b1_initial"),  # b1 + b2 = 0: no design from the start model
    ],
)
def test_fmu_refuses_invalid_parameters_naming_them(controller_fmu, parameters, name):
    slave = FmuSlave("controller", controller_fmu, 0.01, ["reference_angle", "measured_angle"], ["valve_voltage"])
    try:
        with pytest.raises(SlaveError, match=name):
            slave.setup(0.0, parameters)
    finally:
        slave.terminate()


def test_fmu_logs_a_warning_for_poles_outside_the_unit_circle(controller_fmu):
    slave = start(controller_fmu, 0.01, dict(alpha=1.0, omega=1.0))
    messages = slave.messages
    slave.terminate()
    assert any(status == "warning" and "1.414" in text for status, text in messages)


def test_scenarios_reproduce_models_md_a9(fmu_dir, tmp_path):
    tracking = {}
    for name in ("strpp-link1", "strpp-link2"):
        result = run_system(load_scenario(name), tmp_path / name, fmu_dir, plot=False)
        assert result.completed
        tracking[name] = result.summary["tracking"]
    # models.md A.9: link 1 ramp 0.72 deg, 0.15 with the prefilter; link 2 ramp 0.19 deg
    assert tracking["strpp-link1"]["link1"]["rmse_deg"] > 0.5
    assert tracking["strpp-link1"]["link1"]["overshoot_pct"] > 20.0  # the uncancelled zero 0.9915
    assert tracking["strpp-link1"]["link1_prefilter"]["rmse_deg"] <= 0.25
    assert tracking["strpp-link1"]["link1_sine_prefilter"]["rmse_deg"] <= 0.25
    assert tracking["strpp-link2"]["link2"]["rmse_deg"] <= 0.25
    assert tracking["strpp-link2"]["link2"]["overshoot_pct"] <= 2.0  # first rise and hold
