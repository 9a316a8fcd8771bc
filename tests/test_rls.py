"""Recursive least squares (models.md A.6, part F row A3)."""
import math

import numpy as np
import pytest
import scipy.signal

from fmus.common.rls import RecursiveLeastSquares

LINK1_THETA = np.array([-1.9374, 0.9386, 1.5, -1.4873])  # seed 000 Table 1


def arx_prbs_data(theta, n_samples=3000, noise_std=0.0, seed=0):
    """Regressors and outputs of y(k) = -a1 y(k-1) - a2 y(k-2) + b1 u(k-1) + b2 u(k-2) + e(k)
    driven by a +-0.5 V maximum-length PRBS (seed 000 eq. 18)."""
    prbs = 0.5 * (2.0 * scipy.signal.max_len_seq(10)[0] - 1.0)
    u = np.resize(prbs, n_samples)
    noise = np.random.default_rng(seed).normal(0.0, noise_std, n_samples)
    y = np.zeros(n_samples)
    regressors = np.zeros((n_samples, 4))
    for k in range(2, n_samples):
        regressors[k] = (-y[k - 1], -y[k - 2], u[k - 1], u[k - 2])
        y[k] = regressors[k] @ theta + noise[k]
    return regressors[2:], y[2:]


def test_rls_recovers_arx_parameters_from_noise_free_prbs():
    phi, y = arx_prbs_data(LINK1_THETA)
    for form in ("covariance", "ud"):
        rls = RecursiveLeastSquares(np.zeros(4), 0.99, initial_covariance=1e6, trace_bound=math.inf, form=form)
        for k in range(len(y)):
            rls.update(phi[k], y[k])
        assert np.max(np.abs(rls.parameters - LINK1_THETA)) <= 1e-6, form


def test_rls_without_forgetting_equals_batch_least_squares():
    phi, y = arx_prbs_data(LINK1_THETA, noise_std=0.05, seed=3)
    batch, *_ = np.linalg.lstsq(phi, y, rcond=None)
    assert np.max(np.abs(batch - LINK1_THETA)) > 1e-3  # the noise moves the LS optimum: a real comparison
    for form in ("covariance", "ud"):
        rls = RecursiveLeastSquares(np.zeros(4), 1.0, initial_covariance=1e6, trace_bound=math.inf, form=form)
        for k in range(len(y)):
            rls.update(phi[k], y[k])
        assert np.max(np.abs(rls.parameters - batch)) <= 1e-6, form


@pytest.mark.parametrize("forgetting_factor", [0.99, 0.75])
def test_ud_form_equals_covariance_form_along_the_run(forgetting_factor):
    phi, y = arx_prbs_data(LINK1_THETA, noise_std=0.01, seed=1)
    phi[1500:2000] = 0.0  # a stretch without excitation, so that the trace bound acts
    y[1500:2000] = 0.0
    covariance = RecursiveLeastSquares(LINK1_THETA + 0.1, forgetting_factor, 1.0, 1e3, "covariance")
    ud = RecursiveLeastSquares(LINK1_THETA + 0.1, forgetting_factor, 1.0, 1e3, "ud")
    bound_reached = False
    for k in range(len(y)):
        e_cov = covariance.update(phi[k], y[k])
        e_ud = ud.update(phi[k], y[k])
        assert abs(e_cov - e_ud) <= 1e-9
        assert np.max(np.abs(covariance.parameters - ud.parameters)) <= 1e-9
        P = covariance.covariance
        assert np.max(np.abs(P - ud.covariance)) <= 1e-9 * max(1.0, np.max(np.abs(P)))
        bound_reached |= np.trace(P) >= 1e3 * (1 - 1e-12)
    assert bound_reached


def test_trace_bound_caps_covariance_without_excitation():
    rls = RecursiveLeastSquares(np.zeros(3), 0.9, initial_covariance=1.0, trace_bound=50.0)
    traces = []
    for _ in range(100):
        rls.update(np.zeros(3), 0.0)  # P <- P / lambda: unbounded growth without the bound
        traces.append(np.trace(rls.covariance))
    assert max(traces) <= 50.0 * (1 + 1e-14)
    assert traces[-1] == pytest.approx(50.0, rel=1e-14)
    assert traces[0] == pytest.approx(3.0 / 0.9, rel=1e-14)


def test_prediction_error_is_a_priori():
    rls = RecursiveLeastSquares(LINK1_THETA, 0.99, 1.0, 1e3)
    phi = np.array([0.3, -0.2, 0.5, 0.4])
    expected = 1.7 - phi @ LINK1_THETA
    assert rls.update(phi, 1.7) == expected
    assert not np.array_equal(rls.parameters, LINK1_THETA)


