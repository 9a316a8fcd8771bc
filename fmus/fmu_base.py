"""The one FMI layer every pam-cosim FMU wrapper derives from.

pythonfmu 0.7 leaves out several things an FMI 2.0 host expects. `PamFmuBase` adds them
once, so each wrapper only declares its variables and forwards to its core:

- ``<UnitDefinitions>`` and ``unit``/``displayUnit`` on every Real (SI on the wire,
  display units deg, deg/s and bar);
- explicit variability on Integer, Boolean and String variables;
- ``<InitialUnknowns>`` for every output, so ``fmpy validate`` finds no problem;
- complete FMU state: the registered variables *and* every internal array of the core
  (``core_state``/``restore_core_state``), plus the FMU's own time, so a replay after
  ``setFMUstate`` is bit-identical;
- Python exceptions turned into a logged ``fmi2Error`` message and a non-fatal status.
  pythonfmu maps a raised exception to ``fmi2Fatal`` (reserved by the spec for the
  corruption of all instances). The pythonfmu binary ignores the return value of
  ``exit_initialization_mode``, so an instance whose initialisation failed logs the
  error there and refuses every later ``doStep`` with ``fmi2Discard``;
- the contract checks of the Reference FMUs: a step that does not start where the last
  one ended, or a step before initialisation, is refused as an illegal call sequence.

Wrappers implement `initialize` (build the core from the parameters) and `step`.
"""
from __future__ import annotations

import math
from typing import Any, Dict, Optional
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

#: SI units used on the wire, with their display units: name -> (base-unit exponents,
#: [(display unit, factor)]) where display value = factor * value (FMI 2.0 sec. 2.2.2).
UNITS: Dict[str, tuple] = {
    "rad": ({"rad": 1}, [("deg", 180.0 / math.pi)]),
    "rad/s": ({"rad": 1, "s": -1}, [("deg/s", 180.0 / math.pi)]),
    "rad/s2": ({"rad": 1, "s": -2}, [("deg/s2", 180.0 / math.pi)]),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, [("bar", 1e-5)]),
    "Pa/s": ({"kg": 1, "m": -1, "s": -3}, [("bar/s", 1e-5)]),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, []),
    "s": ({"s": 1}, [("ms", 1e3)]),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, []),
    "N": ({"kg": 1, "m": 1, "s": -2}, []),
    "m": ({"m": 1}, [("mm", 1e3)]),
    "m3": ({"m": 3}, [("ml", 1e6)]),
    "kg": ({"kg": 1}, []),
    "1": ({}, [("%", 100.0)]),
    "1/s": ({"s": -1}, []),   # controller gains and valve-model rates
    # physical parameters of the PAM plants
    "m2": ({"m": 2}, []),
    "m/s": ({"m": 1, "s": -1}, []),
    "m/s2": ({"m": 1, "s": -2}, []),
    "kg.m2": ({"kg": 1, "m": 2}, []),
    "N/m": ({"kg": 1, "s": -2}, []),
    "N.s/m": ({"kg": 1, "s": -1}, []),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, []),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, []),
    "m3/(s.Pa)": ({"kg": -1, "m": 4, "s": 1}, []),      # ISO 6358 sonic conductance
    "N/bar": ({"m": 2, "factor": 1e-5}, []),            # seed 001 eq. (1) coefficients
    # seed 001 outer-loop gains, in the paper's units: 1 bar/deg = 1e5 Pa / (pi/180 rad)
    "bar/deg": ({"kg": 1, "m": -1, "s": -2, "rad": -1, "factor": 1e5 * 180.0 / math.pi}, []),
    "bar.s/deg": ({"kg": 1, "m": -1, "s": -1, "rad": -1, "factor": 1e5 * 180.0 / math.pi}, []),
}

#: the display unit used for each SI unit unless a variable says otherwise
DEFAULT_DISPLAY_UNIT = {"rad": "deg", "rad/s": "deg/s", "rad/s2": "deg/s2", "Pa": "bar", "Pa/s": "bar/s"}


