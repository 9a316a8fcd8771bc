"""Tracking metrics (orchestrator/metrics.py)."""
import numpy as np
import pytest

from orchestrator.metrics import max_abs_error, overshoot_pct, rmse


def test_rmse_and_max_error_of_a_known_error_sequence():
    reference = np.array([0.0, 1.0, 2.0, 3.0])
    measured = reference + np.array([1.0, -1.0, 3.0, -3.0])
    assert rmse(reference, measured) == pytest.approx(np.sqrt(5.0), rel=1e-15)
    assert max_abs_error(reference, measured) == 3.0


def test_overshoot_of_a_second_order_step_response_matches_the_closed_form():
    zeta, omega_n = 0.3, 2.0
    t = np.linspace(0.0, 20.0, 200001)
    omega_d = omega_n * np.sqrt(1 - zeta**2)
    phase = np.arccos(zeta)
    response = 1 - np.exp(-zeta * omega_n * t) * np.sin(omega_d * t + phase) / np.sqrt(1 - zeta**2)
    reference = np.where(t > 0.0, 1.0, 0.0)
    expected = 100.0 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))
    assert overshoot_pct(reference, response) == pytest.approx(expected, rel=1e-6)


def test_overshoot_follows_the_direction_of_the_excursion():
    reference = np.array([1.0, -3.0, -3.0, -3.0])  # excursion -4 from r0 = 1
    measured = np.array([1.0, -2.0, -3.4, -2.9])
    assert overshoot_pct(reference, measured) == pytest.approx(10.0, rel=1e-12)
    assert overshoot_pct(reference, np.array([1.0, -1.0, -2.5, -2.9])) == 0.0


def test_degenerate_windows_follow_the_summary_contract():
    # the run summary must not fail on an empty metrics window or a constant reference
    assert np.isnan(rmse(np.zeros(0), np.zeros(0)))
    assert np.isnan(max_abs_error(np.zeros(0), np.zeros(0)))
    assert overshoot_pct(np.ones(5), np.full(5, 3.0)) == 0.0