@pytest.mark.parametrize("form", ["covariance", "ud"])
def test_state_replay_is_bit_identical(form):
    phi, y = arx_prbs_data(LINK1_THETA, n_samples=400, noise_std=0.01)
    rls = RecursiveLeastSquares(np.zeros(4), 0.95, 10.0, 1e3, form)
    for k in range(200):
        rls.update(phi[k], y[k])
    saved = rls.get_state()
    first = [rls.update(phi[k], y[k]) for k in range(200, 398)] + list(rls.get_state())
    rls.reset()
    rls.set_state(saved)
    second = [rls.update(phi[k], y[k]) for k in range(200, 398)] + list(rls.get_state())
    assert first == second


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(forgetting_factor=0.0), "forgetting_factor"),
        (dict(forgetting_factor=1.01), "forgetting_factor"),
        (dict(forgetting_factor=math.nan), "forgetting_factor"),
        (dict(initial_covariance=0.0), "initial_covariance"),
        (dict(initial_covariance=-1.0), "initial_covariance"),
        (dict(trace_bound=0.0), "trace_bound"),
        (dict(trace_bound=math.nan), "trace_bound"),
        (dict(initial_covariance=1e6, trace_bound=1e3), "trace_bound"),
        (dict(form="qr"), "form"),
        (dict(dead_zone=-0.1), "dead_zone"),
        (dict(dead_zone=math.nan), "dead_zone"),
        (dict(initial_parameters=[0.0, math.inf]), "initial_parameters"),
    ],
)
def test_invalid_parameters_are_refused_naming_the_parameter(kwargs, name):
    arguments = dict(initial_parameters=np.zeros(4), forgetting_factor=0.99, initial_covariance=1.0,
                     trace_bound=1e3) | kwargs
    with pytest.raises(ValueError, match=name):
        RecursiveLeastSquares(**arguments)


@pytest.mark.parametrize("form", ["covariance", "ud"])
@pytest.mark.parametrize(
    "phi, y",
    [
        ([0.1, 0.2, math.nan, 0.0], 1.0),
        ([0.1, 0.2, 0.3, 0.0], math.inf),
        ([1e200, 0.0, 0.0, 0.0], 1.0),  # phi P phi overflows
    ],
)
def test_non_finite_update_leaves_state_unchanged(form, phi, y):
    rls = RecursiveLeastSquares(LINK1_THETA, 0.99, 1.0, 1e3, form=form)
    rls.update([0.5, 0.1, -0.2, 0.3], 0.7)
    before = rls.get_state()
    with pytest.raises(ValueError):
        rls.update(phi, y)
    assert np.array_equal(rls.get_state(), before)


@pytest.mark.parametrize("form", ["covariance", "ud"])
def test_dead_zone_skips_small_errors_exactly_and_updates_large_ones_as_without_it(form):
    """models.md A.6: ``|e| <= e_dz`` leaves theta and P as they are; otherwise the plain update."""
    theta0 = [-1.9, 0.9, 0.5, 0.3]
    with_zone = RecursiveLeastSquares(theta0, 0.98, 1.0, 1e3, form=form, dead_zone=0.05)
    plain = RecursiveLeastSquares(theta0, 0.98, 1.0, 1e3, form=form)
    phi = np.array([-0.2, -0.1, 0.4, -0.3])
    predicted = float(phi @ np.array(theta0))
    before = with_zone.get_state()
    for error in (0.05, -0.05, 0.0, 0.0499):
        assert with_zone.update(phi, predicted + error) == pytest.approx(error, abs=1e-15)
        assert with_zone.get_state().tolist() == before.tolist()
    assert with_zone.update(phi, predicted + 0.2) == plain.update(phi, predicted + 0.2)
    assert with_zone.get_state().tolist() == plain.get_state().tolist()
    assert with_zone.get_state().tolist() != before.tolist()


def test_zero_dead_zone_updates_on_every_sample():
    """e_dz = 0 is off: a sample with zero error still applies the forgetting to P."""
    estimator = RecursiveLeastSquares([0.0, 0.0], forgetting_factor=0.5, initial_covariance=1.0,
                                      trace_bound=math.inf, dead_zone=0.0)
    assert estimator.update([0.0, 0.0], 0.0) == 0.0
    assert estimator.covariance.tolist() == (2.0 * np.eye(2)).tolist()  # P / lambda
