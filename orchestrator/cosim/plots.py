"""Figures of a run an engineer can read: every axis says its quantity and unit, legends sit
outside the data, duty cycles are drawn as one step trace per valve, and titles are filled
from the parameters the run actually used.

- `tracking_figure`: reference and measured, error, control signals;
- `signals_figure`: one panel per unit, or (``style = "steps"``) one step trace per signal
  with its running mean (a duty cycle: the on-time per PWM period, and its trend);
- `fill_title`: ``{INSTANCE.PARAM}`` in a title replaced by the value the run used.
"""
from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: the quantity a display unit measures, for axis labels
QUANTITIES = {"deg": "angle", "rad": "angle", "deg/s": "angular velocity", "rad/s": "angular velocity",
              "bar": "pressure", "Pa": "pressure", "V": "voltage", "%": "duty cycle", "mm": "position",
              "m": "position", "N.m": "torque", "N": "force", "s": "time", "ms": "time", "1": "value"}
#: where a figure's legend goes: outside the axes, to the right (never over the data)
LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
WIDTH = 10.0  # figure width [in]: room for the legends beside the axes


def axis_label(signals, quantity: str | None = None) -> str:
    """``"angle [deg]"``: the quantity of the signals' common unit (or `quantity`) and the unit."""
    units = sorted({s.shown_unit for s in signals})
    unit = units[0] if len(units) == 1 else ", ".join(units)
    name = quantity or (QUANTITIES.get(unit, "value") if len(units) == 1 else "value")
    return f"{name} [{unit}]" if unit != "1" else f"{name} [-]"


def _quantity_from_names(signals) -> str | None:
    """A quantity all the signals' names share (``pressure`` for ``pam1_pressure_reference``
    and ``pam1_pressure``), or None."""
    words = [set(s.name.rpartition(".")[2].split("_")) for s in signals]
    common = set.intersection(*words) if words else set()
    for quantity in ("pressure", "angle", "voltage", "duty", "velocity", "torque"):
        if quantity in common:
            return {"duty": "duty cycle", "velocity": "angular velocity"}.get(quantity, quantity)
    return None


def tracking_figure(path: Path, title: str, time, reference, measured, controls) -> Path:
    """Three panels: reference and measured, error, control signals (values in display units).

    `reference`, `measured`: (signal, display values); `controls`: list of the same.
    """
    rows = 3 if controls else 2
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(WIDTH, 2.4 * rows), constrained_layout=True)
    (rs, r), (ms, y) = reference, measured
    axes[0].plot(time, r, "k--", lw=1.2, label=f"reference\n({rs.name})")
    axes[0].plot(time, y, "tab:blue", lw=1.2, label=f"measured\n({ms.name})")
    axes[0].set_ylabel(axis_label([ms], _quantity_from_names([ms])))
    axes[0].legend(**LEGEND)
    axes[0].set_title(title)
    axes[1].plot(time, r - y, "tab:red", lw=1.0, label="reference - measured")
    axes[1].set_ylabel(f"error [{ms.shown_unit}]")
    axes[1].legend(**LEGEND)
    if controls:
        for cs, c in controls:
            axes[2].plot(time, c, lw=1.0, label=cs.name)
        signals = [cs for cs, _ in controls]
        axes[2].set_ylabel("control: " + axis_label(signals, _quantity_from_names(signals)))
        axes[2].legend(**LEGEND)
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def signals_figure(path: Path, title: str, time, series, style: str = "lines") -> Path:
    """Every (signal, display values) of `series`: one panel per unit (``"lines"``), or one
    panel per signal drawn as a filled step trace (``"steps"``: a duty cycle held over each
    PWM period, so the on-time per period reads off directly)."""
    if style == "steps":
        groups = [[item] for item in series]
    else:
        units: dict = {}
        for item in series:
            units.setdefault(item[0].shown_unit, []).append(item)
        groups = list(units.values())
    fig, axes = plt.subplots(len(groups), 1, sharex=True, figsize=(WIDTH, (1.5 if style == "steps" else 2.4)
                                                                   * len(groups) + 0.6),
                             constrained_layout=True, squeeze=False)
    for group, ax in zip(groups, axes[:, 0]):
        for signal, values in group:
            if style == "steps":
                ax.fill_between(time, values, step="post", alpha=0.3, lw=0, label=f"{signal.name}\n(held per step)")
                mean = running_mean(time, values, MEAN_WINDOW_S)
                ax.plot(time, mean, "k", lw=1.0, label=f"mean over {MEAN_WINDOW_S:g} s")
            else:
                ax.plot(time, values, lw=1.0, label=signal.name)
        signals = [s for s, _ in group]
        ax.set_ylabel(axis_label(signals, _quantity_from_names(signals)), fontsize=8 if style == "steps" else None)
        ax.legend(**LEGEND)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time [s]")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: window of the running mean drawn over a step trace [s] (several PWM periods)
MEAN_WINDOW_S = 0.25


def running_mean(time, values, window_s: float) -> np.ndarray:
    """Centred running mean of `values` over `window_s` [s] of samples (`time` equally spaced)."""
    values = np.asarray(values, float)
    if values.size < 2:
        return values
    n = max(1, min(values.size, int(round(window_s / (time[1] - time[0])))))
    return np.convolve(values, np.ones(n) / n, mode="same")


_PLACEHOLDER = re.compile(r"\{([A-Za-z_][\w-]*)\.(\w+)\}")


def fill_title(title: str, system) -> str:
    """`title` with each ``{INSTANCE.PARAM}`` replaced by the value the run used (the
    scenario's, after --set/--params); ``?`` for a parameter left at the FMU's default."""
    def value(match):
        component = system.components.get(match.group(1))
        found = component.parameters.get(match.group(2)) if component else None
        return "?" if found is None else f"{found:g}" if isinstance(found, float) else str(found)

    return _PLACEHOLDER.sub(value, title)


def display(signal, values) -> np.ndarray:
    return np.asarray(values) * signal.display_factor
