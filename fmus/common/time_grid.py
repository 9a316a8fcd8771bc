"""One rule for time values that cross the FMI boundary."""
from __future__ import annotations

#: decimal places kept: 1 ps
TIME_RESOLUTION_DIGITS = 12


def quantise_time(seconds: float) -> float:
    """`seconds` rounded to 1 ps.

    Masters compute times differently in the last bit (k·h against libcosim's integer
    nanosecond clock: 10 ms arrives as 0.010000000000000009 s). Rounding every time and
    step length that feeds a model's arithmetic to 1 ps makes the results independent of
    that, which is what lets our master and libcosim agree bit for bit; 1 ps is far below
    any time constant of the models.
    """
    return round(seconds, TIME_RESOLUTION_DIGITS)
