"""Truths of the shared pneumatics, muscle and friction formulas (fmus/common)."""
import math

import numpy as np
import pytest

from fmus.common import pam, pneumatics
from fmus.common.friction import end_stop_torque, smooth_friction

B = 0.3
R_LAM = 0.995
P_ATM = pneumatics.ATMOSPHERIC_PRESSURE
MAS_A, MAS_B = 2.4e-3, 1.35e-3   # models.md B.3
C3 = pam.TABLE3_COEFFICIENTS


def test_flow_function_is_choked_below_critical_ratio_and_zero_at_equal_pressure():
    for r in np.linspace(0.0, B, 7):
        assert pneumatics.flow_function(r, B, R_LAM) == 1.0
    assert pneumatics.flow_function(1.0, B, R_LAM) == 0.0
    r = np.linspace(0.0, 1.0, 2001)
    psi = np.array([pneumatics.flow_function(x, B, R_LAM) for x in r])
    assert np.all(np.diff(psi) <= 0.0)


def test_flow_function_laminar_tail_joins_the_ellipse_continuously():
    below = pneumatics.flow_function(R_LAM * (1 - 1e-13), B, R_LAM)
    at = pneumatics.flow_function(R_LAM, B, R_LAM)
    ellipse = math.sqrt(1.0 - ((R_LAM - B) / (1.0 - B)) ** 2)
    assert at == pytest.approx(ellipse, rel=1e-15)
    assert below == pytest.approx(at, rel=1e-9)
    # linear in (1 - r) on the tail
    assert pneumatics.flow_function(0.9975, B, R_LAM) == pytest.approx(0.5 * at, rel=1e-12)


def test_orifice_flow_is_antisymmetric_and_follows_the_pressure_difference():
    rng = np.random.default_rng(3)
    for pa, pb in rng.uniform(1e5, 7e5, size=(50, 2)):
        forward = pneumatics.orifice_mass_flow(2e-9, pa, pb, B, R_LAM)
        assert forward == -pneumatics.orifice_mass_flow(2e-9, pb, pa, B, R_LAM)
        assert math.copysign(1.0, forward) == math.copysign(1.0, pa - pb)
    assert pneumatics.orifice_mass_flow(2e-9, 4e5, 4e5, B, R_LAM) == 0.0


def test_choked_orifice_flow_is_c_rho0_p_upstream():
    # ISO 6358: below the critical ratio mdot = C rho0 p1, independent of p2
    for p_down in (0.5e5, 1.0e5, 1.8e5):
        assert pneumatics.orifice_mass_flow(1e-9, 6e5, p_down, B, R_LAM) == pytest.approx(
            1e-9 * pneumatics.REFERENCE_DENSITY * 6e5, rel=1e-15)


def test_series_conductance_limits():
    assert pneumatics.series_conductance(3e-9, 3e-9) == pytest.approx(3e-9 / math.sqrt(2), rel=1e-15)
    assert pneumatics.series_conductance(3e-9, 1e3) == pytest.approx(3e-9, rel=1e-12)
    assert pneumatics.series_conductance(0.0, 3e-9) == 0.0
    c1, c2 = 2e-9, 5e-9
    # 1/C^2 add up for restrictions in series
    assert pneumatics.series_conductance(c1, c2) ** -2 == pytest.approx(c1 ** -2 + c2 ** -2, rel=1e-14)


def test_closed_chamber_pressure_rate_keeps_p_v_to_the_n_constant():
    # d(p V^n)/dt = V^n (dp/dt + n p V'/V) = 0 for mdot = 0
    p, v, v_rate, n = 3.3e5, 2.1e-5, -4e-6, 1.2
    dp = pneumatics.chamber_pressure_rate(p, v, v_rate, 0.0, n)
    assert dp + n * p * v_rate / v == pytest.approx(0.0, abs=1e-9)


def test_isothermal_chamber_pressure_rate_is_mass_balance():
    # n = 1: d(pV)/dt = R T mdot
    p, v, v_rate, mdot = 2e5, 1e-5, 3e-6, 1e-5
    dp = pneumatics.chamber_pressure_rate(p, v, v_rate, mdot, 1.0)
    assert dp * v + p * v_rate == pytest.approx(
        pneumatics.GAS_CONSTANT * pneumatics.GAS_TEMPERATURE * mdot, rel=1e-14)


def test_mas10_force_is_630_newton_at_rest_length_and_6_bar():
    # models.md F B1
    assert pam.mas_force(6e5, 0.0, MAS_A, MAS_B) == pytest.approx(630.0, abs=1e-9)
    assert pam.mas_force(6e5, 0.25, MAS_A, MAS_B) == pytest.approx(0.0, abs=1e-9)
    rng = np.random.default_rng(4)
    for p_gauge, eps in zip(rng.uniform(-1e5, 7e5, 200), rng.uniform(-0.1, 0.4, 200)):
        assert pam.mas_force(p_gauge, eps, MAS_A, MAS_B) >= 0.0


