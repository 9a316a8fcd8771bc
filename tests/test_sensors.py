"""The arms' sensor model (fmus.pam_plant.sensors): exact quantisation, noise of the stated
statistics, reproducible and restorable draws, the true outputs when off."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.pam_plant.sensors import Sensors
from orchestrator.hil.rig import load_plant

pytestmark = pytest.mark.numerics

NAMES = ("joint1_angle", "joint2_angle", "joint1_velocity", "joint2_velocity", "pam1_pressure", "pam2_pressure")
TRUE = np.array([2.1467549799530254, -0.3, 0.25, -0.125, 1.9172e5, 4.4e5])
COUNT = math.radians(0.088)  # models.md D.3, 12-bit potentiometer


def test_without_sensor_parameters_the_outputs_are_the_true_ones_bit_for_bit():
    sensors = Sensors(NAMES)
    measured = sensors.measure(TRUE)
    assert measured.tolist() == TRUE.tolist() and measured is not TRUE and not sensors.active


def test_quantisation_puts_angles_on_the_grid_within_half_a_count_and_leaves_the_rest():
    sensors = Sensors(NAMES, angle_resolution=COUNT)
    for offset in np.linspace(-3 * COUNT, 3 * COUNT, 101):
        true = TRUE + offset
        measured = sensors.measure(true)
        counts = measured[:2] / COUNT
        assert np.allclose(counts, np.round(counts), rtol=0, atol=1e-9)
        assert np.all(np.abs(measured[:2] - true[:2]) <= COUNT / 2 * (1 + 1e-12))
        assert measured[2:].tolist() == true[2:].tolist()  # rates and pressures untouched


def test_noise_has_the_stated_mean_and_standard_deviation_and_spares_the_rates():
    angle_std, pressure_std, n = math.radians(0.03), 1000.0, 20000
    sensors = Sensors(NAMES, angle_noise_std=angle_std, pressure_noise_std=pressure_std, seed=3)
    errors = np.array([sensors.measure(TRUE) - TRUE for _ in range(n)])
    for columns, std in (([0, 1], angle_std), ([4, 5], pressure_std)):
        block = errors[:, columns]
        assert np.all(np.abs(block.mean(axis=0)) < 5 * std / math.sqrt(n))  # 5 sigma of the mean
        assert np.allclose(block.std(axis=0), std, rtol=0.03)  # 6 sigma of the sample std (0.5 %)
        assert abs(np.corrcoef(block.T)[0, 1]) < 0.05  # independent channels
    assert np.all(errors[:, 2:4] == 0.0)


def test_draws_are_reproducible_from_the_seed_and_restorable_from_the_state():
    def make(seed):
        return Sensors(NAMES, angle_noise_std=1e-3, angle_resolution=COUNT, pressure_noise_std=500.0, seed=seed)

    def run(sensors, n):
        return [sensors.measure(TRUE).tolist() for _ in range(n)]

    a = make(11)
    first = run(a, 50)
    assert first == run(make(11), 50) != run(make(12), 50)
    state = a.get_state()
    ahead = run(a, 20)
    a.set_state(state)
    assert run(a, 20) == ahead
    a.reset()
    assert run(a, 50) == first


@pytest.mark.parametrize("settings, name", [
    ({"angle_noise_std": -1e-4}, "angle_noise_std"),
    ({"angle_resolution": math.nan}, "angle_resolution"),
    ({"pressure_noise_std": -1.0}, "pressure_noise_std"),
    ({"seed": -1}, "sensor_seed"),
    ({"seed": 1.5}, "sensor_seed"),
])
def test_bad_sensor_parameters_are_refused_by_name(settings, name):
    with pytest.raises(ValueError, match=name):
        Sensors(NAMES, **settings)


def test_the_rig_emulator_measures_through_the_same_sensors():
    """`rig-emulator --set angle_resolution=...`: a rig's encoder, as in the plant FMU."""
    count = math.radians(0.025)  # models.md B.1 encoder
    rig = load_plant("antagonistic", {"angle_resolution": count})
    plain = load_plant("antagonistic")
    rig.reset(), plain.reset()
    for _ in range(60):
        measured, true = rig.step(0.005, (6.0, 5.0)), plain.step(0.005, (6.0, 5.0))
    assert measured[0] == round(true[0] / count) * count and measured[0] > 10 * count
    assert measured[4:] == true[4:]


def test_quantisation_rounds_as_numpy_rint_ties_to_even_and_keeps_the_sign_of_zero():
    sensors = Sensors(NAMES, angle_resolution=1.0)
    for angle in (-0.3, -0.5, 0.5, 1.5, 2.5, -2.5, -0.0, 0.0, 2.0**53 + 2.0, -1e-300):
        measured = sensors.measure([angle, angle, 0.0, 0.0, 0.0, 0.0])
        assert measured[:2].view(np.uint64).tolist() == [np.rint(angle).view(np.uint64)] * 2, angle
