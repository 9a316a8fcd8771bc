"""Tracking metrics of a recorded run (used by the recorder summary and the tests).

Every function takes the reference and the measured signal as 1-D numpy arrays of
equal length, sampled at the same instants and in the same unit; the result is in
that unit (or in percent). Select a time window by slicing the arrays before the call.
"""
from __future__ import annotations

import numpy as np


def _tracking_pair(reference, measured) -> tuple[np.ndarray, np.ndarray]:
    r = np.asarray(reference, dtype=float)
    y = np.asarray(measured, dtype=float)
    if r.ndim != 1 or y.shape != r.shape:
        raise ValueError(f"reference and measured must be 1-D of equal length, got {r.shape} and {y.shape}")
    if r.size == 0:
        raise ValueError("reference and measured are empty")
    return r, y


def rmse(reference, measured) -> float:
    """Root-mean-square tracking error.

    ``sqrt(mean((measured[k] - reference[k])^2))`` over all samples k.
    """
    r, y = _tracking_pair(reference, measured)
    return float(np.sqrt(np.mean((y - r) ** 2)))


def max_abs_error(reference, measured) -> float:
    """Largest absolute tracking error ``max_k |measured[k] - reference[k]|``."""
    r, y = _tracking_pair(reference, measured)
    return float(np.max(np.abs(y - r)))


def overshoot_pct(reference, measured) -> float:
    """Peak overshoot beyond the reference's largest excursion, in percent of it.

    With ``r0 = reference[0]``, the peak sample ``i = argmax_k |reference[k] - r0|``
    (first one if several), its excursion ``R = |reference[i] - r0|`` and direction
    ``s = sign(reference[i] - r0)``::

        overshoot_pct = 100 * max(0, max_k s * (measured[k] - reference[i])) / R

    i.e. how far the measured signal goes past the reference's extreme value, in the
    direction of the excursion, anywhere in the record. For a step from r0 this is
    the classic step-response overshoot; for a trapezoid it is the overshoot on
    reaching the plateau. Always >= 0.

    Raises
    ------
    ValueError
        If the reference never leaves its first value (R = 0).
    """
    r, y = _tracking_pair(reference, measured)
    excursion = r - r[0]
    i = int(np.argmax(np.abs(excursion)))
    size = abs(excursion[i])
    if size == 0.0:
        raise ValueError("overshoot is undefined: the reference never leaves its first value")
    direction = np.sign(excursion[i])
    beyond = np.max(direction * (y - r[i]))
    return float(100.0 * max(0.0, beyond) / size)
