"""Identification toolkit (issue 7, models.md E and F rows E1-E4)."""
from __future__ import annotations

import json
import tomllib

import control
import numpy as np
import pytest

from orchestrator.identification.arx import (ArxModel, arx_simulate, ls_arx, oe_arx,
                                             output_sensitivity, simulation_mse)
from orchestrator.identification.compare import (DEFAULT_METHODS, IdentificationSettings,
                                                 evaluate, fit_percent, identify)
from orchestrator.identification.data import IoData, RawRecord
from orchestrator.identification.genetic import GaSettings, decode, linear_scaling, mga_arx
from orchestrator.identification.neural import _Network, train_neural
from orchestrator.identification.prbs import Prbs
from orchestrator.identification.report import write_report, write_strpp_parameters

pytestmark = pytest.mark.numerics

TS = 0.01
# seed 000 Fig. 9, link 1: (154.2 s + 131.1)/(s^2 + 6.337 s + 12.39) [deg/V]
LINK1_TF = control.tf([154.2, 131.1], [1.0, 6.337, 12.39])


def link1_theta() -> np.ndarray:
    """[a1, a2, b1, b2] of the ZOH (Ts = 0.01 s) of link 1 (models.md A.8)."""
    zoh = control.sample_system(LINK1_TF, TS, "zoh")
    numerator, denominator = zoh.num[0][0], zoh.den[0][0]
    return np.r_[denominator[1:] / denominator[0], numerator / denominator[0]]


def link1_data(n_samples: int = 4000, noise_std: float = 0.0, seed: int = 1) -> IoData:
    """PRBS (4.5/5.5 V) through the ZOH of link 1 from rest, plus white output noise [deg]."""
    u = Prbs().voltage(n_samples, TS) - 5.0
    zoh = control.sample_system(LINK1_TF, TS, "zoh")
    y = control.forced_response(zoh, T=TS * np.arange(n_samples), U=u).outputs
    return IoData(u, y + np.random.default_rng(seed).normal(0.0, noise_std, n_samples), TS)


# --- PRBS -----------------------------------------------------------------------------

def test_prbs_taps_9_5_give_the_511_bit_m_sequence():
    bits = Prbs().bits().astype(int)
    assert len(bits) == 511 and bits.sum() == 256          # 2^(n-1) ones per period
    k = np.arange(511)
    assert np.array_equal(bits, bits[(k - 9) % 511] ^ bits[(k - 5) % 511])  # s[k] = s[k-9] ^ s[k-5]
    # two-valued periodic autocorrelation of an m-sequence: 511 at lag 0, -1 elsewhere
    signs = 1 - 2 * bits
    autocorrelation = np.array([signs @ np.roll(signs, lag) for lag in range(511)])
    assert autocorrelation[0] == 511 and (autocorrelation[1:] == -1).all()


def test_prbs_voltage_holds_each_bit_for_one_bit_time_at_the_two_levels():
    prbs = Prbs()
    voltage = prbs.voltage(4000, TS)
    assert set(np.unique(voltage)) == {4.5, 5.5}
    assert np.array_equal(voltage, np.where(np.repeat(prbs.bits()[:400], 10) == 1, 5.5, 4.5))
    assert prbs.period == pytest.approx(51.1) and prbs.period > 40.0   # no repeat inside 40 s


def test_prbs_rejects_taps_without_maximum_length_and_bad_bit_time():
    with pytest.raises(ValueError, match="maximum-length"):
        Prbs(taps=(9, 3))
    with pytest.raises(ValueError, match="bit_time"):
        Prbs(bit_time=0.015).voltage(100, TS)


# --- data -----------------------------------------------------------------------------

