"""Parameter values as a user gives them, checked and converted against the FMU before a run.

A value is a number in the unit the FMU declares for the variable (SI: Pa, rad, s, as
always), or text with a unit, ``"123 deg"``, ``"6 bar"``, ``"5 ms"``, converted with the
FMU's own ``<UnitDefinitions>`` (a display unit of the variable's unit: SI value =
(value - offset) / factor, FMI 2.0 section 2.2.2). `resolve_parameters` also refuses an
unknown name (with a did-you-mean), a value outside the variable's declared ``min``/``max``
and an initial joint angle outside the joint's end stops, each message in the variable's
display unit, so nothing bad reaches an FMU.

The joint limits follow the convention of the project's arm FMUs: ``initial_jointN_angle``
lies within ``[jointN_lower_limit, jointN_upper_limit]`` or within ``+-jointN_limit``.
"""
from __future__ import annotations

import math
import re
from typing import Mapping

from orchestrator.suggest import did_you_mean

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S.*?)?\s*$")


class ParameterValueError(ValueError):
    """A parameter value that cannot be used; the message names the parameter."""


def _units(model_description) -> dict:
    """Unit name -> {display unit name: (factor, offset)}."""
    return {u.name: {d.name: (float(d.factor), float(d.offset or 0.0)) for d in u.displayUnits}
            for u in model_description.unitDefinitions}


def _display(value_si: float, variable, units: dict) -> str:
    """`value_si` written in the variable's display unit (or its unit): ``"7047.5 deg"``."""
    unit = variable.unit or ""
    shown = variable.displayUnit or unit
    factor, offset = units.get(unit, {}).get(shown, (1.0, 0.0)) if shown != unit else (1.0, 0.0)
    text = f"{value_si * factor + offset:.6g}"
    return f"{text} {shown}" if shown and shown != "1" else text


def to_si(where: str, variable, value, units: dict) -> float:
    """The value of a Real `variable` in its own unit, from a number or ``"<number> <unit>"``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ParameterValueError(f"{where}: {value!r} is not a number")
    if not isinstance(value, str):
        return float(value)
    unit = variable.unit or "1"
    known = [unit, *units.get(unit, {})]
    match = _QUANTITY.match(value)
    if not match:
        raise ParameterValueError(f"{where}: {value!r} is not a number or a number with a unit "
                                  f"(units: {', '.join(known)})")
    number, given = float(match.group(1)), match.group(2) or unit
    if given == unit:
        return number
    if given in units.get(unit, {}):
        factor, offset = units[unit][given]
        return (number - offset) / factor
    raise ParameterValueError(f"{where}: unit {given!r} does not apply (units of this parameter: "
                              f"{', '.join(known)}){did_you_mean(given, known)}")


def _check_range(where: str, variable, value: float, units: dict) -> None:
    if not math.isfinite(value):
        raise ParameterValueError(f"{where}: {value!r} is not finite")
    low = float(variable.min) if variable.min not in (None, "") else -math.inf
    high = float(variable.max) if variable.max not in (None, "") else math.inf
    if not low <= value <= high:
        bounds = f"[{_display(low, variable, units)}, {_display(high, variable, units)}]"
        raise ParameterValueError(f"{where} = {_display(value, variable, units)} is outside its declared range "
                                  f"{bounds}{_unit_hint(variable, units)}")


def _unit_hint(variable, units: dict) -> str:
    shown = variable.displayUnit
    if shown and shown != variable.unit:
        return f" (a bare number is in {variable.unit}; in {shown} write \"<number> {shown}\")"
    return ""


def joint_limits(values: Mapping[str, float], joint: int) -> tuple[str, float, float] | None:
    """(names, lower, upper) of joint `joint`'s end stops in `values` [rad], or None."""
    lower, upper = f"joint{joint}_lower_limit", f"joint{joint}_upper_limit"
    if lower in values and upper in values:
        return f"{lower}, {upper}", values[lower], values[upper]
    symmetric = f"joint{joint}_limit"
    if symmetric in values:
        return f"+-{symmetric}", -values[symmetric], values[symmetric]
    return None


def resolve_parameters(instance: str, model_description, parameters: Mapping) -> dict:
    """`parameters` (name -> value as given) of the FMU instance `instance`, checked, with
    every Real value converted to the variable's unit; raises `ParameterValueError`."""
    variables = {v.name: v for v in model_description.modelVariables}
    settable = sorted(n for n, v in variables.items() if v.causality in ("parameter", "input"))
    units = _units(model_description)
    resolved = {}
    for name, value in parameters.items():
        where = f"{instance}.{name}"
        variable = variables.get(name)
        if variable is None or variable.causality not in ("parameter", "input"):
            hint = did_you_mean(name, settable) or f" (parameters: {', '.join(settable)})"
            raise ParameterValueError(f"{instance}: unknown parameter {name!r}{hint}")
        if variable.type == "Real":
            value = to_si(where, variable, value, units)
            _check_range(where, variable, value, units)
        resolved[name] = value
    _check_initial_angles(instance, variables, resolved, units)
    return resolved


def _check_initial_angles(instance: str, variables: dict, resolved: dict, units: dict) -> None:
    values = {}
    for name, variable in variables.items():
        if variable.type == "Real" and variable.causality == "parameter":
            start = resolved.get(name, variable.start)
            if start not in (None, ""):
                values[name] = float(start)
    for joint in range(1, 10):
        name = f"initial_joint{joint}_angle"
        if name not in values:
            continue
        limits = joint_limits(values, joint)
        if limits is None:
            continue
        names, low, high = limits
        variable = variables[name]
        if not low <= values[name] <= high:
            raise ParameterValueError(
                f"{instance}.{name} = {_display(values[name], variable, units)} is outside the joint limits "
                f"[{_display(low, variable, units)}, {_display(high, variable, units)}] ({names})"
                f"{_unit_hint(variable, units)}")
