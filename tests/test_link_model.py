"""The seed-000 link model: Table 1 from Fig. 9, and the FMU against its core."""
from __future__ import annotations

import math

import control
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmus.pam_plant.link_model import LinkModel, LinkModelParameters, link_transfer_function
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.slave import SlaveError
from fmus.signal_source.waveforms import maximum_length_sequence

pytestmark = pytest.mark.numerics

# seed 000 Table 1: a1, a2, b1, b2 per link
TABLE1 = {1: (-1.9374, 0.9386, 1.5, -1.4873), 2: (-1.9023, 0.90625, -0.97435, 1.0156)}


@pytest.mark.parametrize("link", [1, 2])
def test_table1_is_zoh_of_fig9(link):
    discrete = control.sample_system(link_transfer_function(link), 0.01, "zoh")
    num = np.ravel(discrete.num[0][0])
    den = np.ravel(discrete.den[0][0])
    num, den = num / den[0], den / den[0]
    a1, a2 = den[1], den[2]
    b1, b2 = num[-2], num[-1]
    ta1, ta2, tb1, tb2 = TABLE1[link]
    assert max(abs(a1 - ta1), abs(a2 - ta2)) <= 2e-5
    assert max(abs(b1 - tb1), abs(b2 - tb2)) <= 3e-4


def prbs_voltages(n, seed=1):
    bits = np.array(maximum_length_sequence(n // 10 + 1, seed=seed))
    return np.repeat(np.where(bits == 1, 5.5, 4.5), 10)[:n]


def open_link_fmu(fmu_dir, name, **parameters):
    slave = FmuSlave(name, fmu_dir / "PamLinkModel.fmu", 0.01)
    slave.setup(0.0, parameters)
    return slave


def drive(slave, voltages, t0=0.0, dt=0.01):
    out = []
    for k, v in enumerate(voltages):
        slave.set_inputs([v])
        slave.do_step(t0 + k * dt, dt)
        out.append(slave.get_outputs()[0])
    return np.array(out)


def test_link_fmu_equals_core_without_fmi(fmu_dir):
    voltages = prbs_voltages(600)
    slave = open_link_fmu(fmu_dir, "plant", link=2, noise_enabled=True, noise_seed=7)
    try:
        through_fmi = drive(slave, voltages)
    finally:
        slave.terminate()
    core = LinkModel(LinkModelParameters(link=2, noise_enabled=True, noise_seed=7))
    direct = np.array([math.radians(core.step(0.01, v)) for v in voltages])
    assert np.max(np.abs(through_fmi - direct)) <= 1e-12
    assert np.max(np.abs(direct)) > math.radians(1.0)  # the input really moved the link


def test_step_length_does_not_change_the_exact_solution():
    """ZOH integration is exact: two 5 ms steps equal one 10 ms step for a held input."""
    fine = LinkModel(LinkModelParameters(link=1, noise_enabled=True, noise_seed=3))
    coarse = LinkModel(LinkModelParameters(link=1, noise_enabled=True, noise_seed=3))
    for v in prbs_voltages(200):
        fine.step(0.005, v)
        fine.step(0.005, v)
        coarse.step(0.01, v)
        assert abs(fine.angle_deg - coarse.angle_deg) <= 1e-11


def test_two_instances_of_one_fmu_stay_independent(fmu_dir):
    voltages = prbs_voltages(300)
    a = open_link_fmu(fmu_dir, "link_a", link=1)
    b = open_link_fmu(fmu_dir, "link_b", link=2, noise_enabled=True, noise_seed=5)
    try:
        ya, yb = [], []
        for k, v in enumerate(voltages):  # interleaved calls
            a.set_inputs([v]); b.set_inputs([10.0 - v])
            a.do_step(k * 0.01, 0.01); b.do_step(k * 0.01, 0.01)
            ya.append(a.get_outputs()[0]); yb.append(b.get_outputs()[0])
    finally:
        a.terminate(); b.terminate()
    core_a = LinkModel(LinkModelParameters(link=1))
    core_b = LinkModel(LinkModelParameters(link=2, noise_enabled=True, noise_seed=5))
    assert np.max(np.abs(np.array(ya) - [math.radians(core_a.step(0.01, v)) for v in voltages])) <= 1e-12
    assert np.max(np.abs(np.array(yb) - [math.radians(core_b.step(0.01, 10.0 - v)) for v in voltages])) <= 1e-12


def _raw_slave(path, name):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier="PamLinkModel",
                    instanceName=name)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setBoolean([vr["noise_enabled"]], [True])
    fmu.setInteger([vr["noise_seed"]], [11])
    fmu.exitInitializationMode()
    return fmu, vr


def test_state_replay_is_bit_identical(fmu_dir):
    fmu, vr = _raw_slave(fmu_dir / "PamLinkModel.fmu", "replay")
    voltages = prbs_voltages(400)

    def run(start_k, n):
        out = []
        for k in range(start_k, start_k + n):
            fmu.setReal([vr["valve_voltage"]], [voltages[k]])
            fmu.doStep(k * 0.01, 0.01)
            out.append(fmu.getReal([vr["joint_angle"]])[0])
        return out

    run(0, 150)
    state = fmu.getFMUstate()
    serialized = fmu.serializeFMUstate(state)
    first = run(150, 200)
    fmu.setFMUstate(state)
    second = run(150, 200)
    fmu.setFMUstate(fmu.deSerializeFMUstate(serialized))
    third = run(150, 200)
    fmu.terminate(); fmu.freeInstance()
    assert first == second == third  # bit-identical, noise generator included
    assert len(set(first)) > 100


def test_invalid_parameter_is_refused_at_initialisation_naming_it(fmu_dir):
    slave = FmuSlave("plant", fmu_dir / "PamLinkModel.fmu", 0.01)
    with pytest.raises(SlaveError, match="link must be 1 or 2"):
        slave.setup(0.0, {"link": 3})
    slave.terminate()


def test_nan_voltage_is_refused_without_touching_the_state(fmu_dir):
    slave = open_link_fmu(fmu_dir, "plant", link=1)
    try:
        drive(slave, [5.5] * 10)
        before = slave.get_outputs()[0]
        slave.set_inputs([float("nan")])
        with pytest.raises(SlaveError, match="valve_voltage is not finite"):
            slave.do_step(0.1, 0.01)
        assert slave.get_outputs()[0] == before
        assert math.isfinite(before)
    finally:
        slave.terminate()


def test_step_that_does_not_start_at_the_fmu_time_is_refused(fmu_dir):
    slave = open_link_fmu(fmu_dir, "plant")
    try:
        slave.set_inputs([5.0])
        slave.do_step(0.0, 0.01)
        with pytest.raises(SlaveError, match="step starts at t = 0.5 s but the FMU is at t = 0.01 s"):
            slave.do_step(0.5, 0.01)
    finally:
        slave.terminate()
