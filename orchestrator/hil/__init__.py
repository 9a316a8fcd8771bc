"""Hardware in the loop: the serial protocol, the `HilSlave` and the rig emulator."""
from orchestrator.hil.schema import Schema
from orchestrator.hil.slave import HilLinkError, HilSlave, LinkStatistics

__all__ = ["HilLinkError", "HilSlave", "LinkStatistics", "Schema"]
