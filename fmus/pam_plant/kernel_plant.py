"""What the PAM plant cores share: a state integrated by a compiled numba kernel.

`KernelPlant` holds the resolved parameters, the kernel's parameter vector and the
state, and implements reset, stepping (with the input-fault record a wrapper logs),
state access and the energy/volume queries. A plant core derives from it and adds
its parameters, its initial state and its own state checks.

A step allocates nothing: the state, the inputs and the outputs live in one work vector
that the kernel's ``advance`` reads and writes, scratch included. `step` returns a copy of
the outputs; `step_in_place`, which the FMU wrappers call, returns the work vector's own
output view. What remains of a spring-gear step is mostly the physics: on the flagship's
duties about 22 right-hand-side evaluations per 5 ms step, whose sines, cosines and tanh
(glibc's libm) are about 60 % of the compiled time.
"""
from __future__ import annotations

import ctypes
import math
from types import ModuleType
from typing import Mapping, Sequence

import numba
import numpy as np

from fmus.common.input_limits import CLAMPED_SHIFT, DIVERGED
from fmus.common.time_grid import quantise_time


class KernelPlant:
    """Base of a plant core whose dynamics live in a compiled kernel module.

    A subclass sets the class attributes below, implements `initial_state` (and
    `derivatives`), and calls ``super().__init__`` with its resolved parameters.

    Attributes
    ----------
    kernel : module
        The compiled kernel (`fmus.common.jit_cache.load_kernel`): ``STATE_SIZE``,
        ``INPUT_SIZE``, ``OUTPUT_SIZE``, the work-vector layout (``INPUTS``, ``OUTPUTS``,
        ``WORK_SIZE``: the state first), ``advance(work, dt, prm) -> status``
        (`fmus.common.input_limits`), ``derivatives``, ``outputs``, ``stored_energy``,
        ``chamber_volumes``.
    input_names, output_names, output_units, state_names : tuple of str
        Signal names (docs/signals.md) and SI units of the outputs.
    absolute_pressure_states : tuple of int
        Indices of the absolute chamber pressures [Pa] in the state.
    plant_label : str
        How error messages name the plant.
    last_non_finite_inputs, last_clamped_inputs : tuple of str
        Inputs the kernel replaced or clamped during the last `step`.
    non_finite_input_count : int
        Non-finite inputs replaced since `reset`.
    """

    kernel: ModuleType
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    state_names: tuple[str, ...]
    absolute_pressure_states: tuple[int, ...]
    plant_label: str

    def __init__(self, parameters: Mapping[str, float], vector: np.ndarray,
                 idle_inputs: np.ndarray) -> None:
        """Start at the initial state.

        Parameters
        ----------
        parameters : mapping
            Resolved, validated parameters (SI units).
        vector : ndarray
            The kernel's parameter vector built from `parameters`.
        idle_inputs : ndarray
            Inputs that leave the plant at rest (valves closed), used once to load
            every compiled entry point now, so that no later call pays for it.
        """
        kernel = self.kernel
        self._parameters = parameters
        self._vector = vector
        # the one vector the kernel's `advance` reads and writes; the state, the inputs and
        # the outputs are views of it, so a step allocates nothing
        self._work = np.zeros(kernel.WORK_SIZE)
        self._bind_work()
        self._step_given = self._step_rounded = math.nan  # the last dt given to `step`, and its rounding
        self.reset()
        self._inputs[:] = idle_inputs
        kernel.advance(self._work, 0.0, self._vector)
        kernel.derivatives(self._state, idle_inputs, self._vector)
        self._advance = self._compiled_advance()

    def _bind_work(self) -> None:
        """Make the state, inputs and outputs views of `_work` (at creation and after a copy)."""
        kernel = self.kernel
        self._state = self._work[:kernel.STATE_SIZE]
        # the inputs slot as a ctypes array: assigning a sequence to it checks its length and
        # converts to float as a numpy slice assignment does, in a third of the time
        self._inputs = (ctypes.c_double * kernel.INPUT_SIZE).from_buffer(self._work, kernel.INPUTS * 8)
        self._outputs = self._work[kernel.OUTPUTS:kernel.OUTPUTS + kernel.OUTPUT_SIZE].view()
        self._outputs.flags.writeable = False

    def _compiled_advance(self):
        """The kernel's ``advance`` compiled for this plant's argument types, called without
        numba's per-call type dispatch (about 150 ns, a fortieth of a spring-gear step); the
        dispatcher itself if that entry point is not there (another numba version).

        Only ever called with the plant's own work vector, a float and its parameter vector:
        exactly the types it was compiled for.
        """
        dispatcher = self.kernel.advance
        types = (numba.typeof(self._work), numba.float64, numba.typeof(self._vector))
        compiled = getattr(dispatcher, "overloads", {}).get(types)
        return getattr(compiled, "entry_point", dispatcher)

    def __getstate__(self) -> dict:
        """For copy and pickle: everything but the views of `_work` (rebuilt on restore)."""
        state = dict(self.__dict__)
        for name in ("_state", "_inputs", "_outputs", "_advance"):
            del state[name]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_work()
        self._advance = self._compiled_advance()

    @property
    def parameters(self) -> dict[str, float]:
        """The resolved parameters (a copy)."""
        return dict(self._parameters)

    @property
    def kernel_vector(self) -> np.ndarray:
        """The kernel parameter vector (read-only view), for `kernel` functions."""
        view = self._vector.view()
        view.flags.writeable = False
        return view

    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(work vector, parameter vector) the kernel's ``advance`` reads and writes in place
        (for the kernel's compiled FMU step)."""
        return self._work, self._vector

    @property
    def step_rounding(self) -> tuple[float, float]:
        """(the dt last given to `step_in_place`, the dt it integrated over after rounding) [s]."""
        return self._step_given, self._step_rounded

    @property
    def replaced_or_clamped(self) -> bool:
        """Whether the last step replaced or clamped an input (the next step records its status)."""
        return self._last_status != 0

    def initial_state(self) -> np.ndarray:
        """The state at reset, in `state_names` order (override)."""
        raise NotImplementedError

    def reset(self) -> np.ndarray:
        """Return to the initial state; returns the outputs there."""
        self._state[:] = self.initial_state()
        self.last_non_finite_inputs: tuple[str, ...] = ()
        self.last_clamped_inputs: tuple[str, ...] = ()
        self.non_finite_input_count = 0
        self._last_status = 0
        return self.outputs()

    def outputs(self) -> np.ndarray:
        """Current outputs in `output_names` order (SI, gauge pressures)."""
        return self.kernel.outputs(self._state, self._vector)

    def step(self, t: float, dt: float, inputs: Sequence[float]) -> np.ndarray:
        """Advance from time `t` by `dt` [s] with `inputs` held; returns the outputs (a new array).

        The inputs are in `input_names` order and units. The plant keeps all it
        needs in its state, so `t` only documents the call; `dt` must be >= 0. `dt` is
        rounded to 1 ps first (`fmus.common.time_grid.quantise_time`).

        Raises
        ------
        ValueError
            A negative or non-finite `dt`, or the wrong number of inputs.
        FloatingPointError
            If the integration diverged (state left as before the call).
        """
        return self.step_in_place(t, dt, inputs).copy()

    def step_in_place(self, t: float, dt: float, inputs: Sequence[float]) -> np.ndarray:
        """`step` without allocation: returns the core's own read-only output vector.

        The same array comes back from every call, overwritten by the next step (a
        wrapper copies the values out at once, e.g. with ``tolist``). Raises as `step`.
        """
        if dt != self._step_given:  # the same step every time in a co-simulation: rounded once
            if not dt >= 0.0 or dt == math.inf:
                raise ValueError(f"step size dt must be finite and >= 0, got {dt!r}")
            self._step_given, self._step_rounded = dt, quantise_time(dt)
        try:
            self._inputs[:] = inputs
        except (TypeError, ValueError):
            raise ValueError(f"expected {len(self.input_names)} numbers for the inputs {self.input_names}, "
                             f"got {inputs!r}") from None
        status = self._advance(self._work, self._step_rounded, self._vector)
        if status or self._last_status:
            self._record_status(t, status)
        return self._outputs

    def _record_status(self, t: float, status: int) -> None:
        """Raise if the step diverged; else record the inputs the kernel replaced or clamped."""
        if status & DIVERGED:
            raise FloatingPointError(
                f"{self.plant_label}: the state became non-finite integrating from t = {t} s over "
                f"{self._step_rounded} s; the state before the step is kept")
        self._last_status = status
        self.last_non_finite_inputs = tuple(n for i, n in enumerate(self.input_names) if status >> i & 1)
        self.last_clamped_inputs = tuple(n for i, n in enumerate(self.input_names)
                                         if status >> (CLAMPED_SHIFT + i) & 1)
        self.non_finite_input_count += len(self.last_non_finite_inputs)

    def get_state(self) -> np.ndarray:
        """The complete state (a copy), in `state_names` order."""
        return self._state.copy()

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a state from `get_state`.

        Raises
        ------
        ValueError
            Wrong length, a non-finite entry, a non-positive pressure, or what the
            plant's own `_check_state` refuses.
        """
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (self.kernel.STATE_SIZE,):
            raise ValueError(f"state must have {self.kernel.STATE_SIZE} entries, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("state contains non-finite entries")
        if np.any(x[list(self.absolute_pressure_states)] <= 0.0):
            raise ValueError("state has a non-positive absolute pressure")
        self._check_state(x)
        self._state[:] = x

    def _check_state(self, x: np.ndarray) -> None:
        """Raise ValueError if the finite state `x` is impossible for this plant (override)."""

    def stored_energy(self, state: Sequence[float] | None = None) -> float:
        """Stored energy [J] of `state` (default: the current one).

        The terms are listed by the kernel's ``stored_energy``; the sum is constant
        with closed valves and no friction.
        """
        x = self._state if state is None else np.asarray(state, dtype=np.float64)
        return float(self.kernel.stored_energy(x, self._vector))

    def chamber_volumes(self, state: Sequence[float] | None = None) -> np.ndarray:
        """Chamber volumes [m^3] of `state` (default: the current one), in state order."""
        x = self._state if state is None else np.asarray(state, dtype=np.float64)
        return self.kernel.chamber_volumes(x, self._vector)
