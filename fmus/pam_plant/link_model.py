"""Seed-000 linear link model: the Simulink plant of Fig. 9, without FMI.

Each link of the antagonistic arm is the continuous transfer function from the valve
voltage deviation u = U - 5 V [V] to the joint angle [deg] (models.md A.8):

    link 1:  G1(s) = (154.2 s + 131.1) / (s^2 + 6.337 s + 12.39)
    link 2:  G2(s) = (-104.6 s + 433.2) / (s^2 + 9.846 s + 41.49)

plus the optional measurement noise of Fig. 9: band-limited white noise (power
`noise_power`, sample time `noise_sample_time`, as Simulink's block: a held Gaussian
sample of variance power / sample time) through 0.2 / (5 s^2 + 10 s + 1), added to the
angle. Both paths are integrated exactly: the input is held over each step (ZOH) and the
noise sample is held over its own sample period, so the result is exact for any step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from fmus.common.time_grid import quantise_time

#: Fig. 9 transfer functions: (numerator, denominator) in s, deg/V
LINK_TRANSFER_FUNCTIONS = {
    1: ([154.2, 131.1], [1.0, 6.337, 12.39]),
    2: ([-104.6, 433.2], [1.0, 9.846, 41.49]),
}
#: Fig. 9 measurement-noise filter, deg per unit noise
NOISE_FILTER = ([0.2], [5.0, 10.0, 1.0])


def link_transfer_function(link: int) -> control.TransferFunction:
    """Continuous Fig. 9 transfer function of `link` (1 or 2), deg/V."""
    if link not in LINK_TRANSFER_FUNCTIONS:
        raise ValueError(f"link must be 1 or 2, got {link!r}")
    return control.tf(*LINK_TRANSFER_FUNCTIONS[link])


@dataclass
class LinkModelParameters:
    """Parameters of `LinkModel`.

    Attributes
    ----------
    link : int
        1 or 2: which Fig. 9 transfer function.
    voltage_centre : float
        Valve voltage with zero deviation [V] (5 V, closed centre).
    voltage_min, voltage_max : float
        Valve input range [V]; commands outside are clamped (0-10 V).
    noise_enabled : bool
        Add the Fig. 9 measurement noise.
    noise_power : float
        Band-limited white noise power (Simulink "noise power", 0.1 default) [deg^2 s].
    noise_sample_time : float
        Noise sample time [s].
    noise_seed : int
        Seed of the noise generator (runs are reproducible).
    """

    link: int = 1
    voltage_centre: float = 5.0
    voltage_min: float = 0.0
    voltage_max: float = 10.0
    noise_enabled: bool = False
    noise_power: float = 0.1
    noise_sample_time: float = 0.01
    noise_seed: int = 0

    def validate(self) -> None:
        if self.link not in LINK_TRANSFER_FUNCTIONS:
            raise ValueError(f"link must be 1 or 2, got {self.link!r}")
        if not self.voltage_min < self.voltage_max:
            raise ValueError(f"voltage_min ({self.voltage_min}) must be below voltage_max ({self.voltage_max})")
        if not self.voltage_min <= self.voltage_centre <= self.voltage_max:
            raise ValueError(f"voltage_centre ({self.voltage_centre}) must lie in [voltage_min, voltage_max]")
        if not self.noise_power >= 0.0:
            raise ValueError(f"noise_power must be >= 0, got {self.noise_power!r}")
        if not self.noise_sample_time > 0.0:
            raise ValueError(f"noise_sample_time must be > 0 s, got {self.noise_sample_time!r}")
        if not self.noise_seed >= 0:
            raise ValueError(f"noise_seed must be >= 0, got {self.noise_seed!r}")


class _ZohCache:
    """Exact ZOH discretisations of one continuous state-space system, per step length."""

    def __init__(self, system: control.StateSpace):
        self.system = system
        self._cache: dict = {}

    def matrices(self, dt: float):
        # discretised at the quantised step: the last-bit drift of step lengths between masters
        # (or between noise segments) then gives identical matrices
        key = quantise_time(dt)
        if key not in self._cache:
            discrete = control.sample_system(self.system, key, "zoh")
            self._cache[key] = (np.asarray(discrete.A, float), np.asarray(discrete.B, float)[:, 0])
        return self._cache[key]


class LinkModel:
    """Fig. 9 link plant with optional measurement noise (see module docstring)."""

    def __init__(self, parameters: LinkModelParameters):
        parameters.validate()
        self.parameters = parameters
        plant = control.tf2ss(link_transfer_function(parameters.link))
        noise = control.tf2ss(control.tf(*NOISE_FILTER))
        self._plant = _ZohCache(plant)
        self._noise = _ZohCache(noise)
        self._plant_c = np.asarray(plant.C, float)[0]
        self._noise_c = np.asarray(noise.C, float)[0]
        self._step_given = math.nan  # the last dt given to `step`, its rounding and its ZOH matrices
        self._step_rounded = math.nan
        self._step_matrices = None
        self.reset()

    def reset(self) -> None:
        """Back to rest at the operating point, noise generator re-seeded."""
        self.time = 0.0
        self.plant_state = np.zeros(self._plant_c.size)
        self.noise_state = np.zeros(self._noise_c.size)
        self._rng = np.random.default_rng(self.parameters.noise_seed)
        self.noise_sample = 0.0
        self.noise_sample_index = -1  # index of the held noise sample

    @property
    def angle_deg(self) -> float:
        """Measured joint angle (deviation) [deg]: plant output plus noise."""
        return float(self._plant_c @ self.plant_state + self._noise_c @ self.noise_state)

    def clamp_voltage(self, voltage: float) -> float:
        """Valve command clamped to [voltage_min, voltage_max] [V]; NaN/inf are refused."""
        if not math.isfinite(voltage):
            raise ValueError(f"valve_voltage is not finite: {voltage!r}")
        return min(max(voltage, self.parameters.voltage_min), self.parameters.voltage_max)

    def step(self, dt: float, voltage: float) -> float:
        """Advance by `dt` [s] with `voltage` [V] held; return the angle [deg] at the end."""
        if dt != self._step_given:  # the same step every time in a co-simulation: looked up once
            self._step_given = dt
            self._step_rounded = quantise_time(dt)
            self._step_matrices = self._plant.matrices(dt)
        dt = self._step_rounded
        deviation = self.clamp_voltage(voltage) - self.parameters.voltage_centre
        a, b = self._step_matrices
        self.plant_state = a @ self.plant_state + b * deviation
        if self.parameters.noise_enabled:
            self._advance_noise(dt)
        self.time += dt
        return self.angle_deg

    def _advance_noise(self, dt: float) -> None:
        """Propagate the noise filter over [time, time + dt], split at noise sample instants."""
        ts = self.parameters.noise_sample_time
        scale = np.sqrt(self.parameters.noise_power / ts)
        t, end = self.time, self.time + dt
        while end - t > 1e-12 * max(1.0, end):
            index = int(np.floor(t / ts + 1e-9))
            if index != self.noise_sample_index:
                self.noise_sample_index = index
                self.noise_sample = scale * self._rng.standard_normal()
            segment_end = min(end, (index + 1) * ts)
            a, b = self._noise.matrices(segment_end - t)
            self.noise_state = a @ self.noise_state + b * self.noise_sample
            t = segment_end

    def get_state(self) -> dict:
        """Complete state, JSON-compatible (floats, ints, generator state)."""
        return {
            "time": self.time,
            "plant_state": self.plant_state.tolist(),
            "noise_state": self.noise_state.tolist(),
            "noise_sample": self.noise_sample,
            "noise_sample_index": self.noise_sample_index,
            "rng": self._rng.bit_generator.state,
        }

    def set_state(self, state: dict) -> None:
        self.time = state["time"]
        self.plant_state = np.array(state["plant_state"], float)
        self.noise_state = np.array(state["noise_state"], float)
        self.noise_sample = state["noise_sample"]
        self.noise_sample_index = state["noise_sample_index"]
        self._rng.bit_generator.state = state["rng"]
