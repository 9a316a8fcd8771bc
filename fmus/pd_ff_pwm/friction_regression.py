"""Muscle-friction regressors of the spring-gear arm from sensor signals (no FMI).

One place for the regression both the offline identification
(`orchestrator.identification.friction`) and the controller's online estimator
(`fmus.pd_ff_pwm.friction_adaptation`) use. Per muscle i, at a sample with smoothed
joint angles, rates and accelerations (theta, theta', theta'') and smoothed gauge
pressure p_i, the controller's **nominal** model (`FeedforwardModel`, never the plant's
values) gives

    y_i   = F_static(eps_i, p_i) - F_required,i(theta, theta', theta'')     [N]
    v_i   = l0 (d eps_i / d theta_i) theta_i'                               [m/s]
    y_i  ~= c_i v_i + Fc_i tanh(v_i / v_s)

F_static is seed 001 eq. (1) at the measured pressure; F_required the static force the
model needs for the measured motion (inverse dynamics, friction not included unless
the model's own ``friction_compensation`` is on, in which case c_i, Fc_i are what lies
beyond it). The muscle friction of the plant acts against the muscle's static force
(``F = F_static - c v - Fc tanh(v / v_s)``), so the residual is that friction; joint
friction, referred to the muscle, shows up in it as well. A muscle whose static force is
below `TAUT_FORCE` is (nearly) slack: the plant's force is clamped at zero there, so the
residual is not friction and such samples are left out.

Derivatives are local cubic least-squares (Savitzky-Golay) fits over a window of
samples; `savgol_weights` gives the weights of the fit's value and derivatives at the
window centre, the same numbers ``scipy.signal.savgol_filter`` applies in the interior.
"""
from __future__ import annotations

import math

import numpy as np

from fmus.common import spring_gear_kinematics as sgk
from fmus.common.pam import dmsp_static_force

__all__ = ["savgol_weights", "muscle_regression", "TAUT_FORCE"]

#: polynomial order of the Savitzky-Golay fits
POLYORDER = 3
#: smallest static force of a sample the regression uses [N] (below it the muscle may be slack)
TAUT_FORCE = 1.0


def savgol_weights(window: int, sample_time: float, polyorder: int = POLYORDER) -> np.ndarray:
    """Weights of the centre value, first and second derivative of a polynomial fit.

    Parameters
    ----------
    window : int
        Odd number of samples, > polyorder.
    sample_time : float
        Sample spacing [s].
    polyorder : int
        Polynomial order (>= 2).

    Returns
    -------
    numpy.ndarray, shape (3, window)
        Row d applied to the window (oldest sample first) gives the d-th derivative at
        its centre [unit / s^d].
    """
    if window % 2 != 1 or window <= polyorder or polyorder < 2:
        raise ValueError(f"Savitzky-Golay window must be odd and > polyorder = {polyorder}, got {window}")
    half = window // 2
    offsets = np.arange(-half, half + 1, dtype=float) * sample_time
    vandermonde = np.vander(offsets, polyorder + 1, increasing=True)
    solve = np.linalg.pinv(vandermonde)  # coefficient c_d = f^(d)(0) / d!
    return np.vstack([solve[0], solve[1], 2.0 * solve[2]])


def muscle_regression(model, angles, rates, accelerations, pressures):
    """Residual forces and muscle velocities of both muscles at one sample.

    Parameters
    ----------
    model : FeedforwardModel
        The controller's nominal model.
    angles, rates, accelerations : pair of float
        Smoothed theta [rad], theta' [rad/s], theta'' [rad/s^2] of joints 1 and 2.
    pressures : pair of float
        Smoothed gauge pressures of PAM 1 and PAM 2 [bar].

    Returns
    -------
    tuple
        ``((y1, y2), (v1, v2), (taut1, taut2))``: residual forces [N], muscle velocities [m/s]
        and whether each muscle is taut (static force >= `TAUT_FORCE`), i.e. the sample is usable.
    """
    eps1, eps2, required1, required2 = model.required_forces(angles, rates, accelerations)
    p = model.mechanism
    rest = p[sgk.PAM_REST_LENGTH]
    slope1 = sgk.joint1_transmission(angles[0], p)[2]
    slope2 = sgk.joint2_transmission(angles[1], p)[2]
    static1 = float(dmsp_static_force(eps1, pressures[0], model.coefficients))
    static2 = float(dmsp_static_force(eps2, pressures[1], model.coefficients))
    return ((static1 - required1, static2 - required2),
            (rest * slope1 * rates[0], rest * slope2 * rates[1]),
            (static1 >= TAUT_FORCE, static2 >= TAUT_FORCE))
