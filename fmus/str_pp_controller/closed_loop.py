"""Closed-loop simulation of the STR-PP core on a discrete plant (models.md A.9), no FMI.

For tests and reports: the reference signals of A.9, the measurement noise of A.9
(Simulink-style band-limited white noise through ``0.2/(5 s^2 + 10 s + 1)``), and a
sample-by-sample loop of `StrPpController` on a strictly proper discrete plant
given as a python-control system whose input is the valve voltage deviation [V] and
whose output is the joint angle [deg] (e.g. the ZOH image of a seed 000 Fig. 9 TF).
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.signal

from fmus.str_pp_controller.str_pp import StrPpController

REFERENCE_KINDS = ("ramp", "sine", "saw", "step")

# models.md A.9: coloured measurement noise filter [deg per unit of white noise]
NOISE_FILTER = control.tf([0.2], [5.0, 10.0, 1.0])


def reference_signal(kind: str, time, amplitude: float = 4.0) -> np.ndarray:
    """Reference angle of models.md A.9 [deg] at the instants `time` [s].

    - ``ramp``: trapezoid, 0 -> amplitude over 1-5 s, hold, back to 0 over 10-14 s, hold;
    - ``sine``: ``amplitude * sin(0.2 pi t)``;
    - ``saw``: ``amplitude * sawtooth(2 pi t / 5 s)``, rising from -amplitude to
      +amplitude, then a jump of 2 amplitude every 5 s;
    - ``step``: square wave 0 / amplitude with a 5 s half-period, 0 first (rising at 5 s, 15 s).
    """
    t = np.asarray(time, dtype=float)
    if kind == "ramp":
        return amplitude * np.interp(t, [0.0, 1.0, 5.0, 10.0, 14.0], [0.0, 0.0, 1.0, 1.0, 0.0])
    if kind == "sine":
        return amplitude * np.sin(0.2 * np.pi * t)
    if kind == "saw":
        return amplitude * scipy.signal.sawtooth(2.0 * np.pi * t / 5.0)
    if kind == "step":
        return amplitude * (np.floor(t / 5.0) % 2.0)
    raise ValueError(f"kind must be one of {REFERENCE_KINDS}, got {kind!r}")


def measurement_noise(n_samples: int, sample_time: float, noise_power: float = 0.1, seed: int = 0) -> np.ndarray:
    """Coloured angle noise of models.md A.9 [deg], one value per sample.

    Simulink's band-limited white noise holds Gaussian samples of variance
    ``noise_power / sample_time`` for one sample each; through the filter
    ``0.2/(5 s^2 + 10 s + 1)`` (starting at rest) its ZOH discretisation is exact.
    """
    if noise_power < 0.0:
        raise ValueError(f"noise_power must be >= 0, got {noise_power!r}")
    white = np.random.default_rng(seed).normal(0.0, np.sqrt(noise_power / sample_time), n_samples)
    discrete = control.sample_system(NOISE_FILTER, sample_time, "zoh")
    numerator = np.ravel(discrete.num[0][0])
    denominator = np.ravel(discrete.den[0][0])
    return scipy.signal.lfilter(numerator, denominator, white)


@dataclass(frozen=True)
class ClosedLoopRun:
    """Sampled signals of one closed-loop run; row k is sample k at ``time[k]``.

    ``angle`` is the plant output (true angle), ``measured`` = angle + noise is what
    the controller saw. ``estimates`` columns are a1, a2, b1, b2; ``design`` columns
    are q0', q2', beta, gamma.
    """

    time: np.ndarray  # [s]
    reference: np.ndarray  # [deg]
    angle: np.ndarray  # [deg]
    measured: np.ndarray  # [deg]
    voltage: np.ndarray  # [V]
    estimates: np.ndarray  # (n, 4)
    design: np.ndarray  # (n, 4)
    design_held: np.ndarray  # bool
    saturated: np.ndarray  # bool: voltage at a limit

    @property
    def saturated_fraction(self) -> float:
        """Fraction of samples whose valve voltage sits at a limit [-]."""
        return float(np.mean(self.saturated))

    def parameter_rms_deviation(self, true_theta) -> float:
        """RMS over all samples and the 4 parameters of ``estimates - true_theta``."""
        return float(np.sqrt(np.mean((self.estimates - np.asarray(true_theta, dtype=float)) ** 2)))


def simulate_closed_loop(controller: StrPpController, plant, reference, noise=None) -> ClosedLoopRun:
    """Run `controller` against `plant` for ``len(reference)`` samples.

    Parameters
    ----------
    controller : StrPpController
        Used as is (not reset); its state advances.
    plant : control.TransferFunction or control.StateSpace
        Discrete, SISO, strictly proper, ``dt`` equal to the controller's sample time;
        input voltage deviation [V], output angle [deg], starting at rest.
    reference : array_like
        Reference angle per sample [deg].
    noise : array_like, optional
        Added to the plant output before the controller sees it [deg].

    Returns
    -------
    ClosedLoopRun
    """
    system = control.ss(plant)
    if not (system.isdtime(strict=True) and np.isclose(system.dt, controller.sample_time, rtol=1e-12, atol=0.0)):
        raise ValueError(f"plant must be discrete with dt = sample_time {controller.sample_time}, got dt = {system.dt}")
    if system.ninputs != 1 or system.noutputs != 1:
        raise ValueError("plant must be SISO")
    if np.any(system.D != 0.0):
        raise ValueError("plant must be strictly proper (D = 0): the output cannot depend on this sample's input")
    A, B, C = np.asarray(system.A), np.asarray(system.B)[:, 0], np.asarray(system.C)[0]
    w = np.asarray(reference, dtype=float)
    n = w.size
    v = np.zeros(n) if noise is None else np.asarray(noise, dtype=float)
    if v.shape != w.shape:
        raise ValueError(f"noise must have the shape of reference {w.shape}, got {v.shape}")

    x = np.zeros(A.shape[0])
    angle = np.empty(n)
    voltage = np.empty(n)
    estimates = np.empty((n, 4))
    design = np.empty((n, 4))
    held = np.empty(n, dtype=bool)
    for k in range(n):
        angle[k] = C @ x
        voltage[k] = controller.step(w[k], angle[k] + v[k])
        out = controller.outputs
        estimates[k] = (out.a1, out.a2, out.b1, out.b2)
        design[k] = (out.q0, out.q2, out.beta, out.gamma)
        held[k] = out.design_held
        x = A @ x + B * (voltage[k] - controller.voltage_centre)  # ZOH over one sample
    saturated = (voltage <= controller.voltage_min) | (voltage >= controller.voltage_max)
    return ClosedLoopRun(
        time=np.arange(n) * controller.sample_time,
        reference=w,
        angle=angle,
        measured=angle + v,
        voltage=voltage,
        estimates=estimates,
        design=design,
        design_held=held,
        saturated=saturated,
    )
