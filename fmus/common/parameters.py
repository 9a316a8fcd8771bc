"""Named, validated parameter tables for the physics cores.

A core declares its parameters once as a tuple of `Parameter` (name, unit,
description, default, admissible range). `resolve_parameters` applies overrides
by name and refuses unknown names and non-physical values with a `ValueError`
that names the parameter, so every core and every FMU wrapper reports bad
parameters the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

__all__ = ["Parameter", "resolve_parameters"]


@dataclass(frozen=True)
class Parameter:
    """One real-valued model parameter.

    Attributes
    ----------
    name : str
        Name used for overrides and FMU parameters, e.g. ``supply_pressure``.
    unit : str
        SI unit, e.g. ``Pa``, ``m``, ``rad``, ``1``.
    description : str
        What it is, with the symbol and source of models.md.
    default : float
        Default value [unit].
    minimum, maximum : float
        Admissible closed range [unit]; use ``-inf``/``inf`` for none.
    exclusive_minimum, exclusive_maximum : bool
        Make the corresponding bound strict (e.g. a volume must be > 0).
    """

    name: str
    unit: str
    description: str
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False

    def check(self, value: float) -> None:
        """Raise ValueError naming this parameter if `value` is not admissible."""
        if not math.isfinite(value):
            raise ValueError(f"parameter {self.name!r} must be finite, got {value!r}")
        low_bad = value <= self.minimum if self.exclusive_minimum else value < self.minimum
        high_bad = value >= self.maximum if self.exclusive_maximum else value > self.maximum
        if low_bad or high_bad:
            low = ("(" if self.exclusive_minimum else "[") + f"{self.minimum:g}"
            high = f"{self.maximum:g}" + (")" if self.exclusive_maximum else "]")
            raise ValueError(
                f"parameter {self.name!r} = {value!r} {self.unit} is outside its "
                f"admissible range {low}, {high}: {self.description}"
            )


def resolve_parameters(
    table: Sequence[Parameter],
    defaults: Mapping[str, float] | None = None,
    overrides: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """Merge defaults and overrides into a complete, validated parameter dict.

    Parameters
    ----------
    table : sequence of Parameter
        The core's parameter declarations (their order is kept).
    defaults : mapping, optional
        Values replacing the table defaults (a named parameter set).
    overrides : mapping, optional
        User values by name; applied last.

    Returns
    -------
    dict
        ``name -> float`` for every parameter of `table`.

    Raises
    ------
    ValueError
        For an unknown name, a non-numeric, non-finite or out-of-range value; the
        message names the parameter.
    """
    by_name = {p.name: p for p in table}
    values = {p.name: float(p.default) for p in table}
    for source in (defaults or {}), (overrides or {}):
        for name, value in source.items():
            if name not in by_name:
                raise ValueError(f"unknown parameter {name!r}; known: {', '.join(by_name)}")
            try:
                values[name] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"parameter {name!r} must be a real number, got {value!r}") from None
    for name, value in values.items():
        by_name[name].check(value)
    return values
