"""Identification data: raw experiment records, deviation data, segments, checks.

models.md E.1: the model works in deviations from the operating point,
``u = U - 5 V`` and ``y = theta - theta(0)``; the 40 s record is split into a
training half (0-20 s) and a validation half (20-40 s) that share no sample.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: column names of a raw experiment CSV file, in file order
RAW_COLUMNS = ("time_s", "valve_voltage_V", "joint_angle_deg")


@dataclass(frozen=True)
class IoData:
    """A uniformly sampled single-input single-output record in deviation variables.

    Attributes
    ----------
    u : numpy.ndarray
        Input: valve-voltage deviation from the operating point [V], shape (N,).
    y : numpy.ndarray
        Output: joint-angle deviation [deg], shape (N,).
    sample_time : float
        Sample time Ts [s].
    start_time : float
        Experiment time of sample 0 [s].
    """

    u: np.ndarray
    y: np.ndarray
    sample_time: float
    start_time: float = 0.0

    def __post_init__(self) -> None:
        u = np.asarray(self.u, dtype=float)
        y = np.asarray(self.y, dtype=float)
        if u.ndim != 1 or y.ndim != 1 or u.shape != y.shape:
            raise ValueError(f"u and y must be 1-D arrays of equal length, got shapes "
                             f"{u.shape} and {y.shape}")
        if not self.sample_time > 0.0:
            raise ValueError(f"sample_time must be > 0 s, got {self.sample_time}")
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y", y)

    @property
    def n_samples(self) -> int:
        return len(self.u)

    @property
    def time(self) -> np.ndarray:
        """Experiment time of every sample [s], shape (N,)."""
        return self.start_time + self.sample_time * np.arange(self.n_samples)

    def segment(self, t_start: float, t_end: float) -> IoData:
        """The samples with experiment time in the half-open interval [t_start, t_end) [s]."""
        first = self._index_at(t_start)
        stop = self._index_at(t_end)
        if stop <= first:
            raise ValueError(f"segment [{t_start}, {t_end}) s holds no sample of the record "
                             f"[{self.start_time}, {self.time[-1] if self.n_samples else self.start_time}] s")
        return IoData(self.u[first:stop], self.y[first:stop], self.sample_time,
                      self.start_time + first * self.sample_time)

    def split(self, training: tuple[float, float] = (0.0, 20.0),
              validation: tuple[float, float] = (20.0, 40.0)) -> tuple[IoData, IoData]:
        """Training and validation segments (half-open time intervals [s]).

        Raises ValueError if the intervals overlap, so the two segments never
        share a sample.
        """
        for name, (t0, t1) in (("training", training), ("validation", validation)):
            if not t1 > t0:
                raise ValueError(f"{name} interval must have end > start, got {(t0, t1)} s")
        if training[0] < validation[1] and validation[0] < training[1]:
            raise ValueError(f"training interval {training} s and validation interval "
                             f"{validation} s overlap")
        return self.segment(*training), self.segment(*validation)

    def _index_at(self, t: float) -> int:
        """Index of the first sample at or after time t, clipped to [0, N]."""
        index = math.ceil((t - self.start_time) / self.sample_time - 1e-9)
        return min(max(index, 0), self.n_samples)


def require_identifiable(data: IoData, n_parameters: int, max_lag: int, model: str) -> None:
    """Check that `data` can be used to fit a model; raise ValueError naming the problem.

    Parameters
    ----------
    data : IoData
        The training data.
    n_parameters : int
        Number of free parameters of the model [-].
    max_lag : int
        Largest lag of the model's regressor [samples]; the first `max_lag`
        samples only serve as initial conditions.
    model : str
        Name of the model, used in the messages.
    """
    for name, values in (("u", data.u), ("y", data.y)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            shown = ", ".join(f"{i} (t = {data.start_time + i * data.sample_time:.4g} s)"
                              for i in bad[:5])
            more = f" and {bad.size - 5} more" if bad.size > 5 else ""
            raise ValueError(f"{model}: column '{name}' has non-finite values (NaN or inf) "
                             f"at row {shown}{more}")
    needed = max_lag + n_parameters
    if data.n_samples < needed:
        raise ValueError(f"{model}: too few samples: {data.n_samples} given, at least {needed} "
                         f"needed ({max_lag} initial conditions + {n_parameters} parameters)")
    if np.ptp(data.u) == 0.0:
        raise ValueError(f"{model}: input u is constant ({data.u[0]} V over all "
                         f"{data.n_samples} samples): no excitation, the model cannot be identified")


@dataclass(frozen=True)
class RawRecord:
    """A measured experiment in physical variables, as saved to and loaded from CSV.

    Attributes
    ----------
    time : numpy.ndarray
        Sample times [s], uniformly spaced, shape (N,).
    valve_voltage : numpy.ndarray
        Valve command U [V], shape (N,).
    joint_angle : numpy.ndarray
        Measured joint angle theta [deg], shape (N,).
    """

    time: np.ndarray
    valve_voltage: np.ndarray
    joint_angle: np.ndarray

    def __post_init__(self) -> None:
        arrays = [np.asarray(a, dtype=float) for a in (self.time, self.valve_voltage, self.joint_angle)]
        if any(a.ndim != 1 for a in arrays) or len({a.shape for a in arrays}) != 1:
            raise ValueError("time, valve_voltage and joint_angle must be 1-D arrays of equal "
                             f"length, got shapes {[a.shape for a in arrays]}")
        if arrays[0].size < 2:
            raise ValueError(f"a record needs at least 2 samples, got {arrays[0].size}")
        steps = np.diff(arrays[0])
        if not np.isfinite(arrays[0]).all() or not (steps > 0).all() or np.ptp(steps) > 1e-6 * steps.mean():
            raise ValueError("time must be finite, increasing and uniformly spaced")
        for name, a in zip(("time", "valve_voltage", "joint_angle"), arrays):
            object.__setattr__(self, name, a)

    @property
    def sample_time(self) -> float:
        """Sample time [s]."""
        return float((self.time[-1] - self.time[0]) / (len(self.time) - 1))

    def deviations(self, operating_voltage: float = 5.0) -> IoData:
        """Deviation data ``u = U - operating_voltage``, ``y = theta - theta(0)`` (models.md E.1)."""
        return IoData(self.valve_voltage - operating_voltage,
                      self.joint_angle - self.joint_angle[0],
                      self.sample_time, float(self.time[0]))

    def save_csv(self, path: str | Path) -> None:
        """Write the record as CSV with the header `RAW_COLUMNS`, full float precision."""
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(RAW_COLUMNS)
            for row in zip(self.time, self.valve_voltage, self.joint_angle):
                writer.writerow([repr(float(v)) for v in row])

    @classmethod
    def load_csv(cls, path: str | Path) -> RawRecord:
        """Read a CSV written by `save_csv` (columns found by name, any order)."""
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ValueError(f"{path}: empty file")
            header = [h.strip() for h in header]
            missing = [c for c in RAW_COLUMNS if c not in header]
            if missing:
                raise ValueError(f"{path}: missing column(s) {missing}; header is {header}")
            columns = [header.index(c) for c in RAW_COLUMNS]
            rows = []
            for line_number, row in enumerate(reader, start=2):
                try:
                    rows.append([float(row[i]) for i in columns])
                except (ValueError, IndexError) as exc:
                    raise ValueError(f"{path}: line {line_number}: cannot read {row}: {exc}") from None
        values = np.array(rows, dtype=float).reshape(-1, len(RAW_COLUMNS))
        return cls(values[:, 0], values[:, 1], values[:, 2])
