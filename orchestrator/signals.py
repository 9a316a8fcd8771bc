"""`Signal`: one Real signal the master exchanges, with its SI unit and the unit results
and plots show it in; and the display units for signals that carry no unit definitions of
their own (HIL schemas). FMUs declare theirs in ``<UnitDefinitions>``, which
`orchestrator.cosim.fmu_slave` reads."""
from __future__ import annotations

import math
from dataclasses import dataclass

#: SI unit -> (default display unit, factor): display value = factor * SI value
DISPLAY = {
    "rad": ("deg", 180.0 / math.pi),
    "rad/s": ("deg/s", 180.0 / math.pi),
    "rad/s2": ("deg/s2", 180.0 / math.pi),
    "Pa": ("bar", 1e-5),
    "Pa/s": ("bar/s", 1e-5),
}


def default_display(unit: str) -> tuple[str, float]:
    """(display unit, factor) for an SI unit; the unit itself and 1 if it has none."""
    return DISPLAY.get(unit, ("", 1.0))


@dataclass(frozen=True)
class Signal:
    """One Real input or output of a slave.

    Attributes
    ----------
    name : str
        Variable name, e.g. ``joint1_angle``.
    unit : str
        SI unit on the wire, e.g. ``rad``, ``Pa``, ``V``, ``1``.
    display_unit : str
        Unit used in results and plots, e.g. ``deg``, ``bar`` (equal to `unit` if none).
    description : str
        One line on what the signal is.
    start : float
        Start value [unit].
    display_factor : float
        Display value = display_factor * value (1 if no display unit).
    """

    name: str
    unit: str = "1"
    display_unit: str = ""
    description: str = ""
    start: float = 0.0
    display_factor: float = 1.0

    @property
    def shown_unit(self) -> str:
        return self.display_unit or self.unit

