"""ARX models: least squares (equation error) and output error by Levenberg-Marquardt.

Model (seed 000 eq. (18), models.md A.1 / E.2), with na = nb = 2, nk = 1 by default::

    y(k) = -a1 y(k-1) - ... - a_na y(k-na) + b1 u(k-nk) + ... + b_nb u(k-nk-nb+1)

y is the joint-angle deviation [deg] and u the valve-voltage deviation [V].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter, lfiltic

from orchestrator.identification.data import IoData, require_identifiable

# Stand-in for a simulation error that overflowed (see `bounded_error`).
_OVERFLOW_ERROR = 1e12


@dataclass(frozen=True)
class ArxModel:
    """A discrete-time ARX model A(q) y = B(q) u.

    Attributes
    ----------
    a : tuple of float
        a1..a_na [-].
    b : tuple of float
        b1..b_nb [deg/V].
    nk : int
        Input delay [samples], >= 1.
    sample_time : float
        Sample time [s].
    """

    a: tuple[float, ...]
    b: tuple[float, ...]
    nk: int = 1
    sample_time: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", tuple(float(v) for v in self.a))
        object.__setattr__(self, "b", tuple(float(v) for v in self.b))
        if len(self.a) < 1 or len(self.b) < 1:
            raise ValueError(f"ARX needs na >= 1 and nb >= 1, got a={self.a}, b={self.b}")
        if self.nk < 1:
            raise ValueError(f"nk must be >= 1 sample, got {self.nk}")

    @classmethod
    def from_theta(cls, theta, na: int = 2, nb: int = 2, nk: int = 1,
                   sample_time: float = 0.01) -> ArxModel:
        """Build from the parameter vector ``[a1..a_na, b1..b_nb]``."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (na + nb,):
            raise ValueError(f"theta must have na + nb = {na + nb} entries, got shape {theta.shape}")
        return cls(tuple(theta[:na]), tuple(theta[na:]), nk, sample_time)

    @property
    def na(self) -> int:
        return len(self.a)

    @property
    def nb(self) -> int:
        return len(self.b)

    @property
    def theta(self) -> np.ndarray:
        """Parameter vector ``[a1..a_na, b1..b_nb]``."""
        return np.array(self.a + self.b)

    @property
    def max_lag(self) -> int:
        """Number of leading samples used as initial conditions [samples]."""
        return arx_max_lag(self.na, self.nb, self.nk)

    @property
    def poles(self) -> np.ndarray:
        """Roots of z^na A(z^-1)."""
        return np.roots(np.r_[1.0, self.a])

    @property
    def is_stable(self) -> bool:
        """True if every pole lies strictly inside the unit circle."""
        return bool(np.all(np.abs(self.poles) < 1.0))

    @property
    def dc_gain(self) -> float:
        """Static gain B(1)/A(1) [deg/V]."""
        return sum(self.b) / (1.0 + sum(self.a))

    def simulate(self, data: IoData) -> np.ndarray:
        """Free-run (simulation) response to ``data.u`` [deg], shape (N,).

        The first `max_lag` samples are the measured ``data.y`` (initial
        conditions); from then on the model feeds back its own output.
        """
        return arx_simulate(self.theta, self.na, self.nb, self.nk, data.u, data.y)

    def predict(self, data: IoData) -> np.ndarray:
        """One-step-ahead prediction from measured past y and u [deg], shape (N,).

        The first `max_lag` samples are copied from ``data.y``.
        """
        regressors, _ = arx_regressors(data.u, data.y, self.na, self.nb, self.nk)
        return np.r_[data.y[: self.max_lag], regressors @ self.theta]


def arx_max_lag(na: int, nb: int, nk: int) -> int:
    """Largest lag in the ARX regressor [samples]."""
    return max(na, nb + nk - 1)


def arx_regressors(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int):
    """Regressor matrix and target of the ARX equation error.

    Returns
    -------
    regressors : numpy.ndarray
        Row for sample k: ``[-y(k-1) .. -y(k-na), u(k-nk) .. u(k-nk-nb+1)]``,
        shape (N - max_lag, na + nb).
    target : numpy.ndarray
        ``y(k)`` for k = max_lag .. N-1, shape (N - max_lag,).
    """
    n0 = arx_max_lag(na, nb, nk)
    n = len(y)
    columns = [-y[n0 - i: n - i] for i in range(1, na + 1)]
    columns += [u[n0 - nk - j: n - nk - j] for j in range(nb)]
    return np.column_stack(columns), y[n0:]


