"""Pneumatic flow and chamber formulas shared by every PAM model (models.md B.2, C.4).

All functions are scalar and `numba.extending.register_jitable`: plain Python when
called from Python, compiled inline when called from a numba kernel. Pressures are
absolute [Pa] unless a name says ``gauge``.

The gas is air at a fixed temperature equal to the ISO 6358 reference temperature,
so the temperature factor sqrt(T0/T1) of the flow law is 1.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable

#: standard atmosphere [Pa] (models.md header)
ATMOSPHERIC_PRESSURE = 101325.0
#: admissible gauge supply pressure of a PAM rig [Pa]: 0.1 to 10 bar g. 10 bar g is the top
#: of a standard compressed-air network and its regulators (the muscles' own ratings, 8 bar
#: for the MAS-10 class and 6 bar for the DMSP-5 class, are not enforced: studies sample
#: above 6 bar); below 0.1 bar g a supply inflates no muscle usefully, and a value meant in
#: bar but given as a bare number (read as Pa) lands there and is refused.
SUPPLY_PRESSURE_MIN = 0.1e5
SUPPLY_PRESSURE_MAX = 10.0e5
#: specific gas constant of air [J/(kg K)]
GAS_CONSTANT = 287.05
#: gas temperature, equal to the ISO 6358 reference temperature [K]
GAS_TEMPERATURE = 293.15
#: air density at ANR reference conditions [kg/m^3] (ISO 6358)
REFERENCE_DENSITY = 1.185


@register_jitable
def flow_function(pressure_ratio, critical_ratio, laminar_ratio):
    """ISO 6358 flow function psi(r) with a linear laminar tail (models.md B.2).

    Parameters
    ----------
    pressure_ratio : float
        r = p_downstream / p_upstream, in [0, 1] [-].
    critical_ratio : float
        Critical pressure ratio b, in (0, 1) [-]; the flow is choked for r <= b.
    laminar_ratio : float
        r_lam in (b, 1) [-]; above it psi falls linearly to 0 at r = 1, which
        removes the infinite slope of the ellipse at r -> 1.

    Returns
    -------
    float
        psi in [0, 1] [-].
    """
    if pressure_ratio <= critical_ratio:
        return 1.0
    if pressure_ratio < laminar_ratio:
        x = (pressure_ratio - critical_ratio) / (1.0 - critical_ratio)
        return math.sqrt(1.0 - x * x)
    x = (laminar_ratio - critical_ratio) / (1.0 - critical_ratio)
    return math.sqrt(1.0 - x * x) * (1.0 - pressure_ratio) / (1.0 - laminar_ratio)


@register_jitable
def orifice_mass_flow(conductance, pressure_a, pressure_b, critical_ratio, laminar_ratio):
    """ISO 6358 mass flow through a restriction from node a to node b (models.md B.2).

    ``mdot = C rho0 p_up psi(p_down/p_up)``, signed by the pressure difference.

    Parameters
    ----------
    conductance : float
        Sonic conductance C >= 0 [m^3/(s Pa)].
    pressure_a, pressure_b : float
        Absolute pressures of the two nodes [Pa], > 0.
    critical_ratio, laminar_ratio : float
        b and r_lam of `flow_function` [-].

    Returns
    -------
    float
        Mass flow from a to b [kg/s]; negative when it flows from b to a.
    """
    if pressure_a >= pressure_b:
        return conductance * REFERENCE_DENSITY * pressure_a * flow_function(
            pressure_b / pressure_a, critical_ratio, laminar_ratio)
    return -conductance * REFERENCE_DENSITY * pressure_b * flow_function(
        pressure_a / pressure_b, critical_ratio, laminar_ratio)


@register_jitable
def series_conductance(conductance_1, conductance_2):
    """Sonic conductance of two restrictions in series, e.g. valve edge and tubing.

    ``C_eff = C1 C2 / sqrt(C1^2 + C2^2)`` (models.md B.2).

    Parameters
    ----------
    conductance_1, conductance_2 : float
        Sonic conductances >= 0 [m^3/(s Pa)].

    Returns
    -------
    float
        Equivalent sonic conductance [m^3/(s Pa)]; 0 if either is 0.
    """
    if conductance_1 <= 0.0 or conductance_2 <= 0.0:
        return 0.0
    return conductance_1 * conductance_2 / math.sqrt(
        conductance_1 * conductance_1 + conductance_2 * conductance_2)


@register_jitable
def chamber_pressure_rate(p, volume, volume_rate, mass_flow, polytropic_index):
    """Rate of change of chamber pressure.

    ``dp/dt = (n/V) (R T mdot - p dV/dt)`` (models.md B.2, C.4).

    Parameters
    ----------
    p : float
        Absolute chamber pressure [Pa].
    volume, volume_rate : float
        Chamber volume [m^3] and its time derivative [m^3/s].
    mass_flow : float
        Net mass flow into the chamber [kg/s].
    polytropic_index : float
        n in p V^n = const [-]; 1 isothermal, 1.4 adiabatic.

    Returns
    -------
    float
        dp/dt [Pa/s].
    """
    return polytropic_index / volume * (
        GAS_CONSTANT * GAS_TEMPERATURE * mass_flow - p * volume_rate)


@register_jitable
def chamber_gas_energy(p, volume, polytropic_index, atmospheric_pressure):
    """Energy stored in a polytropic chamber, including the work against the atmosphere.

    ``E = p V / (n - 1) + p_atm V`` (models.md B.2): with closed valves its rate is
    ``-(p - p_atm) dV/dt``, the power the gas delivers to the mechanism.

    Parameters
    ----------
    p : float
        Absolute chamber pressure [Pa].
    volume : float
        Chamber volume [m^3].
    polytropic_index : float
        n > 1 [-].
    atmospheric_pressure : float
        Absolute ambient pressure [Pa].

    Returns
    -------
    float
        Energy [J].
    """
    return p * volume / (polytropic_index - 1.0) + atmospheric_pressure * volume
