"""Closed-loop run of the STR-PP core against a plant core, sample by sample, no FMI.

For tests and reports (models.md A.9). The plant is any object with the interface of
the link model core (`fmus.pam_plant.link_model.LinkModel`): ``angle_deg`` (the
measured angle now, [deg]) and ``step(dt, voltage) -> angle_deg`` (hold the valve
voltage [V] for `dt` [s]). This module does not import the plant, so the controller
package stays free of the plant's model.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmus.str_pp_controller.str_pp import StrPpController


@dataclass(frozen=True)
class ClosedLoopRun:
    """Sampled signals of one closed-loop run; row k is sample k at ``time[k]``.

    ``measured`` is the angle the controller read at sample k (plant output, including
    any measurement noise of the plant), ``voltage`` the valve voltage it applied from
    k to k + 1. ``estimates`` columns are a1, a2, b1, b2 after the RLS update at k;
    ``design`` columns are the q0', q2', beta, gamma in force at k.
    """

    time: np.ndarray  # [s]
    reference: np.ndarray  # [deg]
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


def simulate_closed_loop(controller: StrPpController, plant, reference) -> ClosedLoopRun:
    """Run `controller` against `plant` for ``len(reference)`` samples of its sample time.

    Parameters
    ----------
    controller : StrPpController
        Used as is (not reset); its state advances.
    plant : object
        ``angle_deg`` and ``step(dt, voltage) -> angle_deg`` as `LinkModel`; its state advances.
    reference : array_like
        Reference angle per sample [deg].

    Returns
    -------
    ClosedLoopRun
    """
    w = np.asarray(reference, dtype=float)
    n = w.size
    ts = controller.sample_time
    measured = np.empty(n)
    voltage = np.empty(n)
    estimates = np.empty((n, 4))
    design = np.empty((n, 4))
    held = np.empty(n, dtype=bool)
    angle = plant.angle_deg
    for k in range(n):
        measured[k] = angle
        voltage[k] = controller.step(w[k], angle)
        out = controller.outputs
        estimates[k] = (out.a1, out.a2, out.b1, out.b2)
        design[k] = (out.q0, out.q2, out.beta, out.gamma)
        held[k] = out.design_held
        angle = plant.step(ts, voltage[k])
    saturated = (voltage <= controller.voltage_min) | (voltage >= controller.voltage_max)
    return ClosedLoopRun(
        time=np.arange(n) * ts,
        reference=w,
        measured=measured,
        voltage=voltage,
        estimates=estimates,
        design=design,
        design_held=held,
        saturated=saturated,
    )
