"""Display units on the orchestrator side (results, plots) for signals that carry no unit
definitions of their own (reference sources, HIL schemas). FMUs declare theirs in
``<UnitDefinitions>``, which `FmuSlave` reads."""
from __future__ import annotations

import math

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
