"""Maximum-length pseudo-random binary sequence (PRBS) excitation.

models.md E.1: a 9-bit linear feedback shift register with taps (9, 5) has a
period of 2**9 - 1 = 511 bits; at a bit time of 0.1 s one period lasts 51.1 s,
longer than the 40 s record, so the training (0-20 s) and validation (20-40 s)
halves see different parts of the sequence. The two levels are the valve
voltages 4.5 V and 5.5 V (seed 000 Fig. 3, seed 002 Fig. 7).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.signal import max_len_seq


@dataclass(frozen=True)
class Prbs:
    """A maximum-length PRBS held at two voltage levels.

    Attributes
    ----------
    register_bits : int
        Length n of the shift register [-]; the period is 2**n - 1 bits.
    taps : tuple of int
        Feedback taps in the usual LFSR notation, stages counted from 1 and
        including n itself: (9, 5) means ``s[k] = s[k-9] xor s[k-5]``.
    bit_time : float
        Duration of one bit [s]; must be a whole number of sample times.
    low, high : float
        Output levels for bit 0 and bit 1 [V].
    initial_state : tuple of int or None
        The first n bits of the sequence (not all zero); None means all ones.
    """

    register_bits: int = 9
    taps: tuple[int, ...] = (9, 5)
    bit_time: float = 0.1
    low: float = 4.5
    high: float = 5.5
    initial_state: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        n = self.register_bits
        if not 2 <= n <= 32:
            raise ValueError(f"register_bits must be in 2..32, got {n}")
        if n not in self.taps or any(not 1 <= t <= n for t in self.taps):
            raise ValueError(
                f"taps must include register_bits={n} and lie in 1..{n}, got {self.taps}")
        if not self.bit_time > 0.0:
            raise ValueError(f"bit_time must be > 0 s, got {self.bit_time}")
        if not self.high > self.low:
            raise ValueError(f"high ({self.high} V) must exceed low ({self.low} V)")
        if self.initial_state is not None:
            state = np.asarray(self.initial_state)
            if state.shape != (n,) or not np.isin(state, (0, 1)).all() or not state.any():
                raise ValueError(
                    f"initial_state must be {n} bits (0/1), not all zero, got {self.initial_state}")
        if not _is_maximum_length(self.bits(), n):
            raise ValueError(f"taps {self.taps} do not give a maximum-length sequence "
                             f"for a {n}-bit register")

    @property
    def period_bits(self) -> int:
        """Period of the sequence [bits]."""
        return 2 ** self.register_bits - 1

    @property
    def period(self) -> float:
        """Period of the sequence [s]."""
        return self.period_bits * self.bit_time

    def bits(self) -> np.ndarray:
        """One period of the bit sequence, int8 array of 0/1, shape (2**n - 1,)."""
        n = self.register_bits
        # scipy's taps count back from the newest bit: s[k] = s[k-n] xor s[k-n+t'],
        # so LFSR stage t corresponds to scipy tap n - t.
        scipy_taps = [n - t for t in self.taps if t != n]
        state = None if self.initial_state is None else np.array(self.initial_state, dtype=np.int8)
        sequence, _ = max_len_seq(n, state=state, taps=scipy_taps)
        return sequence

    def at(self, times) -> np.ndarray:
        """The PRBS voltage at experiment times (bit k holds over [k, k+1) bit times) [V].

        Parameters
        ----------
        times : array_like
            Times >= 0 [s].

        Returns
        -------
        numpy.ndarray
            Voltage [V], shape of `times`; the sequence repeats after one period.
        """
        times = np.asarray(times, dtype=float)
        if (times < 0.0).any():
            raise ValueError("PRBS times must be >= 0 s")
        bit_index = np.floor(times / self.bit_time + 1e-9).astype(np.int64) % self.period_bits
        return np.where(self.bits()[bit_index] == 1, self.high, self.low)

    def voltage(self, n_samples: int, sample_time: float) -> np.ndarray:
        """The PRBS sampled at `sample_time`, repeating after one period.

        Parameters
        ----------
        n_samples : int
            Number of samples wanted [-].
        sample_time : float
            Sample time [s]; `bit_time` must be a whole multiple of it.

        Returns
        -------
        numpy.ndarray
            Voltage at each sample [V], shape (n_samples,).
        """
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        self.samples_per_bit(sample_time)
        return self.at(sample_time * np.arange(n_samples))

    def samples_per_bit(self, sample_time: float) -> int:
        """Samples per bit; ValueError unless `bit_time` is a whole multiple of `sample_time` [s]."""
        if not sample_time > 0.0:
            raise ValueError(f"sample_time must be > 0 s, got {sample_time}")
        count = round(self.bit_time / sample_time)
        if count < 1 or abs(count * sample_time - self.bit_time) > 1e-9 * self.bit_time:
            raise ValueError(f"bit_time ({self.bit_time} s) must be a whole multiple of "
                             f"sample_time ({sample_time} s)")
        return count


def _is_maximum_length(bits: np.ndarray, register_bits: int) -> bool:
    """True if every nonzero register state occurs exactly once in one period."""
    cyclic = np.concatenate([bits, bits[: register_bits - 1]])
    windows = sliding_window_view(cyclic, register_bits).astype(np.int64)
    states = windows @ (1 << np.arange(register_bits, dtype=np.int64))
    return len(np.unique(states)) == 2 ** register_bits - 1 and not (states == 0).any()
