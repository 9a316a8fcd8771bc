"""Inner pressure loop of the seed-001 cascade: alpha-beta valve model and PWM duties (no FMI).

Seed 001 Sec. 3.3, eqs. (28)-(32), as reconstructed in models.md D.2. Pressures are in
**bar** here (the paper's unit), gauge unless a name says ``absolute``.

The controller's model of an on/off valve pair is eq. (30): at duty u (u > 0 inflates
through the inlet valve, u < 0 deflates through the exhaust valve)

    p_dot = alpha(u) * p_up * exp(-beta * p_r)                                  (30)

with, inflating, ``p_up = p_supply,abs`` and ``p_r = p_abs / p_supply,abs``; deflating,
``p_up = p_abs`` and ``p_r = p_atm / p_abs``. alpha(u) is a table over the duty grid
(piecewise linear, through alpha(0) = 0). The regulator inverts it: from a required
rate ``P_req`` it finds alpha_req and the duty u of that alpha, then applies the valve
dead time (31) and the tolerance band (32) and selects one valve (never both).

The formulas are compiled (`fmus.pd_ff_pwm.cascade_kernel`, which the cascade's sample
calls directly); `PressureRegulator` checks the parameters and holds them as the kernel's
regulator vector.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from fmus.common.jit_cache import load_kernel

__all__ = ["SEED001_DUTY_GRID", "SEED001_INLET_ALPHA", "SEED001_EXHAUST_ALPHA", "PressureRegulator", "interpolate"]

_kernel = load_kernel("fmus.pd_ff_pwm.cascade_kernel")
#: ``numpy.interp`` for one float, bit for bit, on float64 arrays (the regulator's table lookup)
interpolate = _kernel.interpolate

#: seed 001 duty grid of the alpha tables, |u| = 0.1 ... 1 (models.md D.2)
SEED001_DUTY_GRID = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
#: seed 001 alpha of the inlet valve for u = +0.1 ... +1 [1/s]
SEED001_INLET_ALPHA = (0.2, 0.4, 0.7, 1.1, 1.3, 1.5, 2.0, 2.2, 2.5, 2.8)
#: seed 001 alpha of the exhaust valve for u = -0.1 ... -1 [1/s]
SEED001_EXHAUST_ALPHA = (-0.3, -0.5, -0.9, -1.4, -1.7, -1.9, -2.6, -2.9, -3.2, -3.6)


def _check_table(name: str, values: Sequence[float], sign: float) -> list:
    values = [float(v) for v in values]
    if any(not math.isfinite(v) for v in values):
        raise ValueError(f"parameter {name!r} has a non-finite entry: {values}")
    magnitudes = [sign * v for v in values]
    if magnitudes[0] <= 0.0 or any(b <= a for a, b in zip(magnitudes, magnitudes[1:])):
        word = "increase" if sign > 0 else "decrease"
        bound = "positive" if sign > 0 else "negative"
        raise ValueError(f"parameter {name!r} must be {bound} and strictly {word}, got {values}")
    return magnitudes


class PressureRegulator:
    """Inner-loop pressure regulator of one PAM (seed 001 eqs. 28-32, models.md D.2).

    Parameters
    ----------
    k_inner : float
        Proportional gain of eq. (28) [1/s]: ``P_req = k_inner (p_ref - p)`` (+ rate feed-forward).
    duty_grid : sequence of float
        Duty magnitudes |u| of the tables, strictly increasing in (0, 1] [-].
    inlet_alpha, exhaust_alpha : sequence of float
        alpha(u) of eq. (30) on `duty_grid` for the inlet (> 0, increasing) and the
        exhaust valve (< 0, decreasing) [1/s].
    inlet_beta, exhaust_beta : float
        beta of eq. (30), inflation 1.92 and deflation 1.8 in seed 001 [-].
    supply_pressure : float
        Gauge supply pressure [bar].
    atmospheric_pressure : float
        Absolute ambient pressure [bar].
    valve_dead_time, pwm_period : float
        Valve dead time td and PWM period T [s]: a nonzero duty is at least td/T (31).
    tolerance_band : float
        delta of eq. (32) [bar]: valves closed while |p_ref - p| <= delta.

    Raises
    ------
    ValueError
        A parameter out of range, named in the message.
    """

    def __init__(self, k_inner: float, duty_grid: Sequence[float], inlet_alpha: Sequence[float],
                 exhaust_alpha: Sequence[float], inlet_beta: float, exhaust_beta: float,
                 supply_pressure: float, atmospheric_pressure: float, valve_dead_time: float,
                 pwm_period: float, tolerance_band: float) -> None:
        checks = (("k_inner", k_inner, 0.0), ("inlet_beta", inlet_beta, None),
                  ("exhaust_beta", exhaust_beta, None), ("valve_dead_time", valve_dead_time, 0.0),
                  ("tolerance_band", tolerance_band, 0.0))
        for name, value, minimum in checks:
            if not math.isfinite(value) or (minimum is not None and value < minimum):
                raise ValueError(f"parameter {name!r} must be finite" + (" and >= 0" if minimum is not None else "")
                                 + f", got {value!r}")
        for name, value in (("supply_pressure", supply_pressure), ("atmospheric_pressure", atmospheric_pressure),
                            ("pwm_period", pwm_period)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"parameter {name!r} must be finite and > 0, got {value!r}")
        if valve_dead_time >= pwm_period:
            raise ValueError(f"parameter 'valve_dead_time' = {valve_dead_time!r} s must be shorter than "
                             f"'pwm_period' = {pwm_period!r} s")
        grid = _check_table("duty_grid", duty_grid, 1.0)
        if grid[-1] > 1.0:
            raise ValueError(f"parameter 'duty_grid' must lie in (0, 1], got {list(duty_grid)}")
        inlet = _check_table("inlet_alpha", inlet_alpha, 1.0)
        exhaust = _check_table("exhaust_alpha", exhaust_alpha, -1.0)
        for name, table in (("inlet_alpha", inlet), ("exhaust_alpha", exhaust)):
            if len(table) != len(grid):
                raise ValueError(f"parameter {name!r} needs {len(grid)} entries (one per duty of "
                                 f"'duty_grid'), got {len(table)}")
        k = _kernel
        n = len(grid) + 1  # the tables through the origin, as magnitudes: |u| = [0, grid], |alpha| = [0, table]
        #: the regulator's parameters in the kernel's layout (`cascade_kernel.R_*`)
        self.vector = vector = np.empty(k.R_TABLES + 3 * n)
        vector[k.R_K_INNER] = k_inner
        vector[k.R_ATMOSPHERE] = atmospheric_pressure
        vector[k.R_SUPPLY_ABSOLUTE] = float(supply_pressure) + float(atmospheric_pressure)
        vector[k.R_INLET_BETA] = inlet_beta
        vector[k.R_EXHAUST_BETA] = exhaust_beta
        vector[k.R_MINIMUM_DUTY] = float(valve_dead_time) / float(pwm_period)
        vector[k.R_TOLERANCE_BAND] = tolerance_band
        vector[k.R_TABLE_SIZE] = n
        vector[k.R_TABLES:] = [0.0, *grid, 0.0, *inlet, 0.0, *exhaust]

    # ------------------------------------------------------------------ eq. (30)
    def pressure_rate(self, duty: float, pressure: float) -> float:
        """Pressure rate the valve model predicts at `duty`, eq. (30) [bar/s].

        Parameters
        ----------
        duty : float
            u in [-1, 1]: > 0 inlet, < 0 exhaust [-].
        pressure : float
            Gauge PAM pressure [bar], above vacuum.
        """
        if not -1.0 <= duty <= 1.0:
            raise ValueError(f"duty must lie in [-1, 1], got {duty!r}")
        return _kernel.pressure_rate(self.vector, float(duty), float(pressure))

    def duty_for_rate(self, rate: float, pressure: float) -> float:
        """Inverse of eq. (30): the duty u whose predicted rate is `rate`, clipped to |u| <= 1.

        Parameters
        ----------
        rate : float
            Required pressure rate P_req [bar/s]; >= 0 inflates.
        pressure : float
            Gauge PAM pressure [bar], above vacuum.

        Returns
        -------
        float
            u in [-1, 1], before the dead-time rule (31) [-].
        """
        return _kernel.duty_for_rate(self.vector, float(rate), float(pressure))

    # ------------------------------------------------------------------ eqs. (28), (31), (32)
    def valve_duties(self, reference: float, pressure: float, reference_rate: float):
        """Inlet and exhaust duties for one sample (eqs. 28-32).

        Parameters
        ----------
        reference : float
            p_ref [bar g].
        pressure : float
            Measured p [bar g], above vacuum.
        reference_rate : float
            Rate feed-forward added to eq. (28) [bar/s] (0 for the paper's pure P law).

        Returns
        -------
        tuple of float
            (inlet duty, exhaust duty), each in [0, 1], at most one nonzero; a nonzero
            duty is at least td/T; both zero while |p_ref - p| <= delta.
        """
        return _kernel.valve_duties(self.vector, float(reference), float(pressure), float(reference_rate))
