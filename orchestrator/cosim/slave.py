"""The `Slave` interface of the co-simulation master.

A slave is anything the master can step: an FMU loaded by fmpy (`FmuSlave`) or a
real rig behind a serial line (`orchestrator.hil.HilSlave`). The master only
speaks Real signals, in SI units, as flat float vectors in the order of the
slave's declared `inputs` and `outputs`.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Mapping, Sequence

from orchestrator.signals import Signal


class SlaveError(RuntimeError):
    """A slave could not complete a call; the message names the slave and the cause."""


class Slave(ABC):
    """What the master needs from a co-simulation participant.

    Call order: ``setup`` once, then per communication step ``set_inputs``,
    ``do_step``, ``get_outputs``; finally ``terminate`` (always, also after an error).
    """

    #: instance name inside the system, e.g. ``plant``
    name: str
    #: communication step of this slave [s]
    step_size: float
    #: declared inputs and outputs, in vector order
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]

    @abstractmethod
    def setup(self, start_time: float, parameters: Mapping[str, object]) -> None:
        """Instantiate, apply parameters (by name), initialise at `start_time` [s]."""

    @abstractmethod
    def set_inputs(self, values: Sequence[float]) -> None:
        """Set every input, in the order of `inputs` [SI units]."""

    @abstractmethod
    def do_step(self, current_time: float, step_size: float) -> None:
        """Advance from `current_time` by `step_size` [s]; raise `SlaveError` on failure."""

    @abstractmethod
    def get_outputs(self) -> Sequence[float]:
        """Every output, in the order of `outputs` [SI units]."""

    @abstractmethod
    def terminate(self) -> None:
        """Release the slave. Safe to call more than once and after an error."""

    def reset(self) -> None:
        """Return to the state after `setup` (optional)."""
        raise SlaveError(f"{self.name}: reset is not supported by {type(self).__name__}")
