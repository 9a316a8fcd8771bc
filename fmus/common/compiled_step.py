"""What every compiled FMU step shares: its C signature, the control vector's time and the
FMI contract check (numba; no FMI here).

A compiled step is a numba ``cfunc`` that the FMU's own binary calls for ``fmi2DoStep``
without Python (`fmus.fmu_binary.CompiledStep`). It is called as
``step(arrays, t, h)``:

- ``arrays[0]``: the binary's Real store (the FMU's Real inputs, outputs and locals, then
  its parameters), indexed by the slots the wrapper looked up;
- ``arrays[1]``: the control vector, whose entry `TIME` is the FMU's time [s] and whose
  other entries the wrapper defines (slots, step sizes, flags);
- ``arrays[2:]``: the core's own arrays (state, parameters, tables);
- t, h: the communication point and step size [s].

It returns `TAKEN` after computing bit for bit what the Python step would, or `LEFT` (or
anything else) to leave the step to the Python step; the binary then puts back every value
it was told to save, so a step left half done changes nothing.
"""
from __future__ import annotations

import math

from numba import types
from numba.extending import register_jitable

#: ``long step(double **arrays, double t, double h)``
SIGNATURE = types.int64(types.CPointer(types.CPointer(types.float64)), types.float64, types.float64)
#: returned when the compiled step took the step
TAKEN = 1
#: returned to leave the step to Python
LEFT = 0
#: entry of the control vector holding the FMU's time [s]
TIME = 0


@register_jitable
def starts_where_the_last_ended(time, t, h):
    """The contract check of `fmus.fmu_base.PamFmuBase.do_step` on the step from `t` by `h`
    [s] of an FMU at `time` [s]: a positive finite step from where the last one ended
    (1e-9 relative)."""
    return 0.0 < h < math.inf and abs(t - time) <= 1e-9 * max(1.0, abs(time))


# ---------------------------------------------------------------- a plant core's step
# Control vector of a `fmus.pam_plant.kernel_plant.KernelPlant` step, after TIME:
PLANT_STEP_GIVEN = 1     # the step size h the core last rounded [s] (other sizes go to Python)
PLANT_STEP_ROUNDED = 2   # its rounding, the dt `advance` integrates over [s]
PLANT_VECTOR_SIZE = 3    # entries of the kernel's parameter vector
PLANT_SLOTS = 4          # the Real-store slots of the inputs, then of the outputs


def plant_control_size(input_size: int, output_size: int) -> int:
    """Entries of a plant step's control vector."""
    return PLANT_SLOTS + input_size + output_size


@register_jitable
def plant_step_begins(real, control, work, t, h, inputs, input_size):
    """The first half of a plant core's compiled step (the kernel's ``fmu_step``): True if
    it can take the step as the plant wrapper's Python step does when nothing is to be
    said (a step from where the last ended, of the size the core last rounded, finite
    inputs), with the inputs copied from the Real store `real` into the work vector `work`
    (at `inputs`). False leaves the step to Python.

    The kernel then integrates with its ``advance(work, control[PLANT_STEP_ROUNDED], prm)``
    and leaves the step to Python unless that returns status 0 (nothing replaced, clamped
    or diverged); then `plant_step_ends`.
    """
    if not starts_where_the_last_ended(control[TIME], t, h) or h != control[PLANT_STEP_GIVEN]:
        return False
    for i in range(input_size):
        value = real[int(control[PLANT_SLOTS + i])]
        if not math.isfinite(value):
            return False
        work[inputs + i] = value
    return True


@register_jitable
def plant_step_ends(real, control, work, t, h, input_size, outputs, output_size):
    """The second half: the outputs (at `outputs` in `work`) into the Real store, the time
    advanced. Returns `TAKEN`."""
    for i in range(output_size):
        real[int(control[PLANT_SLOTS + input_size + i])] = work[outputs + i]
    control[TIME] = t + h
    return TAKEN
