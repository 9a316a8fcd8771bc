"""Rigid-body dynamics of a planar two-link arm (models.md B.2, C.3).

Both PAM arms share this structure; only the constant inertia terms differ
(payload and rotor inertias in one, gear inertias in the other):

    M11 = m11_constant + 2 coupling cos q2,   M12 = m12_constant + coupling cos q2,
    M22 = m22,                                 h = coupling sin q2,
    C q' = [-h (2 q1' q2' + q2'^2), h q1'^2],
    g = gravity [s1 sin q1 + s2 sin(q1 + q2), s2 sin(q1 + q2)]   (q = 0 hanging down),

with q2 relative to link 1, `coupling` = (first moment of link 2 about joint 2) * l1
and s1, s2 the first moments of everything outboard of joints 1 and 2 [kg m].
All functions are scalar and `register_jitable`.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable


@register_jitable
def mass_matrix(cos_q2, m11_constant, m12_constant, m22, coupling):
    """Entries (M11, M12, M22) of the symmetric 2x2 mass matrix [kg m^2]."""
    return m11_constant + 2.0 * coupling * cos_q2, m12_constant + coupling * cos_q2, m22


@register_jitable
def coriolis_torques(sin_q2, rate1, rate2, coupling):
    """Coriolis and centrifugal torques C(q, q') q' [N m] (rates in rad/s)."""
    h = coupling * sin_q2
    return -h * (2.0 * rate1 * rate2 + rate2 * rate2), h * rate1 * rate1


@register_jitable
def gravity_torques(q1, q2, gravity, first_moment_1, first_moment_2):
    """Gravity torques g(q) [N m] for angles measured from hanging down [rad].

    `gravity` [m/s^2] is 0 for a horizontal arm (then no trigonometry is evaluated);
    first moments in [kg m].
    """
    if gravity == 0.0:
        return 0.0, 0.0
    outer = gravity * first_moment_2 * math.sin(q1 + q2)
    return gravity * first_moment_1 * math.sin(q1) + outer, outer


@register_jitable
def gravity_potential(q1, q2, gravity, first_moment_1, first_moment_2):
    """Potential energy whose gradient is `gravity_torques` [J]."""
    return -gravity * (first_moment_1 * math.cos(q1) + first_moment_2 * math.cos(q1 + q2))


@register_jitable
def solve_mass_matrix(m11, m12, m22, torque1, torque2):
    """Accelerations M^-1 tau [rad/s^2] for the symmetric positive-definite M."""
    det = m11 * m22 - m12 * m12
    return (m22 * torque1 - m12 * torque2) / det, (m11 * torque2 - m12 * torque1) / det


@register_jitable
def kinetic_energy(m11, m12, m22, rate1, rate2):
    """Kinetic energy 1/2 q'^T M q' [J]."""
    return 0.5 * (m11 * rate1 * rate1 + 2.0 * m12 * rate1 * rate2 + m22 * rate2 * rate2)
