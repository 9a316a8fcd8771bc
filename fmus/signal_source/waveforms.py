"""Reference waveforms (no FMI): functions of time used by the SignalSource FMU.

Settings are given in the waveform's `unit` (``deg``, ``rad``, ``bar``, ``Pa``, ``V``,
``1``); `value(t)` returns SI (deg -> rad, bar -> Pa).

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
- ``prbs``: low, high, bit_time, register_length, tap_a, tap_b, seed: maximum-length PRBS
- ``csv``: file, column, time_column ("time"), interpolation ("linear" or "hold")
"""
from __future__ import annotations

import bisect
import math
from pathlib import Path

import numpy as np
from scipy.signal import max_len_seq

from fmus.common.csv_columns import read_csv_column
from fmus.common.time_grid import quantise_time

#: setting unit -> (SI unit, factor to SI)
UNIT_TO_SI = {
    "deg": ("rad", math.pi / 180.0),
    "rad": ("rad", 1.0),
    "bar": ("Pa", 1e5),
    "Pa": ("Pa", 1.0),
    "V": ("V", 1.0),
    "1": ("1", 1.0),
}

#: settings each kind takes: name -> default (None = required)
KIND_SETTINGS = {
    "constant": {"value": None},
    "step": {"initial": 0.0, "final": None, "time": 0.0},
    "trapezoid": {"amplitude": None, "rise_start": None, "rise_end": None, "fall_start": None,
                  "fall_end": None, "offset": 0.0},
    "sine": {"amplitude": None, "frequency_hz": None, "phase_rad": 0.0, "offset": 0.0},
    "sawtooth": {"amplitude": None, "period": None, "offset": 0.0},
    "square": {"low": None, "high": None, "period": None, "duty": 0.5},
    "cosine": {"start_value": None, "amplitude": None, "angular_frequency": None},
    "prbs": {"low": None, "high": None, "bit_time": None, "register_length": 9, "tap_a": 9, "tap_b": 5, "seed": 1},
    "csv": {"file": None, "column": None, "time_column": "time", "interpolation": "linear"},
}
TEXT_SETTINGS = {"file", "column", "time_column", "interpolation"}
INTEGER_SETTINGS = {"register_length", "tap_a", "tap_b", "seed"}


def maximum_length_sequence(n_bits: int, register_length: int = 9, taps=(9, 5), seed: int = 1) -> list:
    """Bits (0/1) of a maximum-length sequence (scipy.signal.max_len_seq), repeated to `n_bits`.

    Parameters
    ----------
    n_bits : int
        Number of bits to return.
    register_length : int
        Shift register length m; the period is 2^m - 1 (primitive taps (9, 5): x^9 + x^5 + 1).
    taps : sequence of int
        Feedback stages counted from 1, including m: (9, 5) means s[k] = s[k-9] xor s[k-5].
    seed : int
        Non-zero initial register; its m bits, most significant first, are the first bits
        of the sequence.
    """
    m = register_length
    if not 0 < seed < 2 ** m:
        raise ValueError(f"prbs seed must be in 1..{2 ** m - 1}, got {seed}")
    if m not in taps or any(not 1 <= t <= m for t in taps):
        raise ValueError(f"prbs taps {tuple(taps)} must include {m} and lie in 1..{m}")
    state = np.array([(seed >> (m - 1 - i)) & 1 for i in range(m)], dtype=np.int8)
    period, _ = max_len_seq(m, state=state, taps=[m - t for t in taps if t != m])
    return np.resize(period, n_bits).tolist()