def test_training_and_validation_halves_are_disjoint_and_cover_the_record():
    data = link1_data()
    training, validation = data.split()
    assert (training.n_samples, validation.n_samples) == (2000, 2000)
    assert not set(np.round(training.time / TS)) & set(np.round(validation.time / TS))
    assert training.time.max() < 20.0 <= validation.time.min()
    assert np.array_equal(np.r_[training.y, validation.y], data.y)
    assert np.array_equal(np.r_[training.u, validation.u], data.u)
    with pytest.raises(ValueError, match="overlap"):
        data.split(training=(0.0, 20.01), validation=(20.0, 40.0))


def test_deviations_subtract_operating_voltage_and_initial_angle():
    time = TS * np.arange(5)
    record = RawRecord(time, np.array([5.5, 4.5, 5.5, 5.5, 4.5]), np.array([12.0, 13.0, 11.5, 12.0, 14.0]))
    data = record.deviations()
    assert np.array_equal(data.u, [0.5, -0.5, 0.5, 0.5, -0.5])
    assert np.array_equal(data.y, [0.0, 1.0, -0.5, 0.0, 2.0])
    assert data.sample_time == pytest.approx(TS)


def test_raw_csv_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    record = RawRecord(TS * np.arange(50), 5.0 + rng.uniform(-0.5, 0.5, 50), rng.normal(0, 10, 50))
    record.save_csv(tmp_path / "raw.csv")
    loaded = RawRecord.load_csv(tmp_path / "raw.csv")
    for name in ("time", "valve_voltage", "joint_angle"):
        assert np.array_equal(getattr(loaded, name), getattr(record, name))


@pytest.mark.parametrize("fit", [ls_arx, oe_arx, lambda d: mga_arx(d),
                                 lambda d: train_neural(d, "nnarx")])
def test_nan_row_is_refused_naming_row_and_column(fit):
    data = link1_data(400)
    y = data.y.copy()
    y[17] = np.nan
    with pytest.raises(ValueError, match=r"column 'y'.*row 17 \(t = 0.17 s\)"):
        fit(IoData(data.u, y, TS))


@pytest.mark.parametrize("fit, n_needed", [(ls_arx, 6), (oe_arx, 6),
                                           (lambda d: train_neural(d, "nnarx", hidden_units=5), 33)])
def test_too_few_samples_for_the_model_order_is_refused(fit, n_needed):
    data = link1_data(n_needed - 1)
    with pytest.raises(ValueError, match=f"too few samples: {n_needed - 1} given, at least {n_needed}"):
        fit(data)


@pytest.mark.parametrize("fit", [ls_arx, oe_arx, lambda d: mga_arx(d),
                                 lambda d: train_neural(d, "nnoe")])
def test_constant_input_is_refused_as_no_excitation(fit):
    data = IoData(np.full(500, 0.5), np.linspace(0.0, 1.0, 500), TS)
    with pytest.raises(ValueError, match="input u is constant.*no excitation"):
        fit(data)


# --- ARX ------------------------------------------------------------------------------

def test_ls_arx_on_noise_free_arx_data_is_exact():
    # F row E1: the ZOH of a second-order TF is exactly an na = nb = 2, nk = 1 ARX
    data, _ = link1_data().split()
    assert np.abs(ls_arx(data).theta - link1_theta()).max() <= 1e-10


def test_arx_simulation_and_prediction_reproduce_python_control_response():
    data = link1_data(1000)
    model = ArxModel.from_theta(link1_theta())
    assert np.abs(model.simulate(data) - data.y).max() <= 1e-9
    assert np.abs(model.predict(data) - data.y).max() <= 1e-9


def test_oe_sensitivity_equals_finite_differences():
    data = link1_data(600, noise_std=0.05)
    theta = link1_theta() + np.array([0.002, -0.002, 0.05, -0.05])
    analytic = output_sensitivity(theta, 2, 2, 1, data.u, data.y)
    numeric = np.empty_like(analytic)
    # central differences; the near-unit-circle poles make the truncation error ~ (h / 1e-6)^2 1e-6
    for i, h in enumerate(np.abs(theta) * 1e-7):
        step = np.zeros(4)
        step[i] = h
        numeric[:, i] = (arx_simulate(theta + step, 2, 2, 1, data.u, data.y)
                         - arx_simulate(theta - step, 2, 2, 1, data.u, data.y)) / (2 * h)
    assert np.abs(analytic - numeric).max() <= 1e-7 * np.abs(analytic).max()


