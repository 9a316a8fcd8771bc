"""The `Slave` interface of the co-simulation master.

A slave is anything the master can step: an FMU loaded by fmpy
(`orchestrator.cosim.fmu_slave.FmuSlave`) or a real rig behind a serial line
(`orchestrator.hil.HilSlave`). The master only speaks Real signals, in SI units, as flat
float vectors in the order of the slave's declared `inputs` and `outputs`, and only
through this interface: it knows no slave type.

The master steps every slave through the callable its `Slave.stepper` returns, bound once
to the master's value vector; each slave type makes that callable as fast as it can (the
FMU slave calls the FMI functions directly on preallocated buffers). The generic
``set_inputs`` / ``do_step`` / ``get_outputs`` calls remain for everything else (tests,
tools, a slave that needs no fast path).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable, Mapping, Sequence

import numpy as np

from orchestrator.signals import Signal


class SlaveError(RuntimeError):
    """A slave could not complete a call; the message names the slave and the cause."""


class Slave(ABC):
    """What the master needs from a co-simulation participant.

    Call order: ``setup`` once; then per communication step either ``set_inputs``,
    ``do_step``, ``get_outputs``, or one call of the function `stepper` returned; finally
    ``terminate`` (always, also after an error).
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

    def stepper(self, source: np.ndarray, input_index: np.ndarray,
                outputs: np.ndarray) -> Callable[[float, float], None]:
        """A function ``step(t, h)`` for the master's hot loop, called after `setup`.

        Each call takes the inputs ``source[input_index]`` (in the order of `inputs`),
        advances from `t` by `h` [s] and writes the outputs into `outputs` (a contiguous
        float64 view, one element per output), raising `SlaveError` on failure, as
        ``set_inputs``, ``do_step``, ``get_outputs`` would. `source` and `outputs` stay
        the same arrays for the whole run, so a slave may bind them once: a step then
        allocates nothing. This default does exactly those three calls.
        """
        check_stepper_arguments(self, source, input_index, outputs)
        gathered = np.empty(len(input_index))
        set_inputs, do_step, get_outputs = self.set_inputs, self.do_step, self.get_outputs

        def step(t: float, h: float) -> None:
            source.take(input_index, out=gathered)
            set_inputs(gathered)
            do_step(t, h)
            outputs[:] = get_outputs()

        return step

    def statistics(self) -> dict:
        """What the slave measured about its own run, for ``summary.json`` (empty: nothing)."""
        return {}

    def reset(self) -> None:
        """Return to the state after `setup` (optional)."""
        raise SlaveError(f"{self.name}: reset is not supported by {type(self).__name__}")


def check_stepper_arguments(slave: Slave, source: np.ndarray, input_index: np.ndarray, outputs: np.ndarray) -> None:
    """The contract of `Slave.stepper`: one index per input, one float64 slot per output."""
    if input_index.shape != (len(slave.inputs),):
        raise ValueError(f"{slave.name}: {input_index.shape} input indices for {len(slave.inputs)} inputs")
    if source.dtype != np.float64 or outputs.dtype != np.float64:
        raise ValueError(f"{slave.name}: the master's vectors must be float64")
    if outputs.shape != (len(slave.outputs),) or not outputs.flags.c_contiguous:
        raise ValueError(f"{slave.name}: outputs must be {len(slave.outputs)} contiguous float64 values")
