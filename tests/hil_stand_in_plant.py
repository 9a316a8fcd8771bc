"""A stand-in plant for the HIL tests: two independent first-order lags.

y' = (u - y) / tau per channel, integrated exactly for a held input:
y(t + dt) = u + (y(t) - u) exp(-dt / tau). Its safe inputs are 0, so in the
safe state every output decays to 0.
"""
from __future__ import annotations

import math

from orchestrator.hil.schema import Schema

TIME_CONSTANT_S = 0.05
START_OUTPUT = 1.0


class FirstOrderPlant:
    """Two first-order lags; satisfies `orchestrator.hil.rig.PlantAdapter`."""

    schema = Schema.from_names(
        inputs=[("u1", "V"), ("u2", "V")],
        outputs=[("y1", "V"), ("y2", "V")],
    )
    safe_inputs = (0.0, 0.0)

    def __init__(self, time_constant_s: float = TIME_CONSTANT_S) -> None:
        self.time_constant_s = time_constant_s
        self.outputs = (START_OUTPUT, START_OUTPUT)

    def reset(self) -> tuple[float, float]:
        self.outputs = (START_OUTPUT, START_OUTPUT)
        return self.outputs

    def step(self, dt: float, inputs) -> tuple[float, float]:
        decay = math.exp(-dt / self.time_constant_s)
        self.outputs = tuple(u + (y - u) * decay for y, u in zip(self.outputs, inputs))
        return self.outputs
