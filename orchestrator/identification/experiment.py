"""The PRBS identification experiment, run through the co-simulation master (models.md E.1).

One joint is excited at a time: its valve follows the PRBS (4.5 / 5.5 V, bit time
0.1 s), the other valve of a two-joint plant is held at the operating voltage.
Signal names are those of docs/signals.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Optional

import numpy as np

from orchestrator.cosim.runner import run_system
from orchestrator.cosim.system import System, parse_system
from orchestrator.identification.data import RawRecord
from orchestrator.identification.prbs import Prbs

#: name of the excitation source (a SignalSource FMU instance) in the experiment's system
EXCITATION = "valve_command"
#: name of the constant source holding the other valve at the operating point
HOLD = "valve_hold"


@dataclass(frozen=True)
class PlantWiring:
    """How to excite and measure joint N of one plant FMU.

    Attributes
    ----------
    fmu : str
        FMU model name.
    joints : tuple of int
        Joint numbers the plant has.
    valve_input, angle_output : str
        Input / output names with ``{joint}`` in place of the joint number.
    joint_parameter : str or None
        Parameter that selects the joint inside the FMU (the one-link model), if any.
    """

    fmu: str
    joints: tuple[int, ...]
    valve_input: str
    angle_output: str
    joint_parameter: Optional[str] = None

    def valve(self, joint: int) -> str:
        return self.valve_input.format(joint=joint)

    def angle(self, joint: int) -> str:
        return self.angle_output.format(joint=joint)


PLANTS = {
    # seed 000 Fig. 9 link transfer function, one link per instance (parameter `link`)
    "link": PlantWiring("PamLinkModel", (1, 2), "valve_voltage", "joint_angle", "link"),
    # physical antagonistic-PAM arm, models.md B
    "antagonistic": PlantWiring("PamAntagonisticArm", (1, 2), "valve{joint}_voltage",
                                "joint{joint}_angle"),
}


def experiment_system(plant: str, joint: int, prbs: Prbs = Prbs(), duration: float = 40.0,
                      sample_time: float = 0.01, operating_voltage: float = 5.0,
                      parameters: Mapping[str, object] | None = None) -> System:
    """The co-simulation system of the experiment: PRBS source -> plant valve of `joint`.

    Parameters
    ----------
    plant : str
        A key of `PLANTS`.
    joint : int
        Joint (link) to excite and measure.
    prbs : Prbs
        Excitation design.
    duration : float
        Experiment length [s].
    sample_time : float
        Communication step of the plant = identification sample time [s].
    operating_voltage : float
        Voltage of the other valve(s) [V].
    parameters : mapping, optional
        Plant FMU parameters (the joint parameter of the link model is set here).

    Returns
    -------
    System
    """
    if plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r} (known: {', '.join(PLANTS)})")
    wiring = PLANTS[plant]
    if joint not in wiring.joints:
        raise ValueError(f"plant {plant} has joints {wiring.joints}, got joint {joint}")
    if not duration > 0.0:
        raise ValueError(f"duration must be > 0 s, got {duration}")
    prbs.samples_per_bit(sample_time)  # refuses a bit time that is not a whole number of samples
    if len(prbs.taps) != 2:
        raise ValueError(f"the SignalSource PRBS takes two taps, got {prbs.taps}")
    plant_parameters = dict(parameters or {})
    if wiring.joint_parameter:
        plant_parameters[wiring.joint_parameter] = joint
    n = prbs.register_bits
    sources = {EXCITATION: {
        "kind": "prbs", "unit": "V", "low": prbs.low, "high": prbs.high, "bit_time": prbs.bit_time,
        "register_length": n, "tap_a": prbs.taps[0], "tap_b": prbs.taps[1],
        # SignalSource's register seed, read MSB first, is the first n bits of its sequence
        "seed": int("".join(str(int(b)) for b in prbs.bits()[:n]), 2),
        "step": sample_time}}
    connections = [[EXCITATION, f"plant.{wiring.valve(joint)}"]]
    held = sorted({wiring.valve(j) for j in wiring.joints} - {wiring.valve(joint)})
    if held:
        sources[HOLD] = {"kind": "constant", "unit": "V", "value": operating_voltage, "step": sample_time}
        connections += [[HOLD, f"plant.{valve}"] for valve in held]
    name = f"identify-{plant}-joint{joint}"
    scenario = {
        "description": f"PRBS identification experiment, {plant} joint {joint}",
        "stop_time": float(duration),
        "components": {"plant": {"fmu": wiring.fmu, "step": sample_time, "parameters": plant_parameters,
                                 "record": [wiring.angle(joint)]}},
        "sources": sources,
        "connections": connections,
        "plots": [{"file": "identification_experiment.png",
                   "title": f"identification experiment: {plant} joint {joint}",
                   "signals": [EXCITATION, f"plant.{wiring.angle(joint)}"]}],
    }
    return parse_system(scenario, name)


def run_experiment(system: System, out_dir: Path, fmu_dir: Path,
                   progress: Optional[Callable[[float, float], None]] = None, rig=None,
                   rt_priority: int = 0) -> RawRecord:
    """Run `system` (from `experiment_system`) through the master; return the raw record.

    `rig`, a `Slave` (the HIL adapter), takes the plant FMU's place: the experiment then
    runs on the real rig, in real time (under SCHED_FIFO `rt_priority` if given, see
    `orchestrator.cosim.runner.run_system`). The run's own ``results.csv``, ``summary.json``
    and plot go to `out_dir`. Raises RuntimeError if the run did not complete.
    """
    result = run_system(system, out_dir, fmu_dir, progress=progress, replace={"plant": rig} if rig else None,
                        rt_priority=rt_priority)
    if not result.completed:
        raise RuntimeError(f"identification experiment {system.name}: {result.summary['status']}")
    (angle_ref,) = [f"plant.{name}" for name in system.components["plant"].record]
    voltage = result.signals[system.canonical(EXCITATION)]
    return RawRecord(result.time, voltage, np.degrees(result.signals[angle_ref]))
