"""Sanitising of a plant kernel's held inputs (valve voltages, duty cycles), and the one
status word a kernel's ``advance`` returns. `register_jitable`."""
from __future__ import annotations

import math

from numba.extending import register_jitable

#: status word of a kernel's ``advance``: bit i (i < 8) = input i was not finite and was
#: replaced; bit CLAMPED_SHIFT + i = input i was clamped to its range; DIVERGED = the
#: integration produced a non-finite state (the state was put back as before the call)
CLAMPED_SHIFT = 8
DIVERGED = 1 << 16


@register_jitable
def clamp_inputs(raw, lower, upper, non_finite_value, inputs):
    """Write `raw` into `inputs`, each clamped to [lower, upper]; a non-finite one becomes
    `non_finite_value`.

    Parameters
    ----------
    raw : 1-d array of float
        The inputs as received, in the plant's input units (at most 8).
    lower, upper : float
        Physical input range (e.g. 0 and 10 V, or 0 and 1 for a duty cycle).
    non_finite_value : float
        Safe replacement for a NaN or infinite input (the valves' closed command).
    inputs : 1-d array of float
        Where the sanitised inputs go (as long as `raw`; may be `raw` itself).

    Returns
    -------
    int
        Status bits (`CLAMPED_SHIFT`): bit i = input i was not finite, bit
        ``CLAMPED_SHIFT + i`` = input i was clamped.
    """
    status = 0
    for i in range(raw.shape[0]):
        value = raw[i]
        if not math.isfinite(value):
            value = non_finite_value
            status |= 1 << i
        elif value < lower:
            value = lower
            status |= 1 << (CLAMPED_SHIFT + i)
        elif value > upper:
            value = upper
            status |= 1 << (CLAMPED_SHIFT + i)
        inputs[i] = value
    return status
