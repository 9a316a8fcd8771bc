"""FMU wrapper: SignalSource, a reference waveform (core: fmus.signal_source.waveforms)."""
from fmus.fmu_base import PamFmuBase
from fmus.signal_source.waveforms import KIND_SETTINGS, UNIT_TO_SI, Waveform
from pythonfmu import DefaultExperiment

#: output variable per SI unit of the waveform
OUTPUTS = {"rad": ("angle", "Reference angle"), "Pa": ("pressure", "Reference gauge pressure"),
           "V": ("voltage", "Reference voltage"), "1": ("ratio", "Dimensionless reference")}

#: the unit of the settings that are not levels (levels are in the 'unit' parameter's unit: "1")
TIME_UNITS = {"time": "s", "rise_start": "s", "rise_end": "s", "fall_start": "s", "fall_end": "s",
              "period": "s", "bit_time": "s", "frequency_hz": "Hz", "phase_rad": "rad",
              "angular_frequency": "rad/s", "duty": "1"}
#: physical ranges of those settings (a duty is a fraction; periods and rates are positive)
RANGES = {"duty": (0.0, 1.0), "period": (0.0, None), "bit_time": (0.0, None), "frequency_hz": (0.0, None)}

NUMERIC = {
    "value": "constant: the value", "initial": "step: value before the step", "final": "step: value after",
    "time": "step: switching time [s]", "amplitude": "trapezoid/sine/sawtooth/cosine: amplitude",
    "rise_start": "trapezoid: rise start [s]", "rise_end": "trapezoid: rise end [s]",
    "fall_start": "trapezoid: fall start [s]", "fall_end": "trapezoid: fall end [s]",
    "offset": "trapezoid/sine/sawtooth: offset", "frequency_hz": "sine: frequency [Hz]",
    "phase_rad": "sine: phase [rad]", "period": "sawtooth/square: period [s]", "low": "square/prbs: low level",
    "high": "square/prbs: high level", "duty": "square: fraction of the period at the high level",
    "start_value": "cosine: value at t = 0", "angular_frequency": "cosine: angular frequency [rad/s]",
    "bit_time": "prbs: bit time [s]",
}
INTEGERS = {"register_length": "prbs: LFSR length", "tap_a": "prbs: first feedback tap",
            "tap_b": "prbs: second feedback tap", "seed": "prbs: initial register (non-zero)"}
TEXTS = {"file": "csv: file path", "column": "csv: value column", "time_column": "csv: time column",
         "interpolation": "csv: 'linear' or 'hold'"}


def _default(name):
    for settings in KIND_SETTINGS.values():
        if settings.get(name) is not None:
            return settings[name]
    return None


class SignalSource(PamFmuBase):
    """Reference waveform; after doStep(t, h) its output is the waveform at t + h."""

    description = ("Reference signal source: constant, step, trapezoid, sine, sawtooth, square, the seed-001 "
                   "cosine trajectory, maximum-length PRBS, or a CSV column. Settings are in the unit given by "
                   "the 'unit' parameter; the output matching its SI unit carries the value (the others are 0).")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_string("kind", "parameter", "Waveform kind: " + ", ".join(KIND_SETTINGS), start="constant")
        self.add_string("unit", "parameter", "Unit of the settings: " + ", ".join(UNIT_TO_SI), start="1")
        for name, text in NUMERIC.items():
            default = _default(name)
            unit = TIME_UNITS.get(name, "1")
            low, high = RANGES.get(name, (None, None))
            self.add_real(name, "parameter", unit, text if name in TIME_UNITS else f"{text} (in 'unit')",
                          start=0.0 if default is None else default, display_unit=unit if unit == "s" else None,
                          minimum=low, maximum=high)
        for name, text in INTEGERS.items():
            self.add_integer(name, "parameter", text, start=_default(name))
        for name, text in TEXTS.items():
            self.add_string(name, "parameter", text, start=_default(name) or "")
        for unit, (name, text) in OUTPUTS.items():
            self.add_real(name, "output", unit, f"{text} (when the settings' unit is {unit} or its display unit)")
        self.waveform = None
        self._output = None

    def initialize(self):
        kind = str(self.kind)
        if kind not in KIND_SETTINGS:
            raise ValueError(f"kind: unknown kind {kind!r} (known: {', '.join(KIND_SETTINGS)})")
        settings = {name: getattr(self, name) for name in KIND_SETTINGS[kind]}
        self.waveform = Waveform(kind, str(self.unit), **settings)
        self._output = OUTPUTS[self.waveform.si_unit][0]
        setattr(self, self._output, self.waveform.value(self._start_time))

    def step(self, current_time, step_size):
        setattr(self, self._output, self.waveform.value(current_time + step_size))
        return True
