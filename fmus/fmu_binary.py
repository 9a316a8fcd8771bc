"""The FMU's own C binary (``fmus/binary/pamcosim_fmi2.c``), as the Python slave sees it.

On Linux every pam-cosim FMU's binary ``binaries/linux64/<model>.so`` is a thin C layer in
front of pythonfmu's binary (``<model>.pythonfmu.so`` beside it). It gives the slave two
things pythonfmu 0.7 lacks:

- `FmuBinary.flag_error`: the FMI call in progress returns ``fmi2Error`` (pythonfmu itself
  can only say OK, Discard or Fatal);
- `FmuBinary.set_step_function`: ``fmi2DoStep`` calls the slave's step directly, one Python
  call instead of pythonfmu's (which also builds its log-buffer strings on every call);
- `FmuBinary.attach_store`: stores of the variables' values in C memory, from which the
  binary serves fmi2GetReal/Integer/Boolean/String and into which it writes fmi2SetReal of
  Real inputs without calling Python. The slave reads its inputs from the store when a
  step starts and writes its outputs and locals into it when the step ends (`Store`);
- `FmuBinary.arm_compiled_step`: a compiled form of the slave's step (`CompiledStep`, a C
  function such as a numba cfunc) that fmi2DoStep calls without Python while it takes the
  steps; the slave's resume function (`FmuBinary.set_resume_function`) reads the store back
  before the next call that reaches Python.

Where the FMU runs under pythonfmu's binary alone (Windows, an FMU built before this layer
existed) `open_binary` returns None and the slave works as before, through pythonfmu.
"""
from __future__ import annotations

import ctypes
import os
import struct
import sys
from pathlib import Path
from operator import attrgetter
from typing import Callable, Optional, Sequence

__all__ = ["BACKEND_SUFFIX", "STORE_TYPES", "CompiledStep", "FmuBinary", "Store", "binary_path", "backend_path",
           "open_binary"]

#: pythonfmu's binary travels beside ours as <model identifier> + BACKEND_SUFFIX
BACKEND_SUFFIX = ".pythonfmu.so"


def binary_path(resources: Optional[str], model_identifier: str) -> Optional[Path]:
    """The FMU binary of this platform next to `resources` (the FMU's resources folder)."""
    if not resources or not sys.platform.startswith("linux"):
        return None
    path = Path(resources).parent / "binaries" / "linux64" / f"{model_identifier}.so"
    return path if path.is_file() else None


def backend_path(resources: Optional[str], model_identifier: str) -> Optional[Path]:
    """pythonfmu's binary of this FMU: beside ours, or the FMU binary itself if it has no
    layer of ours in front."""
    binary = binary_path(resources, model_identifier)
    if binary is None:
        return None
    backend = binary.with_name(model_identifier + BACKEND_SUFFIX)
    return backend if backend.is_file() else binary


#: variable type -> (number of its store in the binary, struct format of one value)
STORE_TYPES = {"Real": (0, "d"), "Integer": (1, "i"), "Boolean": (2, "i"), "String": (3, None)}


