"""Reference sources."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.sources import SourceError, make_source, maximum_length_sequence


def test_prbs_is_a_maximum_length_sequence():
    bits = maximum_length_sequence(2 * 511)
    period = bits[:511]
    assert np.array_equal(bits[511:], period)  # period 2^9 - 1
    assert period.sum() == 256  # an m-sequence has 2^(m-1) ones
    for shift in range(1, 511):  # and a two-valued autocorrelation
        assert np.sum((2 * period - 1) * np.roll(2 * period - 1, shift)) == -1


def test_trapezoid_is_the_seed000_ramp_in_si_units():
    src = make_source("r", {"kind": "trapezoid", "unit": "deg", "amplitude": 4.0, "rise_start": 1.0,
                            "rise_end": 5.0, "fall_start": 10.0, "fall_end": 14.0})
    values = src.evaluate(np.array([0.0, 3.0, 7.0, 12.0, 20.0]))
    assert np.allclose(values, np.radians([0.0, 2.0, 4.0, 2.0, 0.0]), rtol=0, atol=1e-15)
    assert src.signal.unit == "rad" and src.signal.display_unit == "deg"
    assert src.signal.display_factor == pytest.approx(180 / math.pi)


def test_cosine_is_seed001_eq33():
    src = make_source("q1", {"kind": "cosine", "unit": "deg", "start_value": 123.0, "amplitude": 15.0,
                             "angular_frequency": math.pi / 2})
    values = np.degrees(src.evaluate(np.array([0.0, 2.0, 4.0])))
    assert np.allclose(values, [123.0, 93.0, 123.0], atol=1e-12)


def test_sawtooth_jumps_by_twice_the_amplitude():
    src = make_source("s", {"kind": "sawtooth", "unit": "1", "amplitude": 1.0, "period": 5.0})
    v = src.evaluate(np.array([0.0, 2.5, 4.999999, 5.0]))
    assert np.allclose(v, [-1.0, 0.0, 1.0, -1.0], atol=1e-5)


def test_bad_source_settings_are_named():
    with pytest.raises(SourceError, match="source x: missing setting 'amplitude'"):
        make_source("x", {"kind": "sine", "frequency_hz": 1.0})
    with pytest.raises(SourceError, match="unknown kind 'wobble'"):
        make_source("x", {"kind": "wobble"})
    with pytest.raises(SourceError, match="setting value = 'five' is not a valid float"):
        make_source("x", {"kind": "constant", "value": "five"})
    with pytest.raises(SourceError, match="CSV file not found"):
        make_source("x", {"kind": "csv", "file": "/nonexistent.csv", "column": "u"})


def test_csv_source_interpolates(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("time,u\n0,0\n1,2\n2,2\n")
    lin = make_source("c", {"kind": "csv", "unit": "V", "file": str(path), "column": "u"})
    hold = make_source("c", {"kind": "csv", "unit": "V", "file": str(path), "column": "u", "interpolation": "hold"})
    assert np.allclose(lin.evaluate(np.array([0.5, 1.5])), [1.0, 2.0])
    assert np.allclose(hold.evaluate(np.array([0.5, 1.5])), [0.0, 2.0])