def test_oe_arx_recovers_link1_from_noisy_data_where_ls_arx_is_biased():
    training, validation = link1_data(noise_std=0.05).split()
    truth = ArxModel.from_theta(link1_theta())
    ls, oe = ls_arx(training), oe_arx(training)
    # LM from the LS start can only lower the simulation error
    assert simulation_mse(oe, training) <= simulation_mse(ls, training)
    # output-error noise: OE is consistent, its model is as good as the true one on new data
    assert evaluate(oe, validation)["sim_fit_pct"] >= evaluate(truth, validation)["sim_fit_pct"] - 0.2
    assert oe.dc_gain == pytest.approx(truth.dc_gain, rel=0.01)
    assert evaluate(ls, validation)["sim_fit_pct"] < evaluate(oe, validation)["sim_fit_pct"] - 10.0


def test_oe_arx_starts_an_unstable_model_from_its_poles_mirrored_inside():
    training, _ = link1_data(2000, noise_std=0.05).split(training=(0, 10), validation=(10, 20))
    unstable = ArxModel((-2.05, 1.04), (1.5, -1.49))
    assert not unstable.is_stable
    assert oe_arx(training, initial=unstable).is_stable


# --- modified GA ----------------------------------------------------------------------

SMALL_GA = GaSettings(population=30, generations=40, stagnation_limit=5)


def test_mga_best_fitness_never_decreases_through_extinctions():
    training, _ = link1_data(noise_std=0.05).split()
    result = mga_arx(training, SMALL_GA, seed=3)
    assert len(result.best_fitness) == SMALL_GA.generations + 1
    assert np.all(np.diff(result.best_fitness) >= 0.0)
    assert result.extinctions                  # the elite survived at least one extinction
    assert result.fitness == result.best_fitness[-1] > 0.0
    # the returned model is the one whose fitness is reported
    assert 1.0 / simulation_mse(result.model, training) == pytest.approx(result.fitness, rel=1e-12)


def test_mga_fixed_seed_reproduces_the_result_and_reports_each_generation():
    training, _ = link1_data(noise_std=0.05).split()
    calls = []
    first = mga_arx(training, SMALL_GA, seed=11, progress=lambda done, total, status: calls.append((done, total)))
    second = mga_arx(training, SMALL_GA, seed=11)
    other = mga_arx(training, SMALL_GA, seed=12)
    assert np.array_equal(first.model.theta, second.model.theta)
    assert np.array_equal(first.best_fitness, second.best_fitness)
    assert not np.array_equal(first.model.theta, other.model.theta)
    assert calls == [(g, SMALL_GA.generations) for g in range(1, SMALL_GA.generations + 1)]


def test_oe_lm_fitness_is_at_least_the_mga_fitness():
    # F row E2: the GA (seed 000 settings) must not beat the OE optimum; LM polish only improves
    training, _ = link1_data(noise_std=0.05).split()
    ga = mga_arx(training, GaSettings(), seed=0, polish=True)
    oe_fitness = 1.0 / simulation_mse(oe_arx(training), training)
    polished_fitness = 1.0 / simulation_mse(ga.polished, training)
    assert oe_fitness >= ga.fitness
    assert polished_fitness >= ga.fitness


def test_linear_scaling_keeps_the_mean_and_maps_best_to_twice_the_mean():
    fitness = np.array([4.0, 5.0, 6.0, 5.0])
    scaled = linear_scaling(fitness)
    assert scaled.mean() == pytest.approx(fitness.mean(), rel=1e-12)
    assert scaled.max() == pytest.approx(2.0 * fitness.mean(), rel=1e-12)
    # with a far-below-average worst the scale is limited so that the worst maps to 0
    skewed = linear_scaling(np.array([0.0, 9.0, 10.0, 10.0]))
    assert skewed.min() == 0.0 and skewed.mean() == pytest.approx(7.25, rel=1e-12)


