"""Classical 4th-order Runge-Kutta stage arithmetic shared by the plant kernels.

A kernel's sub-step reads (with its own ``derivatives_into``)::

    derivatives_into(x, ..., k1)
    rk4_stage(x, k1, 0.5 * h, stage); derivatives_into(stage, ..., k2)
    rk4_stage(x, k2, 0.5 * h, stage); derivatives_into(stage, ..., k3)
    rk4_stage(x, k3, h, stage);       derivatives_into(stage, ..., k4)
    rk4_update(x, k1, k2, k3, k4, h)

Both functions act on the first ``len(k1)`` entries of `x`, so a state vector may
carry trailing non-ODE entries (e.g. a PWM phase). `register_jitable`.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable

#: state magnitudes below this are flushed to zero by `rk4_update`
SUBNORMAL_FLUSH = 1e-200


@register_jitable
def substep_count(duration, max_step):
    """Number of equal RK4 sub-steps of at most `max_step` covering `duration` [s]."""
    if duration <= 0.0:
        return 0
    # the 1e-12 keeps 0.005 / 0.0005 = 10.000000000000002 at 10 sub-steps
    return max(1, int(math.ceil(duration / max_step * (1.0 - 1e-12))))


@register_jitable
def rk4_stage(x, k, scale, stage):
    """stage = x + scale * k (first len(k) entries)."""
    for i in range(k.shape[0]):
        stage[i] = x[i] + scale * k[i]


@register_jitable
def rk4_update(x, k1, k2, k3, k4, h):
    """x += h/6 (k1 + 2 k2 + 2 k3 + k4) in place (first len(k1) entries).

    Values below `SUBNORMAL_FLUSH` in magnitude are set to 0: decaying states (a
    settled spool's rate) otherwise sink into subnormal numbers, whose arithmetic
    is an order of magnitude slower, while carrying no physics. A NaN is kept, so a
    blow-up stays visible (see `all_finite`).
    """
    sixth = h / 6.0
    for i in range(k1.shape[0]):
        value = x[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        x[i] = 0.0 if abs(value) < SUBNORMAL_FLUSH else value     # NaN stays NaN


@register_jitable
def all_finite(x):
    """True if every entry of `x` is finite."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True
