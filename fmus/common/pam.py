"""Force and volume laws of the two pneumatic artificial muscles (models.md B.2, C.2).

Two muscles, two laws, each with a volume that is consistent with its force by
virtual work (``F dL = p_gauge dV`` for the pressure-dependent part), so a closed
chamber exchanges exactly the energy the mechanism receives:

* ``mas_*``: Festo MAS-10, seed 002 eq. (2.1) in SI,
  ``F = max(0, p_g [a (1 - eps)^2 - b])``.
* ``dmsp_*``: Festo DMSP-5-100N, seed 001 eq. (1) with the Table 3 fit,
  ``F_stat = F0(eps) + P F1(eps)`` with P in **bar gauge**. Affine in P, so it
  inverts in closed form (`dmsp_pressure_for_force`), which the PD+FF controller
  uses for its feed-forward.

Contraction ``eps = (l0 - l)/l0`` [-]. All functions are scalar and
`register_jitable` (plain Python from Python, inlined in numba kernels).
"""
from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

#: Pa per bar: eq. (1) takes pressure in bar
PASCAL_PER_BAR = 1.0e5

#: seed 001 Table 3: eq. (1) coefficients a1..a8 (P in bar g, eps as a fraction, F in N)
TABLE3_COEFFICIENTS = np.array(
    [1.2290, 27.0229, -2.2295e3, -75.8333, 3.0612e4, -115.5416, -1.7789e5, 3.8063e5])


# --- MAS-10, seed 002 eq. (2.1) ------------------------------------------------------

@register_jitable
def mas_effective_area(contraction, area_a, area_b):
    """Pressure-to-force factor ``a (1 - eps)^2 - b`` of the MAS-10 law [m^2].

    It is also dV/dL: ``dV/d eps = L0 (a (1 - eps)^2 - b)`` (virtual work).

    Parameters
    ----------
    contraction : float
        eps [-].
    area_a, area_b : float
        a and b of seed 002 eq. (2.1) [m^2] (models.md B.3: 2.4e-3, 1.35e-3).
    """
    s = 1.0 - contraction
    return area_a * s * s - area_b


@register_jitable
def mas_force(gauge_pressure, contraction, area_a, area_b):
    """MAS-10 tensile force, seed 002 eq. (2.1): ``max(0, p_g [a (1-eps)^2 - b])``.

    Parameters
    ----------
    gauge_pressure : float
        p - p_atm [Pa].
    contraction : float
        eps [-].
    area_a, area_b : float
        a, b [m^2].

    Returns
    -------
    float
        Force [N], >= 0 (a muscle cannot push).
    """
    force = gauge_pressure * mas_effective_area(contraction, area_a, area_b)
    return force if force > 0.0 else 0.0


@register_jitable
def mas_volume(contraction, rest_length, area_a, area_b, base_volume):
    """MAS-10 chamber volume consistent with `mas_force` (models.md B.2).

    ``V = V_base + L0 [ (a/3)(1 - (1-eps)^3) - b eps ]``, so dV/d eps = L0 F/p_g.

    Parameters
    ----------
    contraction : float
        eps [-].
    rest_length : float
        L0 [m].
    area_a, area_b : float
        a, b [m^2].
    base_volume : float
        Volume at eps = 0 (dead volume + muscle rest volume) [m^3].

    Returns
    -------
    float
        Volume [m^3].
    """
    s = 1.0 - contraction
    return base_volume + rest_length * (area_a / 3.0 * (1.0 - s * s * s) - area_b * contraction)


@register_jitable
def mas_volume_rate(contraction, contraction_rate, rest_length, area_a, area_b):
    """Time derivative of `mas_volume` [m^3/s] for a contraction rate [1/s]."""
    return rest_length * mas_effective_area(contraction, area_a, area_b) * contraction_rate


# --- DMSP-5, seed 001 eq. (1) and Table 3 --------------------------------------------

