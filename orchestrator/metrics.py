"""Tracking metrics written into ``summary.json``.

All functions take the reference r and the measured signal y as 1-D arrays on the same
time grid, in the same unit, and return that unit (or %).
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
