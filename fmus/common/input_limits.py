"""Sanitising of a plant kernel's held inputs (valve voltages, duty cycles). `register_jitable`."""
from __future__ import annotations

import numpy as np
from numba.extending import register_jitable


@register_jitable
def clamp_inputs(raw, lower, upper, non_finite_value):
    """Clamp each input to [lower, upper]; a non-finite one becomes `non_finite_value`.

    Parameters
    ----------
    raw : 1-d array of float
        The inputs as received, in the plant's input units.
    lower, upper : float
        Physical input range (e.g. 0 and 10 V, or 0 and 1 for a duty cycle).
    non_finite_value : float
        Safe replacement for a NaN or infinite input (the valves' closed command).

    Returns
    -------
    tuple
        (inputs, non-finite mask, clamped mask); bit i of a mask refers to input i.
    """
    inputs = np.empty(raw.shape[0])
    non_finite = 0
    clamped = 0
    for i in range(raw.shape[0]):
        value = raw[i]
        if not np.isfinite(value):
            value = non_finite_value
            non_finite |= 1 << i
        elif value < lower:
            value = lower
            clamped |= 1 << i
        elif value > upper:
            value = upper
            clamped |= 1 << i
        inputs[i] = value
    return inputs, non_finite, clamped