@register_jitable
def dmsp_force_offset(contraction, coefficients):
    """F0(eps) of seed 001 eq. (1): ``a1 + a3 eps + a5 eps^2 + a7 eps^3 + a8 eps^4`` [N].

    Parameters
    ----------
    contraction : float
        eps [-]; the fit is valid on [0, ~0.2].
    coefficients : array of 8 floats
        a1..a8 (`TABLE3_COEFFICIENTS` or a controller's own estimate).
    """
    e = contraction
    c = coefficients
    return c[0] + e * (c[2] + e * (c[4] + e * (c[6] + e * c[7])))


@register_jitable
def dmsp_force_gain(contraction, coefficients):
    """F1(eps) of seed 001 eq. (1): ``a2 + a4 eps + a6 eps^2`` [N/bar]; > 0 for eps < 0.256."""
    e = contraction
    c = coefficients
    return c[1] + e * (c[3] + e * c[5])


@register_jitable
def dmsp_static_force(contraction, gauge_pressure_bar, coefficients):
    """Static force of seed 001 eq. (1): ``F0(eps) + P F1(eps)`` [N].

    Not clamped: a plant applies ``max(0, F_stat)``; a controller inverts it.

    Parameters
    ----------
    contraction : float
        eps [-].
    gauge_pressure_bar : float
        P [bar gauge].
    coefficients : array of 8 floats
        a1..a8.
    """
    return dmsp_force_offset(contraction, coefficients) + gauge_pressure_bar * dmsp_force_gain(
        contraction, coefficients)


@register_jitable
def dmsp_pressure_for_force(force, contraction, coefficients):
    """Closed-form inverse of eq. (1): the gauge pressure giving `force` at `contraction`.

    ``P = (F - F0(eps)) / F1(eps)`` (models.md C.2), exact because eq. (1) is affine
    in P. Not clipped: the caller limits it to its supply range.

    Parameters
    ----------
    force : float
        Required static force [N].
    contraction : float
        eps [-], with F1(eps) > 0 (eps < 0.256 for Table 3).
    coefficients : array of 8 floats
        a1..a8.

    Returns
    -------
    float
        P [bar gauge].
    """
    return (force - dmsp_force_offset(contraction, coefficients)) / dmsp_force_gain(
        contraction, coefficients)


@register_jitable
def dmsp_volume(contraction, rest_length, base_volume, coefficients):
    """DMSP chamber volume consistent with eq. (1) by virtual work (models.md C.2).

    ``V = V_base + l0 1e-5 (a2 eps + a4 eps^2/2 + a6 eps^3/3)``: dV/d eps equals
    l0 dF/dp_gauge, so F0 is the conservative elastic part of the force.

    Parameters
    ----------
    contraction : float
        eps [-].
    rest_length : float
        l0 [m].
    base_volume : float
        Volume at eps = 0 (tube + muscle rest volume) [m^3].
    coefficients : array of 8 floats
        a1..a8.

    Returns
    -------
    float
        Volume [m^3].
    """
    e = contraction
    c = coefficients
    return base_volume + rest_length / PASCAL_PER_BAR * e * (c[1] + e * (c[3] / 2.0 + e * c[5] / 3.0))


@register_jitable
def dmsp_volume_rate(contraction, contraction_rate, rest_length, coefficients):
    """Time derivative of `dmsp_volume` [m^3/s] for a contraction rate [1/s]."""
    return rest_length / PASCAL_PER_BAR * dmsp_force_gain(contraction, coefficients) * contraction_rate


@register_jitable
def dmsp_elastic_energy(contraction, rest_length, coefficients):
    """Potential energy of the elastic force F0: ``-l0 * integral_0^eps F0`` [J].

    F0 pulls (positive) when the muscle is stretched (eps < 0), so this energy is
    what the mechanism stores in the muscle's braid and bladder.
    """
    e = contraction
    c = coefficients
    integral = e * (c[0] + e * (c[2] / 2.0 + e * (c[4] / 3.0 + e * (c[6] / 4.0 + e * c[7] / 5.0))))
    return -rest_length * integral
