"""Plant cores as the rig emulator serves them (`orchestrator.hil.rig_emulator.PlantAdapter`).

Each adapter carries the signal schema of the plant FMU wrapping the same core
(docs/signals.md: same names, same SI units, same order), so that a `HilSlave`
expecting that FMU's schema accepts the emulated rig. Keyword arguments of an
adapter are parameters of its core (``--set NAME=VALUE`` on the command line).
"""
from __future__ import annotations

import math
from typing import Sequence

from orchestrator.hil.schema import Schema


class LinkModelAdapter:
    """PamLinkModel: the seed-000 Fig. 9 link (``fmus.pam_plant.link_model``).

    Parameters
    ----------
    **parameters
        Fields of `fmus.pam_plant.link_model.LinkModelParameters` (``link``,
        ``noise_enabled``, ...).
    """

    schema = Schema.from_names(inputs=[("valve_voltage", "V")], outputs=[("joint_angle", "rad")])

    def __init__(self, **parameters) -> None:
        from fmus.pam_plant.link_model import LinkModel, LinkModelParameters

        try:
            self.core = LinkModel(LinkModelParameters(**parameters))
        except TypeError as error:  # an unknown parameter name
            raise ValueError(f"PamLinkModel: {error}") from None
        #: closed centre: the valve holds the chambers, the link stays where it is
        self.safe_inputs = (self.core.parameters.voltage_centre,)

    def reset(self) -> tuple[float]:
        self.core.reset()
        return (math.radians(self.core.angle_deg),)

    def step(self, dt: float, inputs: Sequence[float]) -> tuple[float]:
        (voltage,) = inputs
        return (math.radians(self.core.step(dt, voltage)),)