def display_factor(unit: str, display_unit: str) -> float:
    """Factor that converts a value in `unit` into `display_unit` (1 if they are equal)."""
    if not display_unit or display_unit == unit:
        return 1.0
    for name, factor in UNITS[unit][1]:
        if name == display_unit:
            return factor
    raise KeyError(f"unit {unit!r} has no display unit {display_unit!r}")


def cls_default(cls):
    return {Integer: 0, Boolean: False, String: ""}[cls]


_CAUSALITY = {c.name: c for c in Fmi2Causality}
_VARIABILITY = {v.name: v for v in Fmi2Variability}


class PamFmuBase(Fmi2Slave):
    """Shared FMI 2.0 co-simulation layer of pam-cosim (see module docstring).

    Subclasses register variables with `add_real`/`add_integer`/`add_boolean`/`add_string`
    in ``__init__`` (after ``super().__init__``), then implement:

    - ``initialize()``: validate parameters, build the core (raise ValueError naming the
      parameter on bad values);
    - ``step(current_time, step_size) -> bool | None``: advance the core and update the
      output attributes; return False (or raise) to refuse the step;
    - ``core_state() -> dict`` and ``restore_core_state(dict)``: every internal value of the
      core as JSON-compatible data (lists of floats, ints, strings).
    """

    author = "pam-cosim developers"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._units: Dict[int, tuple] = {}
        self._time: Optional[float] = None
        self._initialized = False
        self._failure: Optional[str] = None
        self._start_time = 0.0

    # ------------------------------------------------------------------ registration
    def add_real(self, name: str, causality: str, unit: str, description: str, *,
                 start: Optional[float] = None, variability: Optional[str] = None,
                 display_unit: Optional[str] = None, initial: Optional[str] = None) -> Real:
        """Register a Real attribute `name` (SI `unit`, optional `display_unit`)."""
        if unit not in UNITS:
            raise ValueError(f"variable {name}: unit {unit!r} is not in fmus.fmu_base.UNITS")
        if display_unit is None:
            display_unit = DEFAULT_DISPLAY_UNIT.get(unit)
        if display_unit is not None:
            display_factor(unit, display_unit)  # raises on an unknown pair
        if not hasattr(self, name):
            setattr(self, name, 0.0 if start is None else float(start))
        if variability is None:
            variability = {"parameter": "fixed", "calculatedParameter": "fixed"}.get(causality, "continuous")
        var = Real(name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
                   description=description,
                   initial=Fmi2Initial[initial] if initial else None)
        self.register_variable(var)
        self._units[var.value_reference] = (unit, display_unit)
        return var

    def _add_discrete(self, cls, name, causality, description, start, variability):
        if not hasattr(self, name):
            setattr(self, name, cls_default(cls) if start is None else start)
        if variability is None:
            variability = "fixed" if causality in ("parameter", "calculatedParameter") else "discrete"
        var = cls(name, causality=_CAUSALITY[causality], variability=_VARIABILITY[variability],
                  description=description)
        self.register_variable(var)
        return var

    def add_integer(self, name: str, causality: str, description: str, *, start=None, variability=None):
        """Register an Integer attribute with explicit variability (discrete or fixed)."""
        return self._add_discrete(Integer, name, causality, description,
                                  None if start is None else int(start), variability)

    def add_boolean(self, name: str, causality: str, description: str, *, start=None, variability=None):
        """Register a Boolean attribute with explicit variability (discrete or fixed)."""
        return self._add_discrete(Boolean, name, causality, description,
                                  None if start is None else bool(start), variability)

    def add_string(self, name: str, causality: str, description: str, *, start=None, variability=None):
        """Register a String attribute with explicit variability (discrete or fixed)."""
        return self._add_discrete(String, name, causality, description, start, variability)

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: Dict[str, str] = dict()) -> Element:
        root = super().to_xml(model_options)
        children = list(root)
        position = [c.tag for c in children].index("CoSimulation") + 1
        used = sorted({u for u, _ in self._units.values()})
        unit_defs = Element("UnitDefinitions")
        for unit in used:
            exponents, displays = UNITS[unit]
            unit_el = SubElement(unit_defs, "Unit", name=unit)
            SubElement(unit_el, "BaseUnit", {k: str(v) for k, v in exponents.items()})
            for display, factor in displays:
                SubElement(unit_el, "DisplayUnit", name=display, factor=repr(factor))
        if used:
            root.insert(position, unit_defs)

        variables = root.find("ModelVariables")
        for vr, element in enumerate(variables):
            if vr in self._units:
                unit, display = self._units[vr]
                real = element.find("Real")
                real.set("unit", unit)
                if display and display != unit:
                    real.set("displayUnit", display)

        structure = root.find("ModelStructure")
        outputs = [i + 1 for i, v in enumerate(self.vars.values())
                   if v.causality == Fmi2Causality.output and v.initial != Fmi2Initial.exact]
        if outputs:
            unknowns = SubElement(structure, "InitialUnknowns")
            for index in outputs:
                SubElement(unknowns, "Unknown", index=str(index))
        return root

    # ------------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self.initialize()
        except Exception as error:  # refuse the instance, never crash the host
            self._failure = f"initialisation refused: {error}"
            self.log(self._failure, Fmi2Status.error)
            return
        self._time = self._start_time
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            self.log(f"doStep refused: {self._failure}", Fmi2Status.error)
            return False
        if not self._initialized:
            self.log("Illegal call sequence: doStep before exitInitializationMode", Fmi2Status.error)
            return False
        if not step_size > 0.0:
            self.log(f"doStep refused: communication step {step_size!r} s is not positive", Fmi2Status.error)
            return False
        if abs(current_time - self._time) > 1e-9 * max(1.0, abs(self._time)):
            self.log(f"doStep refused: step starts at t = {current_time!r} s but the FMU is at "
                     f"t = {self._time!r} s", Fmi2Status.error)
            return False
        try:
            accepted = self.step(current_time, step_size)
        except Exception as error:
            self.log(f"doStep at t = {current_time!r} s failed: {type(error).__name__}: {error}",
                     Fmi2Status.error)
            return False
        if accepted is False:
            return False
        self._time = current_time + step_size
        return True

    def initialize(self) -> None:
        """Validate parameters and build the core (override)."""

    def step(self, current_time: float, step_size: float):
        raise NotImplementedError

    # ------------------------------------------------------------------ FMU state
    def core_state(self) -> Dict[str, Any]:
        """Every internal value of the core, JSON-compatible (override)."""
        return {}

    def restore_core_state(self, state: Dict[str, Any]) -> None:
        """Inverse of `core_state` (override)."""

    def _get_fmu_state(self) -> Dict[str, Any]:
        variables = {}
        for var in self.vars.values():
            value = var.getter()
            variables[var.name] = float(value) if isinstance(value, float) else value
        return {
            "variables": variables,
            "time": self._time,
            "initialized": self._initialized,
            "failure": self._failure,
            "core": self.core_state() if self._initialized else None,
        }

    def _set_fmu_state(self, state: Dict[str, Any]):
        by_name = {v.name: v for v in self.vars.values()}
        for name, value in state["variables"].items():
            var = by_name[name]
            if var.setter is not None:
                var.setter(value)
            else:
                setattr(self, var.local_name, value)
        self._time = state["time"]
        self._initialized = state["initialized"]
        self._failure = state["failure"]
        if state["core"] is not None:
            self.restore_core_state(state["core"])

    # ------------------------------------------------------------------ helpers for wrappers
    def warn(self, message: str) -> None:
        """Log a warning (fmi2Warning) without failing the call."""
        self.log(message, Fmi2Status.warning)

    def error(self, message: str) -> bool:
        """Log an error and return False, so ``return self.error(...)`` refuses a step."""
        self.log(message, Fmi2Status.error)
        return False
