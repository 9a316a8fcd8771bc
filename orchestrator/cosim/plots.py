"""Paper-style figures of a run: reference vs measured, error, control signal; extra groups."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def tracking_figure(path: Path, title: str, time, reference, measured, controls) -> Path:
    """Three panels: reference and measured, error, control signals (values in display units).

    `reference`, `measured`: (signal, display values); `controls`: list of the same.
    """
    rows = 3 if controls else 2
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(8, 2.4 * rows), constrained_layout=True)
    (rs, r), (ms, y) = reference, measured
    axes[0].plot(time, r, "k--", lw=1.2, label=f"reference ({rs.name})")
    axes[0].plot(time, y, "tab:blue", lw=1.2, label=f"measured ({ms.name})")
    axes[0].set_ylabel(f"[{ms.shown_unit}]")
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(title)
    axes[1].plot(time, r - y, "tab:red", lw=1.0)
    axes[1].set_ylabel(f"error [{ms.shown_unit}]")
    if controls:
        for cs, c in controls:
            axes[2].plot(time, c, lw=1.0, label=cs.name)
        axes[2].set_ylabel("control")
        axes[2].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def signals_figure(path: Path, title: str, time, series) -> Path:
    """One panel per unit, every (signal, display values) in `series`."""
    units = []
    for signal, _ in series:
        if signal.shown_unit not in units:
            units.append(signal.shown_unit)
    fig, axes = plt.subplots(len(units), 1, sharex=True, figsize=(8, 2.4 * len(units)),
                             constrained_layout=True, squeeze=False)
    for signal, values in series:
        ax = axes[units.index(signal.shown_unit), 0]
        ax.plot(time, values, lw=1.0, label=signal.name)
    for unit, ax in zip(units, axes[:, 0]):
        ax.set_ylabel(f"[{unit}]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time [s]")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def display(signal, values) -> np.ndarray:
    return np.asarray(values) * signal.display_factor
