"""Smooth friction and end-stop contact laws (models.md B.2, C.3).

Both are scalar and `register_jitable`. The tanh regularisation of Coulomb friction
keeps the right-hand side smooth enough for fixed-step RK4 (models.md B.5).
"""
from __future__ import annotations

import math

from numba.extending import register_jitable


@register_jitable
def smooth_friction(velocity, viscous, coulomb, velocity_scale):
    """Viscous plus tanh-smoothed Coulomb friction, ``c v + Fc tanh(v / v_s)``.

    Parameters
    ----------
    velocity : float
        Sliding velocity v [m/s or rad/s].
    viscous : float
        Viscous coefficient c >= 0 [N s/m or N m s/rad].
    coulomb : float
        Coulomb level Fc >= 0 [N or N m].
    velocity_scale : float
        Smoothing velocity v_s > 0 [m/s or rad/s]; tanh reaches 0.76 Fc at v = v_s.

    Returns
    -------
    float
        Friction force or torque [N or N m], with the sign of `velocity`; the caller
        subtracts it from the driving force.
    """
    return viscous * velocity + coulomb * math.tanh(velocity / velocity_scale)


@register_jitable
def end_stop_torque(angle, rate, lower, upper, stiffness, damping, transition):
    """Torque applied by a compliant joint end stop (models.md C.3, smoothed).

    Outside ``[lower, upper]`` a spring-damper pushes the joint back; it never pulls
    (the contact only pushes) and is zero inside the range. With penetration e and
    velocity into the stop v:

    * spring: ``k e^2 / (2 w)`` for e < w, then ``k (e - w/2)``;
    * damper: ``c v min(e/w, 1)``;

    so the torque and its slope are continuous at first contact and fixed-step RK4
    needs no event detection. ``transition = 0`` gives the sharp law
    ``k e + c v`` of models.md C.3.

    Parameters
    ----------
    angle, rate : float
        Joint angle [rad] and rate [rad/s].
    lower, upper : float
        Range limits [rad], lower < upper.
    stiffness : float
        k >= 0 [N m/rad].
    damping : float
        c >= 0 [N m s/rad].
    transition : float
        Onset width w >= 0 [rad] over which stiffness and damping build up.

    Returns
    -------
    float
        Torque on the joint [N m]: negative at the upper stop, positive at the lower.
    """
    if angle > upper:
        depth = angle - upper
        into = rate
        sign = -1.0
    elif angle < lower:
        depth = lower - angle
        into = -rate
        sign = 1.0
    else:
        return 0.0
    if depth < transition:
        push = depth / transition * (0.5 * stiffness * depth + damping * into)
    else:
        push = stiffness * (depth - 0.5 * transition) + damping * into
    return sign * push if push > 0.0 else 0.0
