"""Metrics of summary.json (orchestrator/cosim/metrics.py), each against a closed form."""
import numpy as np
import pytest

from orchestrator.cosim.metrics import (
    max_abs_error,
    max_abs_parameter_deviation,
    mean_error,
    overshoot_pct,
    parameter_rms_deviation,
    relative_parameter_error,
    rmse,
    saturated_fraction,
    settling_time,
    total_variation,
)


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


# ---- estimator and control metrics (summary.json sections estimates / saturation) ------

THETA = np.array([-1.9, 0.9, -0.97, 1.02])


def sine_wander(amplitudes, periods=3, samples_per_period=100):
    """theta_i + A_i sin(2 pi k / n) over whole periods: column i has RMS A_i / sqrt(2) about theta_i."""
    k = np.arange(periods * samples_per_period)
    return THETA + np.outer(np.sin(2 * np.pi * k / samples_per_period), amplitudes)


def test_parameter_rms_deviation_of_a_sine_wander_is_the_amplitude_rms_over_sqrt2():
    amplitudes = np.array([0.1, 0.2, 0.0, 0.4])
    expected = np.sqrt(np.mean(amplitudes ** 2) / 2.0)
    assert parameter_rms_deviation(sine_wander(amplitudes), THETA) == pytest.approx(expected, rel=1e-12)
    assert max_abs_parameter_deviation(sine_wander(amplitudes), THETA) == pytest.approx(0.4, rel=1e-12)


def test_without_reference_the_deviation_is_the_wander_about_the_mean():
    # a constant bias b on every parameter counts against the truth, not against the run's own mean
    amplitudes, bias = np.array([0.1, 0.2, 0.3, 0.4]), 0.05
    estimates = sine_wander(amplitudes) + bias
    wander = np.sqrt(np.mean(amplitudes ** 2) / 2.0)
    assert parameter_rms_deviation(estimates, THETA) == pytest.approx(np.sqrt(wander ** 2 + bias ** 2), rel=1e-12)
    assert parameter_rms_deviation(estimates) == pytest.approx(wander, rel=1e-12)


def test_relative_parameter_error_of_a_scaled_estimate_is_the_scale_error():
    scales = np.array([1.0, 1.1, 0.97])
    relative = relative_parameter_error(np.outer(scales, THETA), THETA)
    assert relative == pytest.approx(np.abs(scales - 1.0), rel=1e-12, abs=1e-15)


def test_settling_time_of_an_exponential_decay_matches_the_closed_form():
    tau, e0, tolerance = 0.4, 0.3, 0.01
    t = np.arange(0.0, 5.0, 0.001)
    settled = settling_time(t, e0 * np.exp(-t / tau), tolerance)
    exact = tau * np.log(e0 / tolerance)  # e(t) = tolerance; the first sample at or after it
    assert exact <= settled < exact + 0.001


def test_settling_counts_for_good_and_is_nan_if_never_reached():
    t = np.arange(10) * 0.1
    error = np.array([1.0, 0.5, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert settling_time(t, error, 0.1) == pytest.approx(0.5)  # the excursion at 0.4 s restarts the clock
    assert settling_time(t, error, 1.0) == 0.0
    assert np.isnan(settling_time(t, error[::-1], 0.1))  # ends outside
    assert settling_time(t[:3], np.array([0.0, np.nan, 0.0]), 0.1) == pytest.approx(0.2)  # NaN counts as outside


def test_saturated_fraction_of_a_clipped_sine_matches_the_arcsine_closed_form():
    amplitude, limit = 1.0, 0.6
    phase = (np.arange(1_000_000) + 0.5) / 1_000_000 * 2 * np.pi  # one period, midpoint samples
    clipped = np.clip(amplitude * np.sin(phase), -limit, limit)
    expected = 1.0 - 2.0 / np.pi * np.arcsin(limit / amplitude)  # share of the period with |sin| >= limit
    assert saturated_fraction(clipped, -limit, limit) == pytest.approx(expected, abs=2e-6)
    assert saturated_fraction(np.array([4.5, 5.0, 5.5 - 1e-12]), 4.5, 5.5, tolerance=1e-9) == pytest.approx(2 / 3)
    assert saturated_fraction(np.array([4.5, 5.0, 5.5 - 1e-12]), 4.5, 5.5) == pytest.approx(1 / 3)


def test_total_variation_of_a_sampled_sine_is_four_amplitudes_per_period_and_ignores_holds():
    amplitude, periods = 0.7, 3
    u = amplitude * np.sin(2 * np.pi * np.arange(periods * 100 + 1) / 100)  # samples hit the peaks
    assert total_variation(u) == pytest.approx(4 * amplitude * periods, rel=1e-12)
    # a zero-order hold on a 5x finer grid adds zero steps (equal up to the order of summation)
    assert total_variation(np.repeat(u, 5)) == pytest.approx(total_variation(u), rel=1e-14)


def test_mean_error_over_a_hold_is_the_offset():
    reference = np.full(50, 4.0)
    measured = reference - 0.03 + 0.01 * np.sin(2 * np.pi * np.arange(50) / 10)  # offset + whole ripple periods
    assert mean_error(reference, measured) == pytest.approx(0.03, rel=1e-12)


@pytest.mark.parametrize("call, message", [
    (lambda: parameter_rms_deviation(np.zeros((3, 4)), [1.0, 2.0]), "reference must have 4 values"),
    (lambda: parameter_rms_deviation(np.zeros(4), None), "estimates must be an (N, n) array"),
    (lambda: relative_parameter_error(np.ones((3, 2)), [0.0, 0.0]), "must not be the zero vector"),
    (lambda: settling_time([0.0, 1.0], [0.0], 0.1), "same shape"),
    (lambda: settling_time([0.0], [0.0], -1.0), "tolerance must be >= 0"),
    (lambda: saturated_fraction([0.0], 1.0, 1.0), "low (1.0) must be below high (1.0)"),
    (lambda: saturated_fraction([0.0], 0.0, 1.0, tolerance=0.5), "tolerance must be in [0, (high - low)/2)"),
])
def test_bad_metric_arguments_are_named(call, message):
    with pytest.raises(ValueError) as error:
        call()
    assert message in str(error.value)
