"""Reference signal sources: functions of time evaluated by the master on its time grid.

Every source has one output. Its numeric settings are given in the source's `unit`
(``deg``, ``bar``, ``V``, ``rad``, ``Pa``, ``1``); the master carries the SI value
(deg -> rad, bar -> Pa) and records it in the display unit.

Kinds (settings):
- ``constant``: value
- ``step``: initial, final, time
- ``trapezoid``: amplitude, rise_start, rise_end, fall_start, fall_end, offset
  (seed-000 ramp test: 0 -> A over 1-5 s, hold, back over 10-14 s)
- ``sine``: amplitude, frequency_hz, phase_rad, offset
- ``sawtooth``: amplitude, period, offset (rises from -A to +A, then jumps back by 2A)
- ``square``: low, high, period, duty (starts low, switches high at period*(1-duty))
- ``cosine``: start_value, amplitude, angular_frequency: start - A (1 - cos(w t))
  (seed-001 eqs. (33)-(34), models.md C.1)
- ``prbs``: low, high, bit_time, register_length, taps, seed: maximum-length PRBS
- ``csv``: file, column, time_column ("time"), interpolation ("linear" or "hold")
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from orchestrator.slave import Signal
from orchestrator.units import default_display

#: setting unit -> (SI unit, factor to SI)
UNIT_CONVERSIONS = {
    "deg": ("rad", math.pi / 180.0),
    "rad": ("rad", 1.0),
    "bar": ("Pa", 1e5),
    "Pa": ("Pa", 1.0),
    "V": ("V", 1.0),
    "1": ("1", 1.0),
    "s": ("s", 1.0),
}


class SourceError(ValueError):
    """A source definition is invalid; the message names the source and the setting."""


def maximum_length_sequence(n_bits: int, register_length: int = 9, taps=(9, 5), seed: int = 1) -> np.ndarray:
    """Bits (0/1) of a Fibonacci LFSR maximum-length sequence.

    Parameters
    ----------
    n_bits : int
        Number of bits to return.
    register_length : int
        Shift register length m; the period is 2^m - 1 for primitive taps.
    taps : sequence of int
        Feedback taps (1-based), e.g. (9, 5) for x^9 + x^5 + 1.
    seed : int
        Non-zero initial register content.
    """
    if not 0 < seed < 2 ** register_length:
        raise SourceError(f"prbs seed must be in 1..{2 ** register_length - 1}, got {seed}")
    if any(not 1 <= t <= register_length for t in taps):
        raise SourceError(f"prbs taps {taps} must lie in 1..{register_length}")
    state = [(seed >> i) & 1 for i in range(register_length)]
    bits = np.empty(n_bits, dtype=np.int8)
    for k in range(n_bits):
        bits[k] = state[-1]
        feedback = 0
        for t in taps:
            feedback ^= state[t - 1]
        state = [feedback] + state[:-1]
    return bits


@dataclass
class Source:
    """A named signal source: `evaluate(times)` gives SI values on a time grid."""

    name: str
    kind: str
    signal: Signal
    function: Callable[[np.ndarray], np.ndarray]
    settings: dict

    def evaluate(self, times: np.ndarray) -> np.ndarray:
        return np.asarray(self.function(np.asarray(times, float)), float) * 1.0


def _get(settings: Mapping, name: str, key: str, default=None, kind=float):
    if key not in settings:
        if default is None:
            raise SourceError(f"source {name}: missing setting {key!r}")
        return default
    value = settings[key]
    try:
        if kind is float and isinstance(value, bool):
            raise TypeError
        return kind(value)
    except (TypeError, ValueError):
        raise SourceError(f"source {name}: setting {key} = {value!r} is not a valid {kind.__name__}") from None


def make_source(name: str, settings: Mapping, base_dir: Path | None = None) -> Source:
    """Build a `Source` from its scenario table (see the module docstring)."""
    settings = dict(settings)
    kind = settings.pop("kind", None)
    unit = str(settings.pop("unit", "1"))
    if unit not in UNIT_CONVERSIONS:
        raise SourceError(f"source {name}: unknown unit {unit!r} (known: {', '.join(UNIT_CONVERSIONS)})")
    si_unit, to_si = UNIT_CONVERSIONS[unit]
    description = str(settings.pop("description", f"{kind} reference"))
    used: set = set()

    def g(key, default=None, kind_=float):
        used.add(key)
        return _get(settings, name, key, default, kind_)

    if kind == "constant":
        value = g("value")
        fn = lambda t: np.full_like(t, value)  # noqa: E731
    elif kind == "step":
        initial, final, at = g("initial", 0.0), g("final"), g("time", 0.0)
        fn = lambda t: np.where(t >= at, final, initial)  # noqa: E731
    elif kind == "trapezoid":
        a, offset = g("amplitude"), g("offset", 0.0)
        t1, t2, t3, t4 = g("rise_start"), g("rise_end"), g("fall_start"), g("fall_end")
        if not t1 < t2 <= t3 < t4:
            raise SourceError(f"source {name}: trapezoid times must satisfy rise_start < rise_end <= "
                              f"fall_start < fall_end, got {t1}, {t2}, {t3}, {t4}")
        fn = lambda t: offset + a * np.interp(t, [t1, t2, t3, t4], [0.0, 1.0, 1.0, 0.0])  # noqa: E731
    elif kind == "sine":
        a, f, phase, offset = g("amplitude"), g("frequency_hz"), g("phase_rad", 0.0), g("offset", 0.0)
        fn = lambda t: offset + a * np.sin(2 * np.pi * f * t + phase)  # noqa: E731
    elif kind == "sawtooth":
        a, period, offset = g("amplitude"), g("period"), g("offset", 0.0)
        if period <= 0:
            raise SourceError(f"source {name}: period must be > 0, got {period}")
        fn = lambda t: offset + a * (2.0 * np.mod(t / period, 1.0) - 1.0)  # noqa: E731
    elif kind == "square":
        low, high, period, duty = g("low"), g("high"), g("period"), g("duty", 0.5)
        if period <= 0 or not 0 < duty < 1:
            raise SourceError(f"source {name}: need period > 0 and 0 < duty < 1, got {period}, {duty}")
        fn = lambda t: np.where(np.mod(t / period, 1.0) >= 1.0 - duty, high, low)  # noqa: E731
    elif kind == "cosine":
        start, a, w = g("start_value"), g("amplitude"), g("angular_frequency")
        fn = lambda t: start - a * (1.0 - np.cos(w * t))  # noqa: E731
    elif kind == "prbs":
        low, high, bit_time = g("low"), g("high"), g("bit_time")
        m = g("register_length", 9, int)
        used.add("taps")
        taps = tuple(int(x) for x in settings.get("taps", (9, 5)))
        seed = g("seed", 1, int)
        if bit_time <= 0:
            raise SourceError(f"source {name}: bit_time must be > 0, got {bit_time}")
        period_bits = 2 ** m - 1
        bits = maximum_length_sequence(period_bits, m, taps, seed)
        levels = np.where(bits == 1, high, low)
        fn = lambda t: levels[np.floor(t / bit_time + 1e-9).astype(int) % period_bits]  # noqa: E731
    elif kind == "csv":
        used.update(("file", "time_column", "interpolation"))
        file = Path(str(settings.get("file", "")))
        if not file.is_absolute() and base_dir is not None:
            file = base_dir / file
        column, time_column = str(g("column", None, str)), str(settings.get("time_column", "time"))
        interpolation = str(settings.get("interpolation", "linear"))
        times, values = _read_csv_column(name, file, time_column, column)
        if interpolation == "linear":
            fn = lambda t: np.interp(t, times, values)  # noqa: E731
        elif interpolation == "hold":
            fn = lambda t: values[np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(values) - 1)]  # noqa: E731
        else:
            raise SourceError(f"source {name}: interpolation must be 'linear' or 'hold', got {interpolation!r}")
    else:
        raise SourceError(f"source {name}: unknown kind {kind!r} (known: constant, step, trapezoid, sine, "
                          "sawtooth, square, cosine, prbs, csv)")
    unknown = sorted(set(settings) - used)
    if unknown:
        raise SourceError(f"source {name}: unknown setting(s) {', '.join(unknown)} for kind {kind!r}")
    display, factor = default_display(si_unit)
    signal = Signal(name, si_unit, display, description, 0.0, factor)
    return Source(name, kind, signal, lambda t, fn=fn: to_si * fn(t), dict(settings, kind=kind, unit=unit))


def _read_csv_column(name, file: Path, time_column: str, column: str):
    if not file.is_file():
        raise SourceError(f"source {name}: CSV file not found: {file}")
    with open(file, newline="") as handle:
        rows = list(csv.reader(handle))
    header = [h.strip() for h in rows[0]]
    for wanted in (time_column, column):
        if wanted not in header:
            raise SourceError(f"source {name}: column {wanted!r} not in {file} (columns: {', '.join(header)})")
    it, iv = header.index(time_column), header.index(column)
    try:
        data = np.array([[float(r[it]), float(r[iv])] for r in rows[1:] if r], float)
    except ValueError as error:
        raise SourceError(f"source {name}: {file}: {error}") from None
    if len(data) < 1 or not np.all(np.isfinite(data)):
        raise SourceError(f"source {name}: {file} has no finite data")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise SourceError(f"source {name}: {file}: time column must increase strictly")
    return data[:, 0], data[:, 1]
