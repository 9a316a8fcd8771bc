"""Recursive least squares with exponential forgetting (models.md A.6).

Two numerically equivalent forms of the same estimator:

- ``"covariance"``: the textbook update of the covariance matrix ``P``, kept
  symmetric after every step;
- ``"ud"``: Bierman's factorisation ``P = U diag(d) U^T`` (``U`` unit upper
  triangular), which never loses positive definiteness.

Both bound the trace of ``P`` (covariance bounding against estimator wind-up when
the regressor is not exciting and ``P`` grows like ``1/lambda^k``). Along a run both
forms give the same estimates to rounding. An optional dead zone skips every sample
whose a-priori error is within the measurement's own noise or quantisation, so
that the estimate does not wander while the loop holds still (models.md A.6).

The estimator is transactional: an update that would produce a non-finite
estimate or covariance raises ``ValueError`` and leaves the state unchanged.
"""
from __future__ import annotations

import math

import numpy as np

RLS_FORMS = ("covariance", "ud")


class RecursiveLeastSquares:
    """RLS estimator of ``theta`` in ``y(k) = phi(k) . theta + e(k)``.

    Parameters
    ----------
    initial_parameters : array_like, shape (n,)
        Start estimate ``theta(0)``; ``n`` is the number of parameters.
    forgetting_factor : float
        lambda in (0, 1]; 1 means no forgetting [-]. The tuning values have no defaults
        here: the controller that uses the estimator owns them (`fmus.str_pp_controller.str_pp.PARAMETERS`).
    initial_covariance : float
        p0 > 0, the start covariance is ``P(0) = p0 I`` [units of theta squared
        per unit of y squared].
    trace_bound : float
        tr_max > 0: after every update ``P`` is scaled down so that
        ``trace(P) <= tr_max``. ``math.inf`` disables the bound. Must not be below
        ``n * p0``, so that the start covariance is the one asked for.
    form : {"covariance", "ud"}
        Which of the two equivalent updates to use.
    dead_zone : float
        e_dz >= 0: a sample whose a-priori error satisfies ``|e| <= e_dz`` leaves
        the estimate and the covariance unchanged [units of y]; 0 (default) updates
        on every sample.

    Raises
    ------
    ValueError
        Naming the offending parameter.
    """

    def __init__(
        self,
        initial_parameters,
        forgetting_factor: float,
        initial_covariance: float,
        trace_bound: float,
        form: str = "covariance",
        dead_zone: float = 0.0,
    ) -> None:
        theta0 = np.array(initial_parameters, dtype=float)
        if theta0.ndim != 1 or theta0.size == 0 or not np.all(np.isfinite(theta0)):
            raise ValueError(
                f"initial_parameters must be a non-empty 1-D array of finite floats, got {initial_parameters!r}"
            )
        if not (0.0 < forgetting_factor <= 1.0):
            raise ValueError(f"forgetting_factor must be in (0, 1], got {forgetting_factor!r}")
        if not (math.isfinite(initial_covariance) and initial_covariance > 0.0):
            raise ValueError(f"initial_covariance must be finite and > 0, got {initial_covariance!r}")
        if not (trace_bound > 0.0):  # also refuses NaN
            raise ValueError(f"trace_bound must be > 0, got {trace_bound!r}")
        if trace_bound < theta0.size * initial_covariance:
            raise ValueError(
                f"trace_bound ({trace_bound!r}) is below the trace of the start covariance "
                f"n * initial_covariance = {theta0.size * initial_covariance!r}"
            )
        if form not in RLS_FORMS:
            raise ValueError(f"form must be one of {RLS_FORMS}, got {form!r}")
        if not (math.isfinite(dead_zone) and dead_zone >= 0.0):
            raise ValueError(f"dead_zone must be finite and >= 0, got {dead_zone!r}")
        self.dead_zone = float(dead_zone)
        self.forgetting_factor = float(forgetting_factor)
        self.initial_covariance = float(initial_covariance)
        self.trace_bound = float(trace_bound)
        self.form = form
        self._theta0 = theta0
        self.reset()

    @property
    def n_parameters(self) -> int:
        return self._theta0.size

    @property
    def state_size(self) -> int:
        """Length of the flat state vector of `get_state`."""
        n = self.n_parameters
        return n + n * n + (n if self.form == "ud" else 0)

    @property
    def parameters(self) -> np.ndarray:
        """Current estimate theta, shape (n,) (a copy)."""
        return self._theta.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Current covariance P, shape (n, n) (a copy; ``U diag(d) U^T`` in the UD form)."""
        if self.form == "ud":
            return (self._U * self._d) @ self._U.T
        return self._P.copy()

    def reset(self) -> None:
        """Return to ``theta(0)`` and ``P(0) = p0 I``."""
        n = self.n_parameters
        self._theta = self._theta0.copy()
        if self.form == "ud":
            self._U = np.eye(n)
            self._d = np.full(n, self.initial_covariance)
        else:
            self._P = self.initial_covariance * np.eye(n)

    def update(self, regressor, measurement: float) -> float:
        """One RLS step with regressor phi(k) and measurement y(k).

        Parameters
        ----------
        regressor : array_like, shape (n,)
            phi(k).
        measurement : float
            y(k).

        Returns
        -------
        float
            The a-priori prediction error ``y(k) - phi(k) . theta(k-1)`` (also when
            the dead zone skipped the update).

        Raises
        ------
        ValueError
            If an input is not finite or the update overflows; the state is then
            unchanged.
        """
        phi = np.asarray(regressor, dtype=float)
        if phi.shape != (self.n_parameters,):
            raise ValueError(f"regressor must have shape ({self.n_parameters},), got {phi.shape}")
        if not (np.isfinite(phi).all() and math.isfinite(measurement)):
            raise ValueError(f"non-finite RLS input: regressor={phi.tolist()}, measurement={measurement!r}")
        try:
            # any overflow, even one that would leave a finite but meaningless result
            # (an infinite denominator gives a zero gain), refuses the sample
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                error = float(measurement - phi @ self._theta)
                if self.dead_zone > 0.0 and abs(error) <= self.dead_zone:
                    return error
                if self.form == "ud":
                    self._theta, self._U, self._d = self._ud_update(phi, error)
                else:
                    self._theta, self._P = self._covariance_update(phi, error)
        except FloatingPointError as overflow:
            raise ValueError(
                f"RLS update overflowed ({overflow}) for regressor={phi.tolist()}, "
                f"measurement={measurement!r}; state unchanged"
            ) from None
        return error

    def _covariance_update(self, phi: np.ndarray, error: float):
        # models.md A.6, covariance form
        lam = self.forgetting_factor
        P_phi = self._P @ phi
        gain = P_phi / (lam + phi @ P_phi)
        theta = self._theta + gain * error
        P = (self._P - gain[:, np.newaxis] * P_phi) / lam  # the outer product gain P_phi^T
        P = 0.5 * (P + P.T)
        trace = np.trace(P)
        if trace > self.trace_bound:
            P *= self.trace_bound / trace
        return theta, P

    def _ud_update(self, phi: np.ndarray, error: float):
        # models.md A.6, Bierman UD form with the forgetting folded into d
        lam = self.forgetting_factor
        U = self._U.copy()
        d = self._d.copy()
        f = U.T @ phi
        g = d * f
        gain = np.zeros_like(phi)
        alpha = lam
        for j in range(phi.size):
            alpha_prev = alpha
            alpha = alpha_prev + f[j] * g[j]
            d[j] *= alpha_prev / (alpha * lam)
            if j > 0:
                nu = -f[j] / alpha_prev
                u_old = U[:j, j].copy()
                U[:j, j] = u_old + gain[:j] * nu
                gain[:j] += u_old * g[j]
            gain[j] = g[j]
        theta = self._theta + gain * (error / alpha)
        trace = float(np.sum(d * np.sum(U * U, axis=0)))  # trace(U D U^T)
        if trace > self.trace_bound:
            d *= self.trace_bound / trace
        return theta, U, d

    def snapshot(self) -> tuple:
        """The state, cheaply (an update replaces the arrays, never writes into them); `get_state`
        is the complete, serialisable form."""
        if self.form == "ud":
            return self._theta, self._U, self._d
        return self._theta, self._P

    def restore_snapshot(self, snapshot: tuple) -> None:
        """Go back to a `snapshot`."""
        if self.form == "ud":
            self._theta, self._U, self._d = snapshot
        else:
            self._theta, self._P = snapshot

    def get_state(self) -> np.ndarray:
        """Complete state as a flat float array: theta, then P (row-major), or U (row-major) and d."""
        if self.form == "ud":
            return np.concatenate([self._theta, self._U.ravel(), self._d])
        return np.concatenate([self._theta, self._P.ravel()])

    def set_state(self, state) -> None:
        """Restore a state produced by `get_state` of an estimator of the same form and size."""
        x = np.array(state, dtype=float)
        if x.shape != (self.state_size,):
            raise ValueError(f"RLS state must have shape ({self.state_size},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("RLS state contains non-finite values")
        n = self.n_parameters
        self._theta = x[:n].copy()
        if self.form == "ud":
            self._U = x[n : n + n * n].reshape(n, n).copy()
            self._d = x[n + n * n :].copy()
        else:
            self._P = x[n:].reshape(n, n).copy()
