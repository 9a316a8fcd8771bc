"""`Signal`: one signal the master exchanges (an FMI 2.0 Real, Integer, Boolean, String or
Enumeration), with its SI unit and the unit results and plots show it in; the vector each
type travels in (`VECTOR_OF`, `DTYPE`); and the display units for signals that carry no
unit definitions of their own (HIL schemas). FMUs declare theirs in ``<UnitDefinitions>``,
which `orchestrator.fmi.model_description` reads."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: FMI 2.0 variable type -> the master's value vector that carries it (an Enumeration is
#: an Integer on the wire: fmi2GetInteger/fmi2SetInteger)
VECTOR_OF = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
             "String": "String"}
#: the value vectors, in the master's order, and their element types (fmi2Integer and
#: fmi2Boolean are C ints; Strings are Python str objects)
VECTORS = ("Real", "Integer", "Boolean", "String")
DTYPE = {"Real": np.float64, "Integer": np.intc, "Boolean": np.intc, "String": object}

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
    """One input or output of a slave.

    Attributes
    ----------
    name : str
        Variable name, e.g. ``joint1_angle``.
    unit : str
        SI unit on the wire, e.g. ``rad``, ``Pa``, ``V``, ``1`` (``1`` for every type but Real:
        FMI 2.0 gives units to Reals only).
    display_unit : str
        Unit used in results and plots, e.g. ``deg``, ``bar`` (equal to `unit` if none).
    description : str
        One line on what the signal is.
    start : float, int, bool or str
        Start value [unit], of the signal's type.
    display_factor : float
        Display value = display_factor * value (1 if no display unit).
    type : str
        FMI 2.0 type: ``Real``, ``Integer``, ``Boolean``, ``String`` or ``Enumeration``.
    """

    name: str
    unit: str = "1"
    display_unit: str = ""
    description: str = ""
    start: float = 0.0
    display_factor: float = 1.0
    type: str = "Real"

    @property
    def vector(self) -> str:
        """The value vector that carries the signal (`VECTOR_OF`)."""
        return VECTOR_OF[self.type]

    @property
    def plottable(self) -> bool:
        """Whether the signal has numbers to plot (every type but String)."""
        return self.type != "String"

    @property
    def shown_unit(self) -> str:
        return self.display_unit or self.unit

