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
"""
from __future__ import annotations

import math
from bisect import bisect_right
from typing import Sequence

__all__ = ["SEED001_DUTY_GRID", "SEED001_INLET_ALPHA", "SEED001_EXHAUST_ALPHA", "PressureRegulator"]

#: seed 001 duty grid of the alpha tables, |u| = 0.1 ... 1 (models.md D.2)
SEED001_DUTY_GRID = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
#: seed 001 alpha of the inlet valve for u = +0.1 ... +1 [1/s]
SEED001_INLET_ALPHA = (0.2, 0.4, 0.7, 1.1, 1.3, 1.5, 2.0, 2.2, 2.5, 2.8)
#: seed 001 alpha of the exhaust valve for u = -0.1 ... -1 [1/s]
SEED001_EXHAUST_ALPHA = (-0.3, -0.5, -0.9, -1.4, -1.7, -1.9, -2.6, -2.9, -3.2, -3.6)


def interpolate(x: float, xp: Sequence[float], fp: Sequence[float]) -> float:
    """``numpy.interp(x, xp, fp)`` for one float `x`, in Python floats, bit for bit.

    `xp` strictly increasing; below ``xp[0]`` gives ``fp[0]``, from ``xp[-1]`` on
    ``fp[-1]``; inside, the segment's slope times the offset plus its start value, the
    same operations in the same order as numpy (no call into numpy per sample).
    """
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect_right(xp, x) - 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if value != value:  # numpy's fallback for a non-finite slope
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if value != value and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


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
        self.k_inner = float(k_inner)
        self.inlet_beta = float(inlet_beta)
        self.exhaust_beta = float(exhaust_beta)
        self.supply_pressure = float(supply_pressure)
        self.atmospheric_pressure = float(atmospheric_pressure)
        self.supply_absolute = self.supply_pressure + self.atmospheric_pressure
        self.minimum_duty = float(valve_dead_time) / float(pwm_period)
        self.tolerance_band = float(tolerance_band)
        # tables through the origin, as magnitudes: |u| = [0, grid], |alpha| = [0, table]
        self._duty = [0.0] + grid
        self._inlet = [0.0] + inlet
        self._exhaust = [0.0] + exhaust

    # ------------------------------------------------------------------ eq. (30)
    def _upstream(self, inflating: bool, pressure: float):
        """(p_up [bar a], exp(-beta p_r)) of eq. (30) at gauge pressure `pressure` [bar]."""
        absolute = pressure + self.atmospheric_pressure
        if inflating:
            return self.supply_absolute, math.exp(-self.inlet_beta * absolute / self.supply_absolute)
        return absolute, math.exp(-self.exhaust_beta * self.atmospheric_pressure / absolute)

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
        inflating = duty >= 0.0
        table = self._inlet if inflating else self._exhaust
        alpha = interpolate(abs(duty), self._duty, table)
        upstream, decay = self._upstream(inflating, pressure)
        return (alpha if inflating else -alpha) * upstream * decay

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
        inflating = rate >= 0.0
        upstream, decay = self._upstream(inflating, pressure)
        alpha_required = abs(rate) / (upstream * decay)
        table = self._inlet if inflating else self._exhaust
        if alpha_required >= table[-1]:
            magnitude = self._duty[-1]
        else:
            magnitude = interpolate(alpha_required, table, self._duty)
        return magnitude if inflating else -magnitude

    # ------------------------------------------------------------------ eqs. (28), (31), (32)
    def required_rate(self, reference: float, pressure: float, reference_rate: float) -> float:
        """P_req = reference_rate + k_inner (p_ref - p) [bar/s] (eq. 28 plus the rate feed-forward)."""
        return reference_rate + self.k_inner * (reference - pressure)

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
        if abs(reference - pressure) <= self.tolerance_band:  # eq. (32)
            return 0.0, 0.0
        # `required_rate`, `duty_for_rate` and `_upstream` inlined: the same operations, once per sample
        rate = reference_rate + self.k_inner * (reference - pressure)
        inflating = rate >= 0.0
        absolute = pressure + self.atmospheric_pressure
        if inflating:
            upstream, decay = self.supply_absolute, math.exp(-self.inlet_beta * absolute / self.supply_absolute)
            table = self._inlet
        else:
            upstream, decay = absolute, math.exp(-self.exhaust_beta * self.atmospheric_pressure / absolute)
            table = self._exhaust
        alpha_required = abs(rate) / (upstream * decay)
        if alpha_required >= table[-1]:
            magnitude = self._duty[-1]
        else:
            magnitude = interpolate(alpha_required, table, self._duty)
        duty = magnitude if inflating else -magnitude
        magnitude = abs(duty)
        if magnitude == 0.0:
            return 0.0, 0.0
        magnitude = min(1.0, max(magnitude, self.minimum_duty))  # eq. (31)
        return (magnitude, 0.0) if duty > 0.0 else (0.0, magnitude)