class Store:
    """The values of one variable type the binary serves without Python, as the slave reads
    and writes them.

    Layout: the inputs first (Real only), then the dynamic variables (outputs and locals,
    written by the slave after every step), then the rest (parameters, read back by the
    binary after any call that may change them). The two methods return closures for the
    slave's `do_step`, so a step pays one Python call for its inputs and one for its outputs.
    Strings are copies the binary owns: the slave never reads or writes them.
    """

    def __init__(self, address: int, value_format: Optional[str], n_inputs: int):
        self._format = value_format
        self._n_inputs = n_inputs
        self._address = address

    def _view(self, count: int):
        c_type = ctypes.c_double if self._format == "d" else ctypes.c_int
        return memoryview((c_type * max(count, 1)).from_address(self._address)).cast("B")

    def input_reader(self, attributes: dict, names: Sequence[str]) -> Optional[Callable[[], None]]:
        """A function that sets ``attributes[name]`` to each input as the host last set it
        (`names` in the order given to `FmuBinary.attach_store`); None without inputs."""
        if not names:
            return None
        unpack, buffer = struct.Struct(f"={len(names)}{self._format}").unpack_from, self._view(len(names))
        update, names = attributes.update, tuple(names)
        return lambda: update(zip(names, unpack(buffer, 0)))

    def dynamic_reader(self, attributes: dict, names: Sequence[str]) -> Optional[Callable[[], None]]:
        """The inverse of `dynamic_writer` for plain attributes: a function that sets
        ``attributes[name]`` to each dynamic value in the store (`names` in the order given to
        `FmuBinary.attach_store`); None without any."""
        if not names:
            return None
        unpack = struct.Struct(f"={len(names)}{self._format}").unpack_from
        offset = struct.calcsize(self._format) * self._n_inputs
        buffer, update, names = self._view(self._n_inputs + len(names)), attributes.update, tuple(names)
        return lambda: update(zip(names, unpack(buffer, offset)))

    def dynamic_writer(self, slave, variables: Sequence, plain: set) -> Optional[Callable[[], None]]:
        """A function that writes the values of `variables` (the dynamic ones, in the order
        given to `FmuBinary.attach_store`) into the store: read as attributes of `slave` where
        their references are in `plain`, else through their getters; None without any."""
        if not variables:
            return None
        pack = struct.Struct(f"={len(variables)}{self._format}").pack_into
        offset = struct.calcsize(self._format) * self._n_inputs
        buffer = self._view(self._n_inputs + len(variables))
        if all(var.value_reference in plain for var in variables):
            read = attrgetter(*(var.local_name for var in variables))
            if len(variables) == 1:
                return lambda: pack(buffer, offset, read(slave))
            return lambda: pack(buffer, offset, *read(slave))
        getters = tuple(var.getter for var in variables)
        return lambda: pack(buffer, offset, *[get() for get in getters])


class CompiledStep:
    """A compiled form of a slave's step, as `FmuBinary.arm_compiled_step` hands it over.

    Parameters
    ----------
    address : int
        The C function ``long step(double **arrays, double t, double h)``: it returns 1 when it
        took the step (outputs written into the Real store), anything else to leave the step
        to Python. ``arrays[0]`` is the binary's Real store (inputs, then outputs and locals,
        then parameters: `Store`), ``arrays[1:]`` are `arrays`.
    arrays : sequence of numpy.ndarray
        Contiguous float64 arrays the function reads and writes; ``arrays[0]`` is the control
        vector, whose entry 0 is the FMU's time [s] (`fmus.common.compiled_step`). Kept
        alive here; they must not be reallocated while the step is armed.
    saved_real : int
        Leading values of the Real store put back when the function does not take a step.
    saved : sequence of int
        The same, per array.
    """

    def __init__(self, address: int, arrays: Sequence, saved_real: int, saved: Sequence[int]):
        if len(saved) != len(arrays):
            raise ValueError("CompiledStep: one saved length per array")
        for array, count in zip(arrays, saved):
            if array.dtype.char != "d" or not array.flags.c_contiguous or not 0 <= count <= array.size:
                raise ValueError("CompiledStep: arrays must be C-contiguous float64, saved within their size")
        self.address = address
        self.arrays = tuple(arrays)
        self.control = self.arrays[0]
        self._pointers = (ctypes.c_void_p * len(arrays))(*(array.ctypes.data for array in arrays))
        self._saved = (ctypes.c_size_t * (len(arrays) + 1))(saved_real, *saved)


