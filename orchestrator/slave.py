"""The `Slave` interface of the co-simulation master.

A slave is anything the master can step: an FMU loaded by fmpy (`FmuSlave`) or a
real rig behind a serial line (`orchestrator.hil.HilSlave`). The master only
speaks Real signals, in SI units, as flat float vectors in the order of the
slave's declared `inputs` and `outputs`.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Mapping, Sequence


class SlaveError(RuntimeError):
    """A slave could not complete a call; the message names the slave and the cause."""


@dataclass(frozen=True)
class Signal:
    """One Real input or output of a slave.

    Attributes
    ----------
    name : str
        Variable name, e.g. ``joint1_angle``.
    unit : str
        SI unit on the wire, e.g. ``rad``, ``Pa``, ``V``, ``1``.
    display_unit : str
        Unit used in results and plots, e.g. ``deg``, ``bar`` (equal to `unit` if none).
    description : str
        One line on what the signal is.
    start : float
        Start value [unit].
    display_factor : float
        Display value = display_factor * value (1 if no display unit).
    """

    name: str
    unit: str = "1"
    display_unit: str = ""
    description: str = ""
    start: float = 0.0
    display_factor: float = 1.0

    @property
    def shown_unit(self) -> str:
        return self.display_unit or self.unit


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