class Waveform:
    """One reference waveform: ``Waveform(kind, unit, **settings).value(t)`` in SI units."""

    def __init__(self, kind: str, unit: str = "1", base_dir: Path | None = None, **settings):
        if kind not in KIND_SETTINGS:
            raise ValueError(f"unknown kind {kind!r} (known: {', '.join(KIND_SETTINGS)})")
        if unit not in UNIT_TO_SI:
            raise ValueError(f"unknown unit {unit!r} (known: {', '.join(UNIT_TO_SI)})")
        unknown = sorted(set(settings) - set(KIND_SETTINGS[kind]))
        if unknown:
            raise ValueError(f"unknown setting(s) {', '.join(unknown)} for kind {kind!r}")
        self.kind, self.unit = kind, unit
        self.si_unit, self._to_si = UNIT_TO_SI[unit]
        s = {}
        for key, default in KIND_SETTINGS[kind].items():
            if key not in settings:
                if default is None:
                    raise ValueError(f"missing setting {key!r} for kind {kind!r}")
                s[key] = default
                continue
            value = settings[key]
            try:
                if key in TEXT_SETTINGS:
                    s[key] = str(value)
                elif key in INTEGER_SETTINGS:
                    if isinstance(value, bool) or int(value) != value:
                        raise ValueError
                    s[key] = int(value)
                else:
                    if isinstance(value, (bool, str)):
                        raise ValueError
                    s[key] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"setting {key} = {value!r} is not valid for kind {kind!r}") from None
            if key not in TEXT_SETTINGS and not math.isfinite(s[key]):
                raise ValueError(f"setting {key} = {value!r} is not finite")
        self.settings = s
        self._prepare(base_dir)

    def _prepare(self, base_dir):
        s = self.settings
        if self.kind == "trapezoid":
            if not s["rise_start"] < s["rise_end"] <= s["fall_start"] < s["fall_end"]:
                raise ValueError("trapezoid times must satisfy rise_start < rise_end <= fall_start < fall_end, got "
                                 f"{s['rise_start']}, {s['rise_end']}, {s['fall_start']}, {s['fall_end']}")
        elif self.kind in ("sawtooth", "square") and not s["period"] > 0:
            raise ValueError(f"period must be > 0 s, got {s['period']}")
        elif self.kind == "square" and not 0 < s["duty"] < 1:
            raise ValueError(f"duty must lie in (0, 1), got {s['duty']}")
        elif self.kind == "prbs":
            if not s["bit_time"] > 0:
                raise ValueError(f"bit_time must be > 0 s, got {s['bit_time']}")
            m = s["register_length"]
            bits = maximum_length_sequence(2 ** m - 1, m, (s["tap_a"], s["tap_b"]), s["seed"])
            self._levels = [s["high"] if b else s["low"] for b in bits]
        elif self.kind == "csv":
            file = Path(s["file"])
            if not file.is_absolute() and base_dir is not None:
                file = Path(base_dir) / file
            self._times, self._values = read_csv_column(file, s["time_column"], s["column"])
            if s["interpolation"] not in ("linear", "hold"):
                raise ValueError(f"interpolation must be 'linear' or 'hold', got {s['interpolation']!r}")

    def value(self, t: float) -> float:
        """The waveform at time `t` [s], in SI units.

        `t` is first rounded to 1 ps (`fmus.common.time_grid.quantise_time`)."""
        return self._to_si * self._in_unit(quantise_time(t))

    def _in_unit(self, t: float) -> float:
        s, kind = self.settings, self.kind
        if kind == "constant":
            return s["value"]
        if kind == "step":
            return s["final"] if t >= s["time"] else s["initial"]
        if kind == "trapezoid":
            t1, t2, t3, t4 = s["rise_start"], s["rise_end"], s["fall_start"], s["fall_end"]
            if t <= t1 or t >= t4:
                shape = 0.0
            elif t < t2:
                shape = (t - t1) / (t2 - t1)
            elif t <= t3:
                shape = 1.0
            else:
                shape = (t4 - t) / (t4 - t3)
            return s["offset"] + s["amplitude"] * shape
        if kind == "sine":
            return s["offset"] + s["amplitude"] * math.sin(2.0 * math.pi * s["frequency_hz"] * t + s["phase_rad"])
        if kind == "sawtooth":
            return s["offset"] + s["amplitude"] * (2.0 * ((t / s["period"]) % 1.0) - 1.0)
        if kind == "square":
            return s["high"] if (t / s["period"]) % 1.0 >= 1.0 - s["duty"] else s["low"]
        if kind == "cosine":
            return s["start_value"] - s["amplitude"] * (1.0 - math.cos(s["angular_frequency"] * t))
        if kind == "prbs":
            return self._levels[int(math.floor(t / s["bit_time"] + 1e-9)) % len(self._levels)]
        # csv
        times, values = self._times, self._values
        if s["interpolation"] == "hold":
            return values[max(0, bisect.bisect_right(times, t) - 1)]
        return float(np.interp(t, times, values))  # clipped to the end values