def test_mas10_volume_is_consistent_with_force_by_virtual_work():
    # dV/d eps = L0 F / p_g wherever the muscle is taut
    length, base = 0.22, 25e-6
    for eps in np.linspace(-0.05, 0.24, 12):
        h = 1e-6
        slope = (pam.mas_volume(eps + h, length, MAS_A, MAS_B, base)
                 - pam.mas_volume(eps - h, length, MAS_A, MAS_B, base)) / (2 * h)
        assert slope == pytest.approx(length * pam.mas_force(1.0, eps, MAS_A, MAS_B), rel=1e-7)
        assert pam.mas_volume_rate(eps, 0.7, length, MAS_A, MAS_B) == pytest.approx(0.7 * slope, rel=1e-7)
    assert pam.mas_volume(0.0, length, MAS_A, MAS_B, base) == base


def test_dmsp_pressure_for_force_inverts_eq1_exactly():
    # models.md F C5
    rng = np.random.default_rng(5)
    for force, eps in zip(rng.uniform(1.0, 150.0, 500), rng.uniform(0.0, 0.22, 500)):
        pressure = pam.dmsp_pressure_for_force(force, eps, C3)
        assert abs(pam.dmsp_static_force(eps, pressure, C3) - force) <= 1e-9


def test_dmsp_table3_check_values():
    # models.md C.2: F(0, 6 bar) = 163 N; F0 < 0 for 0.00056 < eps < 0.226; 3.0 bar for a
    # load-free 10 % contraction
    assert pam.dmsp_static_force(0.0, 6.0, C3) == pytest.approx(163.37, abs=0.01)
    assert pam.dmsp_force_offset(0.0005, C3) > 0.0 > pam.dmsp_force_offset(0.0006, C3)
    assert pam.dmsp_force_offset(0.225, C3) < 0.0 < pam.dmsp_force_offset(0.227, C3)
    assert pam.dmsp_pressure_for_force(0.0, 0.10, C3) == pytest.approx(3.0, abs=0.05)


def test_dmsp_volume_is_consistent_with_force_by_virtual_work():
    # dV/d eps = l0 dF/dp_gauge = l0 1e-5 F1(eps)
    rest, base = 0.1, 5e-6
    for eps in np.linspace(-0.02, 0.22, 9):
        h = 1e-6
        slope = (pam.dmsp_volume(eps + h, rest, base, C3) - pam.dmsp_volume(eps - h, rest, base, C3)) / (2 * h)
        d_force_d_pa = (pam.dmsp_static_force(eps, 1.0, C3) - pam.dmsp_static_force(eps, 0.0, C3)) / 1e5
        assert slope == pytest.approx(rest * d_force_d_pa, rel=1e-7)
        assert pam.dmsp_volume_rate(eps, -1.3, rest, C3) == pytest.approx(-1.3 * slope, rel=1e-7)


def test_dmsp_elastic_energy_is_the_potential_of_the_force_offset():
    # the muscle length shortens by l0 d eps, so F0 = -dU/d(l0 eps)
    rest = 0.1
    for eps in np.linspace(-0.02, 0.22, 9):
        h = 1e-6
        d_energy = (pam.dmsp_elastic_energy(eps + h, rest, C3) - pam.dmsp_elastic_energy(eps - h, rest, C3)) / (2 * h)
        assert -d_energy / rest == pytest.approx(pam.dmsp_force_offset(eps, C3), rel=1e-6, abs=1e-6)


def test_smooth_friction_is_odd_and_reaches_coulomb_level():
    assert smooth_friction(0.0, 0.3, 0.05, 0.05) == 0.0
    assert smooth_friction(-2.0, 0.3, 0.05, 0.05) == -smooth_friction(2.0, 0.3, 0.05, 0.05)
    assert smooth_friction(10.0, 0.0, 0.05, 0.05) == pytest.approx(0.05, rel=1e-12)
    assert smooth_friction(1.0, 0.3, 0.0, 0.05) == pytest.approx(0.3)


def test_end_stop_pushes_back_outside_the_range_only():
    k, c, w = 50.0, 0.5, 0.01
    assert end_stop_torque(0.5, 3.0, 0.0, 1.0, k, c, w) == 0.0
    assert end_stop_torque(1.05, 0.0, 0.0, 1.0, k, c, w) == pytest.approx(-k * (0.05 - w / 2))
    assert end_stop_torque(-0.05, 0.0, 0.0, 1.0, k, c, w) == pytest.approx(k * (0.05 - w / 2))
    # never pulls, even when leaving the stop fast
    assert end_stop_torque(1.001, -50.0, 0.0, 1.0, k, c, w) == 0.0
    # sharp law of models.md C.3 with zero transition
    assert end_stop_torque(1.05, 0.2, 0.0, 1.0, k, c, 0.0) == pytest.approx(-(k * 0.05 + c * 0.2))


def test_end_stop_torque_and_stiffness_are_continuous_at_contact():
    k, c, w = 500.0, 5.0, 0.02
    eps = 1e-9
    for edge in (w, 0.0):
        left = end_stop_torque(1.0 + edge - eps, 0.0, -1.0, 1.0, k, c, w)
        right = end_stop_torque(1.0 + edge + eps, 0.0, -1.0, 1.0, k, c, w)
        # no jump: the change across 2 eps is what the slope k explains
        assert abs(left - right) <= 2 * eps * k * (1 + 1e-6)
    slope_below = (end_stop_torque(1.0 + w - 1e-6, 0.0, -1.0, 1.0, k, c, w)
                   - end_stop_torque(1.0 + w - 2e-6, 0.0, -1.0, 1.0, k, c, w)) / 1e-6
    assert slope_below == pytest.approx(-k, rel=1e-3)
