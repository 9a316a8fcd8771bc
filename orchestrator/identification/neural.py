"""Neural ARX-type models NNARX, NNOE, NNARMAX (seed 002, models.md E.4).

One hidden layer of `hidden_units` neurons and a linear output (seed 002 eq. (3.3))::

    yhat_s(k) = w2 . act(W1 x(k) + b1) + b2

on scaled signals ``u_s = u / u_scale`` (0.5 V) and ``y_s = y / y_scale``
(std of the training output). The regressor x(k), with na = nb = 2, nk = 1:

- NNARX:   [y(k-1), y(k-2), u(k-1), u(k-2)], measured outputs (one-step error);
- NNOE:    [yhat(k-1), yhat(k-2), u(k-1), u(k-2)], the model's own output (simulation error);
- NNARMAX: the NNARX regressor plus [eps(k-1), eps(k-2)], eps = y - yhat.

Training is Levenberg-Marquardt (`scipy.optimize.least_squares(method='lm')`) on
the model's own residual, with an analytic Jacobian: back-propagation through
the layer, and for the recurrent NNOE / NNARMAX a forward sensitivity
recursion through the fed-back output.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from orchestrator.identification.arx import ArxModel, arx_max_lag, bounded_error
from orchestrator.identification.data import IoData, require_identifiable

#: progress(done, total, status): called after each Jacobian evaluation
ProgressCallback = Callable[[int, int, str], None]

STRUCTURES = ("nnarx", "nnoe", "nnarmax")
ACTIVATIONS = ("tanh", "linear")


@dataclass(frozen=True, eq=False)
class NeuralModel:
    """A trained one-hidden-layer network used as an NNARX, NNOE or NNARMAX model.

    Attributes
    ----------
    structure : str
        'nnarx', 'nnoe' or 'nnarmax'.
    hidden_weights : numpy.ndarray
        W1, shape (hidden_units, n_inputs), on scaled regressors.
    hidden_bias : numpy.ndarray
        b1, shape (hidden_units,).
    output_weights : numpy.ndarray
        w2, shape (hidden_units,).
    output_bias : float
        b2 [scaled output].
    activation : str
        Hidden activation, 'tanh' or 'linear'.
    u_scale : float
        Input scale [V]: u_s = u / u_scale.
    y_scale : float
        Output scale [deg]: y_s = y / y_scale.
    na, nb, nk : int
        Output lags, input lags and input delay [samples] (NNARMAX: na error lags too).
    sample_time : float
        Sample time [s].
    """

    structure: str
    hidden_weights: np.ndarray
    hidden_bias: np.ndarray
    output_weights: np.ndarray
    output_bias: float
    activation: str = "tanh"
    u_scale: float = 0.5
    y_scale: float = 1.0
    na: int = 2
    nb: int = 2
    nk: int = 1
    sample_time: float = 0.01

    @property
    def hidden_units(self) -> int:
        return len(self.output_weights)

    @property
    def max_lag(self) -> int:
        """Number of leading samples used as initial conditions [samples]."""
        return arx_max_lag(self.na, self.nb, self.nk)

    def _network(self) -> _Network:
        return _Network(self.structure, self.hidden_units, self.activation, True,
                        self.na, self.nb, self.nk)

    def _parameters(self) -> np.ndarray:
        return self._network().pack(self.hidden_weights, self.hidden_bias,
                                    self.output_weights, self.output_bias)

    def simulate(self, data: IoData) -> np.ndarray:
        """Free-run response [deg], shape (N): own output fed back, NNARMAX with eps = 0.

        The first `max_lag` samples are the measured ``data.y``.
        """
        y_s = self._network().recursive_outputs(self._parameters(), data.u / self.u_scale,
                                                data.y / self.y_scale, free_run=True)
        return y_s * self.y_scale

    def predict(self, data: IoData) -> np.ndarray:
        """One-step-ahead prediction [deg], shape (N), from measured past outputs.

        NNARX and NNOE apply the network to ``[y(k-1), y(k-2), u(k-1), u(k-2)]``
        with measured y; NNARMAX runs its predictor with the error feedback
        eps = y - yhat. The first `max_lag` samples are the measured ``data.y``.
        """
        network, parameters = self._network(), self._parameters()
        u_s, y_s = data.u / self.u_scale, data.y / self.y_scale
        if self.structure == "nnarmax":
            predicted = network.recursive_outputs(parameters, u_s, y_s, free_run=False)
        else:
            regressors = _lagged(np.zeros_like(y_s), y_s, u_s, self.na, self.nb, self.nk, False)
            predicted = np.r_[y_s[: self.max_lag], network.outputs(parameters, regressors)]
        return predicted * self.y_scale

    def equivalent_arx(self) -> ArxModel:
        """The ARX model equal to a linear-activation NNARX/NNOE network without offset.

        With act(z) = z the network is ``yhat_s = (w2 W1) x + (w2 . b1 + b2)``;
        without offset its coefficients on the scaled regressor give
        ``a_i = -c_i`` and ``b_j = c_(na+j) y_scale / u_scale``.
        """
        if self.activation != "linear" or self.structure == "nnarmax":
            raise ValueError("equivalent_arx needs a linear-activation NNARX or NNOE network, "
                             f"got {self.activation!r} {self.structure}")
        offset = float(self.output_weights @ self.hidden_bias + self.output_bias)
        if offset != 0.0:
            raise ValueError(f"equivalent_arx needs a network without offset, got {offset}")
        coefficients = self.output_weights @ self.hidden_weights
        a = -coefficients[: self.na]
        b = coefficients[self.na:] * self.y_scale / self.u_scale
        return ArxModel(tuple(a), tuple(b), self.nk, self.sample_time)

    def to_dict(self) -> dict:
        """Plain-data description (JSON-ready) of the model and its weights."""
        return {
            "structure": self.structure, "activation": self.activation,
            "hidden_units": self.hidden_units, "na": self.na, "nb": self.nb, "nk": self.nk,
            "u_scale_V": self.u_scale, "y_scale_deg": self.y_scale,
            "hidden_weights": self.hidden_weights.tolist(),
            "hidden_bias": self.hidden_bias.tolist(),
            "output_weights": self.output_weights.tolist(),
            "output_bias": self.output_bias,
        }


class _Network:
    """Parameter packing, forward pass and analytic derivatives of one network shape."""

    def __init__(self, structure: str, hidden_units: int, activation: str, bias: bool,
                 na: int, nb: int, nk: int):
        if structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"hidden_activation must be one of {ACTIVATIONS}, got {activation!r}")
        if hidden_units < 1:
            raise ValueError(f"hidden_units must be >= 1, got {hidden_units}")
        self.structure, self.activation, self.bias = structure, activation, bias
        self.na, self.nb, self.nk = na, nb, nk
        self.hidden_units = hidden_units
        self.n_inputs = na + nb + (na if structure == "nnarmax" else 0)
        self.max_lag = arx_max_lag(na, nb, nk)
        self.n_parameters = hidden_units * (self.n_inputs + 1) + (hidden_units + 1 if bias else 0)

    def pack(self, hidden_weights, hidden_bias, output_weights, output_bias) -> np.ndarray:
        parts = [np.ravel(hidden_weights), np.ravel(output_weights)]
        if self.bias:
            parts += [np.ravel(hidden_bias), [output_bias]]
        return np.concatenate(parts).astype(float)

    def unpack(self, parameters: np.ndarray):
        """(W1, b1, w2, b2) from the parameter vector; zero biases if `bias` is False."""
        nh, n_in = self.hidden_units, self.n_inputs
        hidden_weights = parameters[: nh * n_in].reshape(nh, n_in)
        output_weights = parameters[nh * n_in: nh * (n_in + 1)]
        if self.bias:
            hidden_bias = parameters[nh * (n_in + 1): nh * (n_in + 2)]
            output_bias = float(parameters[-1])
        else:
            hidden_bias, output_bias = np.zeros(nh), 0.0
        return hidden_weights, hidden_bias, output_weights, output_bias

    def _hidden(self, z: np.ndarray) -> np.ndarray:
        return np.tanh(z) if self.activation == "tanh" else z

    def outputs(self, parameters: np.ndarray, regressors: np.ndarray) -> np.ndarray:
        """Network output for each row of `regressors` (M, n_inputs), shape (M,)."""
        w1, b1, w2, b2 = self.unpack(parameters)
        return self._hidden(regressors @ w1.T + b1) @ w2 + b2

    def gradients(self, parameters: np.ndarray, regressors: np.ndarray):
        """Back-propagated derivatives of the output for each regressor row.

        Returns
        -------
        d_parameters : numpy.ndarray
            d output / d parameters, shape (M, n_parameters).
        d_inputs : numpy.ndarray
            d output / d regressor, shape (M, n_inputs).
        """
        w1, b1, w2, _ = self.unpack(parameters)
        hidden = self._hidden(regressors @ w1.T + b1)
        slope = 1.0 - hidden ** 2 if self.activation == "tanh" else np.ones_like(hidden)
        back = slope * w2                                  # d output / d z, (M, nh)
        columns = [(back[:, :, None] * regressors[:, None, :]).reshape(len(regressors), -1), hidden]
        if self.bias:
            columns += [back, np.ones((len(regressors), 1))]
        return np.hstack(columns), back @ w1

    def recursive_outputs(self, parameters: np.ndarray, u_s: np.ndarray, y_s: np.ndarray,
                          free_run: bool) -> np.ndarray:
        """Run the model sample by sample (scaled signals), shape (N,).

        ``free_run=True``: own output fed back, NNARMAX errors set to 0 (simulation).
        ``free_run=False``: the model's training predictor (NNOE: own output fed
        back; NNARMAX: measured outputs and eps = y - yhat; NNARX: measured outputs).
        """
        return self._recursion(parameters, u_s, y_s, free_run)[0]

    def _recursion(self, parameters, u_s, y_s, free_run):
        """Outputs and the regressor rows used, for samples max_lag..N-1."""
        w1, b1, w2, b2 = self.unpack(parameters)
        na, nb, nk, n0 = self.na, self.nb, self.nk, self.max_lag
        own_output = free_run or self.structure == "nnoe"
        with_errors = self.structure == "nnarmax" and not free_run
        outputs = y_s.astype(float).copy()
        errors = np.zeros_like(outputs)
        regressors = _lagged(errors, outputs, u_s, na, nb, nk, self.structure == "nnarmax")
        fed_back = outputs if own_output else y_s
        for row, k in enumerate(range(n0, len(outputs))):
            x = regressors[row]
            x[:na] = fed_back[k - na: k][::-1]
            if with_errors:
                x[na + nb:] = errors[k - na: k][::-1]
            outputs[k] = self._hidden(w1 @ x + b1) @ w2 + b2
            if with_errors:
                errors[k] = y_s[k] - outputs[k]
        return outputs, regressors

    def residuals_and_jacobian(self, parameters, u_s, y_s, with_jacobian=True):
        """Training residual y_s - yhat_s over samples max_lag..N-1, and its Jacobian.

        NNARX: one-step error (batch). NNOE / NNARMAX: the recursive predictor;
        its output sensitivity S(k) = d yhat(k)/d parameters obeys
        ``S(k) = D(k) + sum_i g_i(k) S(k-i)`` with D the direct derivative and g_i
        the derivative with respect to the fed-back input i (for NNARMAX the
        error input, whose derivative is -S).
        """
        n0, na, nb = self.max_lag, self.na, self.nb
        if self.structure == "nnarx":
            regressors = _lagged(np.zeros_like(y_s), y_s, u_s, na, self.nb, self.nk, False)
            residual = y_s[n0:] - self.outputs(parameters, regressors)
            if not with_jacobian:
                return residual, None
            return residual, -self.gradients(parameters, regressors)[0]
        # A linear-activation network can be unstable in a trial step; its output
        # overflows, and the bounded residual and zeroed Jacobian make LM reject the step.
        with np.errstate(over="ignore", invalid="ignore"):
            outputs, regressors = self._recursion(parameters, u_s, y_s, free_run=False)
            residual = bounded_error(y_s[n0:] - outputs[n0:])
            if not with_jacobian:
                return residual, None
            direct, d_inputs = self.gradients(parameters, regressors)
            feedback_gain = d_inputs[:, :na] if self.structure == "nnoe" else -d_inputs[:, na + nb:]
            sensitivity = np.zeros((len(outputs), self.n_parameters))
            for row, k in enumerate(range(n0, len(outputs))):
                s = direct[row].copy()
                for i in range(1, na + 1):  # S is zero over the initial conditions
                    s += feedback_gain[row, i - 1] * sensitivity[k - i]
                sensitivity[k] = s
        return residual, -np.nan_to_num(sensitivity[n0:], nan=0.0, posinf=0.0, neginf=0.0)


def _lagged(errors, outputs, u_s, na, nb, nk, with_errors) -> np.ndarray:
    """Regressor rows for samples max_lag..N-1: [out(k-1..k-na), u(k-nk..), err(k-1..k-na)]."""
    n0, n = arx_max_lag(na, nb, nk), len(outputs)
    columns = [outputs[n0 - i: n - i] for i in range(1, na + 1)]
    columns += [u_s[n0 - nk - j: n - nk - j] for j in range(nb)]
    if with_errors:
        columns += [errors[n0 - i: n - i] for i in range(1, na + 1)]
    return np.column_stack(columns).astype(float)


def train_neural(data: IoData, structure: str = "nnarx", hidden_units: int = 5,
                 hidden_activation: str = "tanh", bias: bool = True,
                 initial: NeuralModel | None = None, random_starts: int = 2,
                 initial_std: float = 0.3, max_nfev: int = 100, tolerance: float = 1e-8,
                 seed: int | None = 0, na: int = 2, nb: int = 2, nk: int = 1,
                 progress: ProgressCallback | None = None) -> NeuralModel:
    """Train an NNARX, NNOE or NNARMAX model by Levenberg-Marquardt (models.md E.4).

    Parameters
    ----------
    data : IoData
        Training data (u [V], y [deg]).
    structure : str
        'nnarx', 'nnoe' or 'nnarmax'.
    hidden_units : int
        Number of hidden neurons (seed 002: 5 or 10).
    hidden_activation : str
        'tanh' (seed 002) or 'linear' (then NNARX is an ARX model).
    bias : bool
        Give the hidden and output neurons biases.
    initial : NeuralModel, optional
        Start from these weights (e.g. a trained NNARX for NNOE / NNARMAX,
        models.md E.4); NNARMAX error inputs start at weight 0. Its scales are kept.
    random_starts : int
        Further starts from weights drawn from N(0, initial_std^2).
    initial_std : float
        Standard deviation of random initial weights [-].
    max_nfev : int
        LM limit on residual evaluations per start.
    tolerance : float
        ftol = xtol = gtol of `least_squares`.
    seed : int or None
        Seed of the numpy Generator for the random starts.
    na, nb, nk : int
        Lags and input delay [samples] (ignored when `initial` is given).
    progress : callable, optional
        ``progress(done, total, status)`` after each Jacobian evaluation.

    Returns
    -------
    NeuralModel
        The start with the lowest training cost.
    """
    if initial is not None:
        na, nb, nk = initial.na, initial.nb, initial.nk
    network = _Network(structure, hidden_units, hidden_activation, bias, na, nb, nk)
    require_identifiable(data, network.n_parameters, network.max_lag, structure)
    starts, u_scale, y_scale = _starts_and_scales(network, data, initial, random_starts, initial_std, seed)
    u_s, y_s = data.u / u_scale, data.y / y_scale

    total = max_nfev * len(starts)
    start_number, jacobians_in_start = 0, 0

    def residuals(p):
        return network.residuals_and_jacobian(p, u_s, y_s, with_jacobian=False)[0]

    def jacobian(p):
        nonlocal jacobians_in_start
        jacobians_in_start += 1
        if progress is not None:
            done = min(start_number * max_nfev + jacobians_in_start, total)
            progress(done, total, f"start {start_number + 1}/{len(starts)}")
        return network.residuals_and_jacobian(p, u_s, y_s)[1]

    best = None
    for start_number, start in enumerate(starts):
        jacobians_in_start = 0
        solution = least_squares(residuals, start, jac=jacobian, method="lm", max_nfev=max_nfev,
                                 ftol=tolerance, xtol=tolerance, gtol=tolerance)
        if best is None or solution.cost < best.cost:
            best = solution
    if progress is not None:
        progress(total, total, f"start {len(starts)}/{len(starts)}")
    w1, b1, w2, b2 = network.unpack(best.x)
    return NeuralModel(structure, w1.copy(), b1.copy(), w2.copy(), b2, hidden_activation,
                       u_scale, y_scale, na, nb, nk, data.sample_time)


def _starts_and_scales(network: _Network, data: IoData, initial: NeuralModel | None, random_starts: int,
                       initial_std: float, seed: int | None) -> tuple[list, float, float]:
    """The initial weight vectors of `train_neural` (`initial`'s first, then `random_starts`
    draws from N(0, initial_std^2)) and the input and output scales [V], [deg]."""
    starts = []
    if initial is not None:
        u_scale, y_scale = initial.u_scale, initial.y_scale
        starts.append(_start_from(network, initial))
    else:
        u_scale, y_scale = 0.5, float(np.std(data.y))
        if y_scale == 0.0:
            raise ValueError(f"{network.structure}: output y is constant ({data.y[0]} deg): "
                             "nothing to fit and no output scale")
    if random_starts < 0 or (random_starts == 0 and not starts):
        raise ValueError(f"random_starts must be >= 1 without an initial model, got {random_starts}")
    rng = np.random.default_rng(seed)
    starts += [rng.normal(0.0, initial_std, network.n_parameters) for _ in range(random_starts)]
    return starts, u_scale, y_scale


def _start_from(network: _Network, initial: NeuralModel) -> np.ndarray:
    """Parameter vector of `network` holding the weights of `initial` (extra inputs at 0)."""
    source = initial._network()
    if initial.hidden_units != network.hidden_units or initial.activation != network.activation:
        raise ValueError(f"initial model has {initial.hidden_units} {initial.activation} units, "
                         f"the network to train {network.hidden_units} {network.activation}")
    if source.n_inputs > network.n_inputs:
        raise ValueError(f"cannot start a {network.structure} from a {initial.structure}: "
                         "it has more inputs")
    hidden_weights = np.zeros((network.hidden_units, network.n_inputs))
    hidden_weights[:, : source.n_inputs] = initial.hidden_weights
    if not network.bias and (initial.hidden_bias.any() or initial.output_bias != 0.0):
        raise ValueError("initial model has biases, the network to train has none")
    return network.pack(hidden_weights, initial.hidden_bias, initial.output_weights,
                        initial.output_bias)