def test_decode_maps_all_zero_and_all_one_codes_to_the_box_edges():
    settings = GaSettings()
    chromosomes = np.array([np.zeros(64), np.ones(64)], dtype=np.int8)
    low, high = np.array(settings.boxes).T
    assert np.array_equal(decode(chromosomes, settings), np.array([low, high]))


# --- neural models --------------------------------------------------------------------

@pytest.mark.parametrize("structure", ["nnarx", "nnoe", "nnarmax"])
@pytest.mark.parametrize("activation, bias", [("tanh", True), ("linear", False)])
def test_nn_jacobian_equals_finite_differences(structure, activation, bias):
    data = link1_data(300, noise_std=0.05)
    network = _Network(structure, 5, activation, bias, 2, 2, 1)
    parameters = np.random.default_rng(5).normal(0.0, 0.3, network.n_parameters)
    u_s, y_s = data.u / 0.5, data.y / np.std(data.y)
    _, analytic = network.residuals_and_jacobian(parameters, u_s, y_s)
    numeric = np.empty_like(analytic)
    h = 1e-6
    for i in range(network.n_parameters):
        step = np.zeros(network.n_parameters)
        step[i] = h
        numeric[:, i] = (network.residuals_and_jacobian(parameters + step, u_s, y_s, False)[0]
                         - network.residuals_and_jacobian(parameters - step, u_s, y_s, False)[0]) / (2 * h)
    assert np.abs(analytic - numeric).max() <= 1e-7 * max(1.0, np.abs(analytic).max())


def test_nnarx_with_linear_hidden_activation_reduces_to_ls_arx():
    # F row E3, on noisy data so that the LS solution is not simply the truth
    training, validation = link1_data(noise_std=0.05).split()
    ls = ls_arx(training)
    nn = train_neural(training, "nnarx", hidden_units=5, hidden_activation="linear", bias=False,
                      random_starts=1, tolerance=1e-12, max_nfev=200)
    assert np.abs(nn.equivalent_arx().theta - ls.theta).max() <= 1e-6
    assert np.abs(nn.predict(validation) - ls.predict(validation)).max() <= 1e-6


def test_linear_nnoe_started_from_nnarx_reaches_the_oe_arx_optimum():
    training, _ = link1_data(noise_std=0.05).split()
    nnarx = train_neural(training, "nnarx", hidden_units=3, hidden_activation="linear", bias=False,
                         random_starts=1, tolerance=1e-12)
    nnoe = train_neural(training, "nnoe", hidden_units=3, hidden_activation="linear", bias=False,
                        initial=nnarx, random_starts=0, tolerance=1e-12)
    assert np.abs(nnoe.equivalent_arx().theta - oe_arx(training).theta).max() <= 1e-5


def test_nn_progress_is_reported_up_to_the_total():
    training, _ = link1_data(2000, noise_std=0.05).split(training=(0, 10), validation=(10, 20))
    calls = []
    train_neural(training, "nnoe", hidden_units=3, max_nfev=5, random_starts=2,
                 progress=lambda done, total, status: calls.append((done, total, status)))
    assert calls[-1] == (10, 10, "start 2/2")
    assert all(total == 10 for _, total, _ in calls)
    done = [d for d, _, _ in calls]
    assert done == sorted(done) and done[-1] == 10


def test_nn_refuses_a_constant_output_and_unknown_activation():
    data = IoData(Prbs().voltage(300, TS) - 5.0, np.full(300, 2.0), TS)
    with pytest.raises(ValueError, match="output y is constant"):
        train_neural(data, "nnarx")
    with pytest.raises(ValueError, match="hidden_activation"):
        train_neural(link1_data(300), "nnarx", hidden_activation="relu")


# --- comparison and outputs -----------------------------------------------------------

