"""Reference waveforms and the SignalSource FMU."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.signal_source.waveforms import Waveform, maximum_length_sequence
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.slave import SlaveError


def values(w, times):
    return np.array([w.value(t) for t in times])


def test_prbs_is_a_maximum_length_sequence():
    bits = np.array(maximum_length_sequence(2 * 511))
    period = bits[:511]
    assert np.array_equal(bits[511:], period)  # period 2^9 - 1
    assert period.sum() == 256  # an m-sequence has 2^(m-1) ones
    signed = 2 * period - 1
    for shift in range(1, 511):  # and a two-valued autocorrelation
        assert np.sum(signed * np.roll(signed, shift)) == -1


def test_trapezoid_is_the_seed000_ramp_in_si_units():
    w = Waveform("trapezoid", "deg", amplitude=4.0, rise_start=1.0, rise_end=5.0, fall_start=10.0, fall_end=14.0)
    assert np.allclose(values(w, [0.0, 3.0, 7.0, 12.0, 20.0]), np.radians([0.0, 2.0, 4.0, 2.0, 0.0]),
                       rtol=0, atol=1e-15)
    assert w.si_unit == "rad"


def test_cosine_is_seed001_eq33():
    w = Waveform("cosine", "deg", start_value=123.0, amplitude=15.0, angular_frequency=math.pi / 2)
    assert np.allclose(np.degrees(values(w, [0.0, 2.0, 4.0])), [123.0, 93.0, 123.0], atol=1e-12)


def test_sawtooth_jumps_by_twice_the_amplitude():
    w = Waveform("sawtooth", "1", amplitude=1.0, period=5.0)
    assert np.allclose(values(w, [0.0, 2.5, 4.999999, 5.0]), [-1.0, 0.0, 1.0, -1.0], atol=1e-5)


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="missing setting 'amplitude'"):
        Waveform("sine", "1", frequency_hz=1.0)
    with pytest.raises(ValueError, match="unknown kind 'wobble'"):
        Waveform("wobble")
    with pytest.raises(ValueError, match="setting value = 'five' is not valid"):
        Waveform("constant", "1", value="five")
    with pytest.raises(ValueError, match="unknown setting.s. connections"):
        Waveform("constant", "1", value=1.0, connections=[])
    with pytest.raises(ValueError, match="CSV file not found"):
        Waveform("csv", "V", file="/nonexistent.csv", column="u")


def test_csv_waveform_interpolates(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("time,u\n0,0\n1,2\n2,2\n")
    lin = Waveform("csv", "V", file=str(path), column="u")
    hold = Waveform("csv", "V", file=str(path), column="u", interpolation="hold")
    assert np.allclose(values(lin, [0.5, 1.5]), [1.0, 2.0])
    assert np.allclose(values(hold, [0.5, 1.5]), [0.0, 2.0])


def test_signal_source_fmu_outputs_the_waveform_at_the_end_of_each_step(fmu_dir):
    slave = FmuSlave("ref", fmu_dir / "SignalSource.fmu", 0.01, [], ["angle", "voltage"])
    slave.setup(0.0, {"kind": "sine", "unit": "deg", "amplitude": 4.0, "frequency_hz": 0.1})
    try:
        out = [list(slave.get_outputs())]
        for k in range(100):
            slave.do_step(k * 0.01, 0.01)
            out.append(list(slave.get_outputs()))
    finally:
        slave.terminate()
    w = Waveform("sine", "deg", amplitude=4.0, frequency_hz=0.1)
    expected = values(w, 0.01 * np.arange(101))
    assert np.max(np.abs(np.array(out)[:, 0] - expected)) <= 1e-15  # t + h vs (k + 1) h rounding only
    assert np.all(np.array(out)[:, 1] == 0.0)  # only the output of the settings' unit carries it


def test_signal_source_fmu_refuses_a_bad_kind_naming_it(fmu_dir):
    slave = FmuSlave("ref", fmu_dir / "SignalSource.fmu", 0.01, [], ["ratio"])
    with pytest.raises(SlaveError, match="kind: unknown kind 'wobble'"):
        slave.setup(0.0, {"kind": "wobble"})
    slave.terminate()
