"""Metrics written into ``summary.json``: tracking, estimator and control-effort numbers.

Tracking functions take the reference r and the measured signal y as 1-D arrays on the
same time grid, in the same unit, and return that unit (or %). Estimator functions take
the estimates as an (N, n) array, one row per sample, one column per parameter. Control
functions take the control signal as a 1-D array per sample. Every function works on
the samples it is given; the caller chooses the window.
"""
from __future__ import annotations

import numpy as np


def rmse(reference: np.ndarray, measured: np.ndarray) -> float:
    """Root-mean-square of the tracking error e = r - y."""
    error = np.asarray(reference, float) - np.asarray(measured, float)
    return float(np.sqrt(np.mean(error ** 2))) if error.size else float("nan")


def max_abs_error(reference: np.ndarray, measured: np.ndarray) -> float:
    """Largest |r - y|."""
    error = np.asarray(reference, float) - np.asarray(measured, float)
    return float(np.max(np.abs(error))) if error.size else float("nan")


def mean_error(reference: np.ndarray, measured: np.ndarray) -> float:
    """Mean of the tracking error e = r - y: over a hold of the reference, the offset."""
    error = np.asarray(reference, float) - np.asarray(measured, float)
    return float(np.mean(error)) if error.size else float("nan")


def overshoot_pct(reference: np.ndarray, measured: np.ndarray) -> float:
    """Peak overshoot beyond the reference's extreme, in % of the reference's excursion.

    The excursion is the largest |r - r[0]|; its sign gives the direction. The overshoot is
    how far y goes beyond the reference's extreme in that direction (0 if it never does),
    as a percentage of the excursion. For a ramp-and-hold or a step this is the classical
    peak overshoot; it is 0 for a constant reference.
    """
    r = np.asarray(reference, float)
    y = np.asarray(measured, float)
    if r.size == 0:
        return float("nan")
    deviation = r - r[0]
    peak = int(np.argmax(np.abs(deviation)))
    excursion = deviation[peak]
    if excursion == 0.0:
        return 0.0
    direction = np.sign(excursion)
    beyond = direction * (y - r[peak])
    return float(max(0.0, beyond.max()) / abs(excursion) * 100.0)


# ---- parameter estimates ----------------------------------------------------------------


def _estimates_and_reference(estimates, reference):
    theta = np.asarray(estimates, float)
    if theta.ndim != 2:
        raise ValueError(f"estimates must be an (N, n) array, got shape {theta.shape}")
    if reference is None:
        return theta, theta.mean(axis=0) if theta.shape[0] else np.full(theta.shape[1], np.nan)
    true = np.asarray(reference, float)
    if true.shape != (theta.shape[1],):
        raise ValueError(f"reference must have {theta.shape[1]} values (one per estimate column), "
                         f"got shape {true.shape}")
    return theta, true


def parameter_rms_deviation(estimates, reference=None) -> float:
    """RMS deviation of the estimates from a reference, over all samples and parameters.

    ``sqrt( 1/(N n) * sum_k sum_i (theta_i(k) - theta_ref_i)^2 )`` for N samples of n
    parameters: the "param RMS dev" column of models.md A.9 (there over the whole 20 s run,
    with theta_ref the ZOH ARX of the plant). With ``reference=None`` theta_ref is each
    parameter's mean over the samples, and the number measures how much the estimates
    wander, whatever they converge to. Unit: that of the parameters (they must share one
    for the number to mean something; the ARX a's are [-], the b's deg/V).
    """
    theta, true = _estimates_and_reference(estimates, reference)
    return float(np.sqrt(np.mean((theta - true) ** 2))) if theta.size else float("nan")


def max_abs_parameter_deviation(estimates, reference=None) -> float:
    """Largest ``|theta_i(k) - theta_ref_i|`` over all samples k and parameters i
    (theta_ref as in `parameter_rms_deviation`)."""
    theta, true = _estimates_and_reference(estimates, reference)
    return float(np.max(np.abs(theta - true))) if theta.size else float("nan")


def relative_parameter_error(estimates, reference) -> np.ndarray:
    """Per sample, ``||theta(k) - theta_ref||_2 / ||theta_ref||_2`` [-] (Euclidean norms
    over the n parameters); theta_ref must not be the zero vector."""
    theta, true = _estimates_and_reference(estimates, reference)
    scale = float(np.linalg.norm(true))
    if not scale > 0.0:
        raise ValueError("reference must not be the zero vector (the error is relative to its norm)")
    return np.linalg.norm(theta - true, axis=1) / scale


def settling_time(time_s, error, tolerance: float) -> float:
    """First time from which ``error`` stays within ``tolerance`` to the end of the samples.

    Returns ``time_s[k]`` for the smallest k with ``error[j] <= tolerance`` for every
    j >= k; NaN if the last sample is outside (never settles), or if there are no samples.
    A sample outside the tolerance later on moves the settling time after it: settled
    means settled for good. Same unit as `time_s`.
    """
    t = np.asarray(time_s, float)
    e = np.asarray(error, float)
    if t.shape != e.shape:
        raise ValueError(f"time_s and error must have the same shape, got {t.shape} and {e.shape}")
    if not tolerance >= 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance!r}")
    if e.size == 0 or not e[-1] <= tolerance:
        return float("nan")
    outside = np.nonzero(~(e <= tolerance))[0]  # NaN counts as outside
    return float(t[outside[-1] + 1]) if outside.size else float(t[0])


# ---- control signal ----------------------------------------------------------------------


def saturated_fraction(control, low: float, high: float, tolerance: float = 0.0) -> float:
    """Fraction of the samples at a limit [-]: ``u <= low + tolerance`` or ``u >= high - tolerance``.

    `low` < `high` are the saturation limits in the unit of `control`; `tolerance` >= 0
    absorbs rounding of a clipped value (0: only samples exactly at or beyond a limit).
    """
    if not low < high:
        raise ValueError(f"low ({low!r}) must be below high ({high!r})")
    if not 0.0 <= tolerance < (high - low) / 2:
        raise ValueError(f"tolerance must be in [0, (high - low)/2), got {tolerance!r}")
    u = np.asarray(control, float)
    if u.size == 0:
        return float("nan")
    return float(np.mean((u <= low + tolerance) | (u >= high - tolerance)))


def total_variation(control) -> float:
    """Total variation ``TV(u) = sum_k |u(k+1) - u(k)|`` of the sampled control signal, in
    its unit (models.md A.9 "TV(u)"). Repeated samples of a held value add nothing, so a
    record on a grid finer than the controller's sample time gives the same number."""
    u = np.asarray(control, float)
    return float(np.sum(np.abs(np.diff(u)))) if u.size else float("nan")
