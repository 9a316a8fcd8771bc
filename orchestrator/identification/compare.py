"""Fit every identification method on the training half, compare on the validation half.

models.md E.5: on the validation segment report the free-run simulation fit
``100 (1 - ||y - yhat_sim|| / ||y - mean(y)||)`` % and the one-step-ahead RMSE
of each model's predictor, and rank by the simulation fit (with Ts = 10 ms every
one-step predictor looks good, so one-step error does not separate the models).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from orchestrator.identification.arx import ArxModel, ls_arx, oe_arx
from orchestrator.identification.data import IoData
from orchestrator.identification.genetic import GaSettings, mga_arx
from orchestrator.identification.neural import NeuralModel, train_neural

#: every method `identify` knows, in report order; 'mga_lm' is the GA best polished by OE-LM
METHODS = ("ls_arx", "oe_arx", "mga", "mga_lm", "nnarx", "nnoe", "nnarmax")
#: the methods run when none are named (models.md E.6)
DEFAULT_METHODS = ("ls_arx", "oe_arx", "mga", "nnarx", "nnoe", "nnarmax")
ARX_METHODS = ("ls_arx", "oe_arx", "mga", "mga_lm")

#: progress(method, done, total, status)
MethodProgress = Callable[[str, int, int, str], None]

Model = ArxModel | NeuralModel


@dataclass(frozen=True)
class IdentificationSettings:
    """Settings of the identification run (defaults: models.md E.3, E.4).

    Attributes
    ----------
    ga : GaSettings
        Modified-GA settings.
    hidden_units : int
        Hidden neurons of the neural models.
    hidden_activation : str
        'tanh' or 'linear'.
    nn_max_nfev : int
        LM evaluations per neural training start.
    nn_random_starts : int
        Random starts of NNARX (and of NNOE / NNARMAX when not started from NNARX).
    nn_start_from_nnarx : bool
        Start NNOE and NNARMAX from the trained NNARX weights (models.md E.4).
    seed : int
        Seed of the GA and of the random network weights.
    """

    ga: GaSettings = field(default_factory=GaSettings)
    hidden_units: int = 5
    hidden_activation: str = "tanh"
    nn_max_nfev: int = 100
    nn_random_starts: int = 2
    nn_start_from_nnarx: bool = True
    seed: int = 0


def fit_percent(measured: np.ndarray, modelled: np.ndarray) -> float:
    """Normalised fit ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%] (models.md E.5)."""
    spread = np.linalg.norm(measured - measured.mean())
    if spread == 0.0:
        raise ValueError("fit_percent: the measured output is constant")
    with np.errstate(over="ignore", invalid="ignore"):
        value = 100.0 * (1.0 - np.linalg.norm(measured - modelled) / spread)
    return float(value) if np.isfinite(value) else -np.inf


def rmse(measured: np.ndarray, modelled: np.ndarray) -> float:
    """Root-mean-square difference [units of the inputs]."""
    with np.errstate(over="ignore", invalid="ignore"):
        value = np.sqrt(np.mean((measured - modelled) ** 2))
    return float(value) if np.isfinite(value) else np.inf


def evaluate(model: Model, data: IoData) -> dict[str, float]:
    """Simulation fit [%], simulation RMSE [deg], fitness 1/MSE [1/deg^2] and one-step RMSE [deg].

    Computed over the samples after the model's initial conditions.
    """
    n0 = model.max_lag
    measured = data.y[n0:]
    simulated = model.simulate(data)[n0:]
    predicted = model.predict(data)[n0:]
    simulation_rmse = rmse(measured, simulated)
    return {
        "sim_fit_pct": fit_percent(measured, simulated),
        "sim_rmse_deg": simulation_rmse,
        "sim_fitness": 1.0 / simulation_rmse ** 2 if simulation_rmse > 0 else np.inf,
        "one_step_rmse_deg": rmse(measured, predicted),
    }


@dataclass
class IdentificationResult:
    """Models and their metrics.

    Attributes
    ----------
    models : dict
        Method name -> fitted model.
    metrics : dict
        Method name -> ``{"val_sim_fit_pct", "val_one_step_rmse_deg", "val_sim_rmse_deg",
        "train_sim_fit_pct", "train_sim_fitness", "fit_time_s"}``.
    training, validation : IoData
        The data used.
    settings : IdentificationSettings
    details : dict
        Method name -> extra facts (e.g. the GA's fitness history).
    """

    models: dict[str, Model]
    metrics: dict[str, dict[str, float]]
    training: IoData
    validation: IoData
    settings: IdentificationSettings
    details: dict[str, dict] = field(default_factory=dict)

    @property
    def ranking(self) -> list[str]:
        """Method names, best validation simulation fit first."""
        return sorted(self.metrics, key=lambda m: self.metrics[m]["val_sim_fit_pct"], reverse=True)

    def best_arx(self) -> tuple[str, ArxModel]:
        """The best-ranked ARX model (for STR-PP initial parameters)."""
        for name in self.ranking:
            if isinstance(self.models[name], ArxModel):
                return name, self.models[name]
        raise ValueError("no ARX model was identified")

    def to_dict(self) -> dict:
        """JSON-ready result: ``{"models": {name: {metrics..., "theta" | "params"}}, ...}``."""
        models = {}
        for name in self.models:
            model = self.models[name]
            entry = dict(self.metrics[name])
            if isinstance(model, ArxModel):
                entry["theta"] = dict(zip(_theta_names(model), model.theta.tolist()))
                entry["nk"] = model.nk
                entry["stable"] = model.is_stable
            else:
                entry["params"] = model.to_dict()
            entry.update(self.details.get(name, {}))
            models[name] = entry
        return {
            "models": models,
            "ranking": self.ranking,
            "ranked_by": "val_sim_fit_pct",
            "data": {
                "sample_time_s": self.training.sample_time,
                "training_s": _interval(self.training),
                "validation_s": _interval(self.validation),
                "training_samples": self.training.n_samples,
                "validation_samples": self.validation.n_samples,
            },
            "settings": asdict(self.settings),
        }


def identify(training: IoData, validation: IoData, methods: Sequence[str] = DEFAULT_METHODS,
             settings: IdentificationSettings = IdentificationSettings(),
             progress: MethodProgress | None = None) -> IdentificationResult:
    """Fit `methods` on `training` only and evaluate each on `validation`.

    Parameters
    ----------
    training, validation : IoData
        Disjoint segments (u [V], y [deg]); overlapping time spans are refused.
    methods : sequence of str
        Names from `METHODS`.
    settings : IdentificationSettings
    progress : callable, optional
        ``progress(method, done, total, status)`` while a method runs.

    Returns
    -------
    IdentificationResult
    """
    _check_inputs(training, validation, methods)
    fitted, details = _fit(training, methods, settings, progress)
    models, metrics = {}, {}
    for name in METHODS:
        if name not in methods:
            continue
        model, seconds = fitted[name]
        on_validation, on_training = evaluate(model, validation), evaluate(model, training)
        models[name] = model
        metrics[name] = {
            "val_sim_fit_pct": on_validation["sim_fit_pct"],
            "val_one_step_rmse_deg": on_validation["one_step_rmse_deg"],
            "val_sim_rmse_deg": on_validation["sim_rmse_deg"],
            "train_sim_fit_pct": on_training["sim_fit_pct"],
            "train_sim_fitness": on_training["sim_fitness"],
            "fit_time_s": seconds,
        }
    return IdentificationResult(models, metrics, training, validation, settings,
                                {k: v for k, v in details.items() if k in methods})


def _check_inputs(training: IoData, validation: IoData, methods: Sequence[str]) -> None:
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"unknown or no methods {unknown or list(methods)}; choose from {METHODS}")
    if training.sample_time != validation.sample_time:
        raise ValueError(f"training and validation sample times differ: "
                         f"{training.sample_time} s and {validation.sample_time} s")
    (t0, t1), (v0, v1) = _interval(training), _interval(validation)
    if t0 < v1 and v0 < t1:
        raise ValueError(f"training {(t0, t1)} s and validation {(v0, v1)} s overlap")


def _fit(training: IoData, methods: Sequence[str], s: IdentificationSettings,
         progress: MethodProgress | None) -> tuple[dict, dict]:
    """Fit every model `methods` need on `training`, those they start from included (LS-ARX
    for OE-ARX, the GA for GA+LM, NNARX for the other networks if so set); returns
    (method -> (model, fit time [s]), method -> details)."""
    fitted: dict[str, tuple[Model, float]] = {}
    details: dict[str, dict] = {}

    def report(method):
        if progress is None:
            return None
        return lambda done, total, status: progress(method, done, total, status)

    def timed(fit):
        started = time.perf_counter()
        value = fit()
        return value, time.perf_counter() - started

    def needed(*names):
        return any(n in methods for n in names)

    if needed("ls_arx", "oe_arx"):
        fitted["ls_arx"] = timed(lambda: ls_arx(training))
    if needed("oe_arx"):
        fitted["oe_arx"] = timed(lambda: oe_arx(training, initial=fitted["ls_arx"][0]))
    if needed("mga", "mga_lm"):
        ga, seconds = timed(lambda: mga_arx(training, s.ga, seed=s.seed, progress=report("mga")))
        fitted["mga"] = (ga.model, seconds)
        details["mga"] = {"ga_best_fitness": ga.best_fitness.tolist(),
                          "ga_extinctions": ga.extinctions}
        if needed("mga_lm"):
            fitted["mga_lm"] = timed(lambda: oe_arx(training, initial=ga.model))
    network = dict(hidden_units=s.hidden_units, hidden_activation=s.hidden_activation,
                   max_nfev=s.nn_max_nfev, seed=s.seed)
    if needed("nnarx") or (needed("nnoe", "nnarmax") and s.nn_start_from_nnarx):
        fitted["nnarx"] = timed(lambda: train_neural(training, "nnarx", random_starts=s.nn_random_starts,
                                                     progress=report("nnarx"), **network))
    for structure in ("nnoe", "nnarmax"):
        if needed(structure):
            if s.nn_start_from_nnarx:
                start = dict(initial=fitted["nnarx"][0], random_starts=0)
            else:
                start = dict(random_starts=s.nn_random_starts)
            fitted[structure] = timed(lambda: train_neural(training, structure, progress=report(structure),
                                                           **start, **network))
    return fitted, details


def _interval(data: IoData) -> tuple[float, float]:
    """Half-open time span [first sample, last sample + Ts) [s]."""
    return (data.start_time, data.start_time + data.n_samples * data.sample_time)


def _theta_names(model: ArxModel) -> list[str]:
    return [f"a{i}" for i in range(1, model.na + 1)] + [f"b{j}" for j in range(1, model.nb + 1)]