def arx_simulate(theta: np.ndarray, na: int, nb: int, nk: int,
                 u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Free-run ARX response [deg]; the first max_lag samples are taken from `y`."""
    n0 = arx_max_lag(na, nb, nk)
    denominator = np.r_[1.0, theta[:na]]
    numerator = np.r_[np.zeros(nk), theta[na:]]
    # Past outputs and inputs, newest first, for the filter state at sample n0.
    initial_state = lfiltic(numerator, denominator, y[n0 - 1::-1], u[n0 - 1::-1])
    with np.errstate(over="ignore", invalid="ignore"):
        response, _ = lfilter(numerator, denominator, u[n0:], zi=initial_state)
    return np.r_[y[:n0], response]


def simulation_mse(model: ArxModel, data: IoData) -> float:
    """Mean squared simulation error over the non-initial samples [deg^2] (inf if it overflows)."""
    error = data.y[model.max_lag:] - model.simulate(data)[model.max_lag:]
    with np.errstate(over="ignore", invalid="ignore"):
        mse = float(np.mean(error ** 2))
    return mse if np.isfinite(mse) else np.inf


def ls_arx(data: IoData, na: int = 2, nb: int = 2, nk: int = 1) -> ArxModel:
    """Least-squares (equation-error) ARX estimate, models.md E.2.

    Parameters
    ----------
    data : IoData
        Training data (u [V], y [deg]).
    na, nb, nk : int
        Orders and input delay [samples].

    Returns
    -------
    ArxModel
    """
    require_identifiable(data, na + nb, arx_max_lag(na, nb, nk), "ls_arx")
    regressors, target = arx_regressors(data.u, data.y, na, nb, nk)
    theta, *_ = np.linalg.lstsq(regressors, target, rcond=None)
    return ArxModel.from_theta(theta, na, nb, nk, data.sample_time)


def oe_arx(data: IoData, initial: ArxModel | None = None, na: int = 2, nb: int = 2,
           nk: int = 1, max_nfev: int | None = None) -> ArxModel:
    """Output-error ARX: minimise the simulation error by Levenberg-Marquardt.

    Starts from `initial` (default: the LS-ARX estimate, models.md E.2); an
    unstable start has its poles mirrored into the unit circle first, since the
    free-run response of an unstable model says nothing about the data.

    Parameters
    ----------
    data : IoData
        Training data (u [V], y [deg]).
    initial : ArxModel, optional
        Starting model; its orders override `na`, `nb`, `nk`.
    na, nb, nk : int
        Orders and input delay [samples] when no `initial` is given.
    max_nfev : int, optional
        Limit on residual evaluations (scipy default if None).

    Returns
    -------
    ArxModel
    """
    if initial is None:
        initial = ls_arx(data, na, nb, nk)
    na, nb, nk = initial.na, initial.nb, initial.nk
    n0 = initial.max_lag
    require_identifiable(data, na + nb, n0, "oe_arx")
    start = np.r_[stabilised_denominator(initial.a), initial.b]
    u, y = data.u, data.y

    def residuals(theta):
        return bounded_error(y[n0:] - arx_simulate(theta, na, nb, nk, u, y)[n0:])

    def jacobian(theta):
        return -output_sensitivity(theta, na, nb, nk, u, y)[n0:]

    solution = least_squares(residuals, start, jac=jacobian, method="lm", max_nfev=max_nfev)
    return ArxModel.from_theta(solution.x, na, nb, nk, data.sample_time)


def bounded_error(error: np.ndarray) -> np.ndarray:
    """`error` with overflowed entries (inf, nan) replaced by a large finite value.

    An unstable trial step of an output-error fit makes the simulated response
    overflow; a finite stand-in keeps the LM cost finite, so the step is rejected.
    """
    return np.clip(np.nan_to_num(error, nan=_OVERFLOW_ERROR), -_OVERFLOW_ERROR, _OVERFLOW_ERROR)


def output_sensitivity(theta: np.ndarray, na: int, nb: int, nk: int,
                       u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Derivative of the free-run ARX response with respect to theta, shape (N, na + nb).

    Differentiating ``A(q) y_sim = B(q) u`` gives ``A(q) dy_sim/da_i = -q^-i y_sim``
    and ``A(q) dy_sim/db_j = q^-(nk+j-1) u``, filtered from rest at sample max_lag
    (the initial conditions are data, so their derivative is zero).
    """
    n0 = arx_max_lag(na, nb, nk)
    n = len(y)
    simulated = arx_simulate(theta, na, nb, nk, u, y)
    denominator = np.r_[1.0, theta[:na]]
    sensitivity = np.zeros((n, na + nb))
    for i in range(1, na + 1):
        sensitivity[n0:, i - 1] = lfilter([1.0], denominator, -simulated[n0 - i: n - i])
    for j in range(nb):
        sensitivity[n0:, na + j] = lfilter([1.0], denominator, u[n0 - nk - j: n - nk - j])
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(sensitivity, nan=0.0, posinf=0.0, neginf=0.0)


def stabilised_denominator(a) -> np.ndarray:
    """a1..a_na with every pole outside or on the unit circle mirrored to 1/conj(p)."""
    poles = np.roots(np.r_[1.0, a])
    outside = np.abs(poles) >= 1.0
    if not outside.any():
        return np.asarray(a, dtype=float)
    # 1/conj(p) = p/|p|^2; the factor 0.999 keeps a pole on the circle strictly inside.
    poles[outside] = 0.999 * poles[outside] / np.abs(poles[outside]) ** 2
    return np.real(np.poly(poles))[1:]
