"""The FMU's own C binary (``fmus/binary/pamcosim_fmi2.c``), as the Python slave sees it.

On Linux every pam-cosim FMU's binary ``binaries/linux64/<model>.so`` is a thin C layer in
front of pythonfmu's binary (``<model>.pythonfmu.so`` beside it). It gives the slave two
things pythonfmu 0.7 lacks:

- `FmuBinary.flag_error`: the FMI call in progress returns ``fmi2Error`` (pythonfmu itself
  can only say OK, Discard or Fatal);
- `FmuBinary.attach_store`: a store of every Real value in C memory, from which the binary
  serves ``fmi2GetReal`` and into which it writes ``fmi2SetReal`` of Real inputs without
  calling Python. The slave reads its inputs from the store when a step starts and writes
  its outputs into it when the step ends (`RealStore`).

Where the FMU runs under pythonfmu's binary alone (Windows, an FMU built before this layer
existed) `open_binary` returns None and the slave works as before, through pythonfmu.
"""
from __future__ import annotations

import ctypes
import os
import struct
import sys
from pathlib import Path
from typing import Optional, Sequence

__all__ = ["BACKEND_SUFFIX", "FmuBinary", "RealStore", "binary_path", "backend_path", "open_binary"]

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


class RealStore:
    """The Real values the binary serves without Python, as the slave reads and writes them.

    Layout (doubles): the `inputs` first, then the `dynamic` variables (outputs and locals,
    written after every step), then the rest (parameters, read back by the binary after any
    call that may change them).
    """

    def __init__(self, address: int, n_inputs: int, n_dynamic: int, n_values: int):
        self._buffer = (ctypes.c_double * max(n_values, 1)).from_address(address)
        self._inputs = struct.Struct(f"={n_inputs}d")
        self._dynamic = struct.Struct(f"={n_dynamic}d")
        self._dynamic_offset = 8 * n_inputs

    def inputs(self) -> tuple:
        """The inputs as the host last set them (floats, in the order given to `attach_store`)."""
        return self._inputs.unpack_from(self._buffer, 0)

    def write_dynamic(self, values: Sequence[float]) -> None:
        """Publish the outputs and locals after a step (in the order given to `attach_store`)."""
        self._dynamic.pack_into(self._buffer, self._dynamic_offset, *values)


class FmuBinary:
    """Our binary, loaded by the host (never loaded a second time from here)."""

    def __init__(self, library: ctypes.CDLL):
        self._library = library
        self._flag_error = library.pamcosim_flag_error
        self._flag_error.restype = None
        self._flag_error.argtypes = ()
        self._attach = library.pamcosim_attach
        self._attach.restype = ctypes.c_int
        self._attach.argtypes = (ctypes.c_size_t, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t, ctypes.c_size_t)
        self._store = library.pamcosim_store
        self._store.restype = ctypes.c_void_p
        self._store.argtypes = ()

    def flag_error(self) -> None:
        """The FMI call in progress returns fmi2Error (log the reason before or after)."""
        self._flag_error()

    def attach_store(self, n_references: int, inputs: Sequence[int], dynamic: Sequence[int],
                     static: Sequence[int]) -> Optional[RealStore]:
        """Give the binary the Real value references it serves from C: `inputs` (the host's
        fmi2SetReal writes them into the store), `dynamic` (written by the slave after each
        step) and `static` (every other Real). Call it during an FMI call (the store belongs to
        that call's instance). None if the binary refuses (no call running)."""
        references = tuple(inputs) + tuple(dynamic) + tuple(static)
        array = (ctypes.c_uint * max(len(references), 1))(*references)
        if self._attach(n_references, array, len(references), len(inputs)) != 0:
            return None
        address = self._store()
        if not address:
            return None
        return RealStore(address, len(inputs), len(dynamic), len(references))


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
