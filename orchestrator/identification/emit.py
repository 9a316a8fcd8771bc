"""Which instances of a scenario an identified model is for: the tables `pamcosim identify
--emit` writes, named so that ``pamcosim run SCENARIO --params FILE`` takes them as they are.

A controller instance is fed by the identified joint when one of its inputs is connected
from that joint's angle output of an instance of the identified plant FMU (for a one-link
FMU such as PamLinkModel, one whose joint parameter, ``link``, is the joint).
"""
from __future__ import annotations

from orchestrator.cosim.system import System


def instances_fed_by_joint(system: System, controller_fmu: str, plant_fmu: str, angle_output: str,
                           joint: int, joint_parameter: str | None = None,
                           joint_default: int = 1) -> list[str]:
    """Names of the `controller_fmu` instances of `system` that measure `joint` of a
    `plant_fmu` instance (through its output `angle_output`), in declaration order;
    `joint_default` is the FMU's joint when its `joint_parameter` is not set."""
    plants = {name for name, component in system.components.items()
              if component.fmu == plant_fmu
              and (joint_parameter is None or component.parameters.get(joint_parameter, joint_default) == joint)}
    fed = []
    for source, target in system.connections:
        owner, _, signal = source.partition(".")
        consumer = target.partition(".")[0]
        if owner in plants and signal == angle_output and system.components[consumer].fmu == controller_fmu \
                and consumer not in fed:
            fed.append(consumer)
    return [name for name in system.components if name in fed]
