"""Sampled sensors of the PAM arms: angle noise and quantisation, pressure noise.

A plant core returns its true outputs. A rig's controller sees them through its
sensors: potentiometers or encoders for the joint angles, pressure transducers for
the muscles. `Sensors` turns the true outputs into such a measurement, once per
sample (the FMU applies it at every communication point, and to the initial
outputs):

* every ``*_angle`` output gets Gaussian white noise of standard deviation
  `angle_noise_std`, then is quantised to the nearest multiple of
  `angle_resolution` (an ADC or an encoder count);
* every ``*_pressure`` output gets Gaussian white noise of standard deviation
  `pressure_noise_std`;
* the ``*_velocity`` outputs stay the true rates (a rig derives rates from the
  angle; the controllers shipped here use the angles only).

All three default to 0: no noise and no quantisation, the true outputs bit for bit.
The noise comes from a seeded generator (`seed`), so runs are reproducible, and
its state is part of the plant FMU's state.

models.md gives two sensor sets. B.1, the antagonistic rig: encoder H40-8-3600
with x4 decoding, ``angle_resolution`` 0.025 deg. D.3, the spring-gear prototype:
potentiometers with 0.03 deg noise and 0.088 deg (12-bit) quantisation, and
pressure noise 0.01 bar.

Example
-------
>>> import math
>>> sensors = Sensors(("joint1_angle", "pam1_pressure"), angle_resolution=math.radians(0.025))
>>> measured = sensors.measure([math.radians(10.01), 2.0e5])
>>> round(math.degrees(measured[0]), 3), float(measured[1])
(10.0, 200000.0)
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from fmus.common.parameters import Parameter, resolve_parameters

#: the sensor parameters of every arm plant (the seed is an integer: `SEED_PARAMETER`)
SENSOR_PARAMETERS = (
    Parameter("angle_noise_std", "rad", "standard deviation of the white noise on each measured joint angle "
              "(models.md D.3: 0.03 deg)", 0.0, 0.0),
    Parameter("angle_resolution", "rad", "quantisation step of the measured joint angles, 0 = none "
              "(models.md B.1 encoder: 0.025 deg; D.3 12-bit potentiometer: 0.088 deg)", 0.0, 0.0),
    Parameter("pressure_noise_std", "Pa", "standard deviation of the white noise on each measured muscle "
              "pressure (models.md D.3: 0.01 bar)", 0.0, 0.0),
)
#: name of the integer seed of the sensor noise
SEED_PARAMETER = "sensor_seed"
#: names of every sensor parameter
SENSOR_PARAMETER_NAMES = tuple(p.name for p in SENSOR_PARAMETERS) + (SEED_PARAMETER,)


def _nearest_integer(value: float) -> float:
    """`numpy.rint` of one float: the nearest integer, ties to even, the sign kept (also that of
    a zero result); a non-finite value is returned as it is."""
    return math.copysign(round(value), value) if math.isfinite(value) else value


class Sensors:
    """The measurement model of one arm (see the module docstring).

    Parameters
    ----------
    output_names : sequence of str
        The plant's outputs in order; ``*_angle`` [rad] and ``*_pressure`` [Pa]
        outputs are measured, the others passed through.
    angle_noise_std, angle_resolution, pressure_noise_std : float
        See `SENSOR_PARAMETERS` [rad, rad, Pa], each >= 0.
    seed : int
        Seed of the noise generator, >= 0.

    Raises
    ------
    ValueError
        A negative or non-finite value, naming the parameter.
    """

    def __init__(self, output_names: Sequence[str], angle_noise_std: float = 0.0,
                 angle_resolution: float = 0.0, pressure_noise_std: float = 0.0, seed: int = 0) -> None:
        values = resolve_parameters(SENSOR_PARAMETERS, overrides={
            "angle_noise_std": angle_noise_std, "angle_resolution": angle_resolution,
            "pressure_noise_std": pressure_noise_std})
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"parameter {SEED_PARAMETER!r} must be an integer >= 0, got {seed!r}")
        self.angle_noise_std = values["angle_noise_std"]
        self.angle_resolution = values["angle_resolution"]
        self.pressure_noise_std = values["pressure_noise_std"]
        self.seed = int(seed)
        self._angles = tuple(i for i, n in enumerate(output_names) if n.endswith("_angle"))
        pressures = tuple(i for i, n in enumerate(output_names) if n.endswith("_pressure"))
        # the noisy outputs in the order of their draws (angles, then pressures), each with its
        # standard deviation
        self._noisy = ((self._angles if self.angle_noise_std > 0.0 else ())
                       + (pressures if self.pressure_noise_std > 0.0 else ()))
        self._noise_scales = tuple(self.angle_noise_std if i in self._angles else self.pressure_noise_std
                                   for i in self._noisy)
        #: whether the measurement differs from the true outputs at all
        self.active = any(v > 0.0 for v in values.values())
        self.reset()

    @classmethod
    def from_parameters(cls, output_names: Sequence[str], parameters: Mapping[str, float]) -> "Sensors":
        """Sensors from a mapping holding `SENSOR_PARAMETER_NAMES` (missing ones: defaults)."""
        known = {name: parameters[name] for name in SENSOR_PARAMETER_NAMES if name in parameters}
        seed = known.pop(SEED_PARAMETER, 0)
        return cls(output_names, seed=seed, **known)

    def reset(self) -> None:
        """Re-seed the noise generator (the state after construction)."""
        self._rng = np.random.default_rng(self.seed)

    def measure(self, outputs: Sequence[float]) -> np.ndarray:
        """One sample of the sensors: the measured outputs for the true `outputs` (a new array).

        The few values are worked on as Python floats (the same IEEE operations as numpy's
        element-wise ones, without its per-call cost): one draw of standard normals per
        sample, angles first, then pressures.
        """
        measured = np.array(outputs, dtype=np.float64)
        if not self.active:
            return measured
        values = measured.tolist()
        if self._noisy:
            draws = self._rng.standard_normal(len(self._noisy)).tolist()
            for i, scale, draw in zip(self._noisy, self._noise_scales, draws):
                values[i] += scale * draw
        resolution = self.angle_resolution
        if resolution > 0.0:
            for i in self._angles:
                values[i] = _nearest_integer(values[i] / resolution) * resolution
        return np.array(values)

    def get_state(self) -> dict:
        """The noise generator's state (JSON-compatible)."""
        return self._rng.bit_generator.state

    def set_state(self, state: dict) -> None:
        """Restore a state from `get_state`."""
        self._rng.bit_generator.state = state