class FmuBinary:
    """Our binary, loaded by the host (never loaded a second time from here)."""

    def __init__(self, library: ctypes.CDLL):
        self._library = library
        self._flag_error = library.pamcosim_flag_error
        self._flag_error.restype = None
        self._flag_error.argtypes = ()
        self._attach = library.pamcosim_attach
        self._attach.restype = ctypes.c_int
        self._attach.argtypes = (ctypes.c_int, ctypes.c_size_t, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                                 ctypes.c_size_t)
        self._store = library.pamcosim_store
        self._store.restype = ctypes.c_void_p
        self._store.argtypes = (ctypes.c_int,)
        self._detach = library.pamcosim_detach
        self._detach.restype = None
        self._detach.argtypes = ()
        self._set_step = library.pamcosim_set_step_function
        self._set_step.restype = ctypes.c_int
        self._set_step.argtypes = (ctypes.py_object,)
        self._set_resume = getattr(library, "pamcosim_set_resume_function", None)
        if self._set_resume is not None:
            self._set_resume.restype = ctypes.c_int
            self._set_resume.argtypes = (ctypes.py_object,)
            self._arm = library.pamcosim_arm_compiled_step
            self._arm.restype = ctypes.c_int
            self._arm.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)

    def set_resume_function(self, resume: Callable[[], None]) -> bool:
        """Let the binary call `resume()` before the first call that reaches Python after
        compiled steps: it reads the FMU's time, inputs and outputs back from the store and
        never raises. The caller keeps it alive (the binary holds a borrowed reference). False
        where the binary has no compiled steps."""
        return self._set_resume is not None and self._set_resume(resume) == 0

    def arm_compiled_step(self, step: CompiledStep) -> bool:
        """Let fmi2DoStep call `step` from the next step on, until a call reaches Python (the
        instance of the call in progress). False if the binary refuses."""
        pointers = step._pointers
        return self._arm(step.address, pointers, len(pointers), step._saved) == 0

    def set_step_function(self, step: Callable[[float, float], int]) -> bool:
        """Let the binary's fmi2DoStep call `step(t, h)` directly (one Python call per step,
        not pythonfmu's): it returns 1 to refuse the step, plus 2 when it logged messages.
        The caller keeps `step` alive while its stores are attached (the binary holds a
        borrowed reference). False where the binary cannot call Python itself."""
        return self._set_step(step) == 0

    def detach_stores(self) -> None:
        """Take back every store of the instance of the call in progress (all calls then go
        through pythonfmu)."""
        self._detach()

    def flag_error(self) -> None:
        """The FMI call in progress returns fmi2Error (log the reason before or after)."""
        self._flag_error()

    def attach_store(self, kind: str, n_references: int, inputs: Sequence[int], dynamic: Sequence[int],
                     static: Sequence[int]) -> Optional[Store]:
        """Give the binary the value references of type `kind` ("Real", "Integer", "Boolean",
        "String") it serves from C: `inputs` (Real only: the host's fmi2SetReal writes them
        into the store), `dynamic` (written by the slave after each step) and `static` (read
        back by the binary after calls that may change them). Call it during an FMI call (the
        store belongs to that call's instance). None if the binary refuses."""
        number, value_format = STORE_TYPES[kind]
        references = tuple(inputs) + tuple(dynamic) + tuple(static)
        array = (ctypes.c_uint * max(len(references), 1))(*references)
        if self._attach(number, n_references, array, len(references), len(inputs)) != 0:
            return None
        address = self._store(number)
        if not address:
            return None
        return Store(address, value_format, len(inputs))


def open_binary(resources: Optional[str], model_identifier: str) -> Optional[FmuBinary]:
    """Our binary if this slave is being instantiated through it, else None."""
    path = binary_path(resources, model_identifier)
    if path is None:
        return None
    try:
        # the copy the host loaded (RTLD_NOLOAD: never a second one), pinned for our pointers into it
        library = ctypes.CDLL(os.path.realpath(path), mode=os.RTLD_NOLOAD | os.RTLD_NODELETE | os.RTLD_LAZY)
        current = library.pamcosim_current
    except (OSError, AttributeError):
        return None  # pythonfmu's binary alone
    current.restype = ctypes.c_void_p
    current.argtypes = ()
    if not current():
        return None  # loaded, but this instance is not being created through it
    return FmuBinary(library)