def test_fit_percent_is_100_for_a_perfect_model_and_0_for_the_mean():
    y = np.sin(np.linspace(0.0, 10.0, 200))
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)


QUICK = IdentificationSettings(ga=GaSettings(population=20, generations=10), hidden_units=3,
                               nn_max_nfev=4, nn_random_starts=1)


def test_identify_fits_on_training_only_and_scores_on_validation_only():
    # F row E4
    training, validation = link1_data(2000, noise_std=0.05).split(training=(0, 10), validation=(10, 20))
    result = identify(training, validation, DEFAULT_METHODS, QUICK)
    assert list(result.models) == list(DEFAULT_METHODS)
    for name, model in result.models.items():
        on_validation = evaluate(model, validation)
        assert result.metrics[name]["val_sim_fit_pct"] == on_validation["sim_fit_pct"]
        assert result.metrics[name]["val_one_step_rmse_deg"] == on_validation["one_step_rmse_deg"]
    fits = [result.metrics[name]["val_sim_fit_pct"] for name in result.ranking]
    assert fits == sorted(fits, reverse=True)
    # other validation data: same models (nothing of the validation half enters a fit)
    scrambled = IoData(validation.u[::-1], validation.y[::-1], TS, validation.start_time)
    again = identify(training, scrambled, ("ls_arx", "oe_arx", "mga"), QUICK)
    for name in ("ls_arx", "oe_arx", "mga"):
        assert np.array_equal(again.models[name].theta, result.models[name].theta)
    with pytest.raises(ValueError, match="overlap"):
        identify(training, training, ("ls_arx",), QUICK)


def test_report_writes_identification_json_and_validation_plot(tmp_path):
    training, validation = link1_data(2000, noise_std=0.05).split(training=(0, 10), validation=(10, 20))
    result = identify(training, validation, ("ls_arx", "oe_arx", "nnarx"), QUICK)
    paths = write_report(result, tmp_path / "out")
    document = json.loads((tmp_path / "out" / "identification.json").read_text())
    assert set(document["models"]) == {"ls_arx", "oe_arx", "nnarx"}
    assert document["ranking"] == result.ranking
    oe = document["models"]["oe_arx"]
    assert oe["val_sim_fit_pct"] == result.metrics["oe_arx"]["val_sim_fit_pct"]
    assert [oe["theta"][k] for k in ("a1", "a2", "b1", "b2")] == result.models["oe_arx"].theta.tolist()
    assert document["models"]["nnarx"]["params"]["hidden_units"] == 3
    assert document["data"]["validation_s"] == [10.0, 20.0]
    assert (tmp_path / "out" / "identification_validation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(paths) == 2


def test_strpp_parameter_file_round_trips_the_arx_coefficients(tmp_path):
    model = ArxModel.from_theta(link1_theta())
    write_strpp_parameters(model, tmp_path / "default.toml", comment="link 1 ZOH")
    assert tomllib.loads((tmp_path / "default.toml").read_text()) == {"controller": {
        "a1_initial": model.a[0], "a2_initial": model.a[1],
        "b1_initial": model.b[0], "b2_initial": model.b[1]}}
    names = {"a1": "theta_a1", "a2": "theta_a2", "b1": "theta_b1", "b2": "theta_b2"}
    write_strpp_parameters(model, tmp_path / "named.toml", instance="str pp.1", names=names)
    table = tomllib.loads((tmp_path / "named.toml").read_text())["str pp.1"]
    assert [table[names[k]] for k in ("a1", "a2", "b1", "b2")] == model.theta.tolist()
    with pytest.raises(ValueError, match="names must map"):
        write_strpp_parameters(model, tmp_path / "x.toml", names={"a1": "p"})
    with pytest.raises(ValueError, match="given once each"):
        write_strpp_parameters(model, tmp_path / "x.toml", instance=["c", "c"])
    with pytest.raises(ValueError, match="na = nb = 2"):
        write_strpp_parameters(ArxModel((0.5,), (1.0,)), tmp_path / "x.toml")
