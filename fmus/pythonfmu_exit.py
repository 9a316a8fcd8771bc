"""Keep pythonfmu 0.7's binary from corrupting the heap when the host process exits.

What happens without this (Linux, seen as SIGABRT "corrupted double-linked list" after a
process had delivered all its results). The binary keeps its interpreter guard in a
namespace-scope ``std::shared_ptr`` and resets it in a ``__attribute__((destructor))``
function, ``finalizePythonInterpreter``. The library carries STB_GNU_UNIQUE symbols
(``readelf -Ws``: 26 of them, from libstdc++'s regex), so glibc never unloads it:
``dlclose`` (fmpy's ``freeInstance``) is a no-op and every copy of the library a process
ever loaded (one per extraction folder) stays until exit. At exit glibc runs the
``__cxa_atexit`` list first, which destroys the shared_ptr (freeing its 128-byte block,
allocated by ``pythonfmu::createInstance``), and only then the destructor functions, so
``finalizePythonInterpreter`` assigns to a destroyed shared_ptr and releases freed memory
(valgrind: "Invalid read ... inside a block of size 128 free'd"). Whether that aborts
depends on what reused the block, hence 1 in 20-40 processes, more with more FMUs.

Nothing in Python can stop the destruction order, but Python can run the reset first:
`register` puts the library's own exported ``finalizePythonInterpreter`` on the
``__cxa_atexit`` list *after* the library's static destructor was registered (at load),
so it runs *before* it (the list runs last-in first-out). The guard is then released
while it is alive; the static destructor and the destructor function later find an empty
shared_ptr and do nothing. The library copy is pinned with RTLD_NODELETE so the function
is still mapped at exit even under a libc that would unload it. In a host that is not
Python (C, Ecos), this is also what the binary itself means to do at unload: its guard
thread finalises the interpreter.

No pythonfmu code is copied or patched: this calls one exported function of the binary.
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Optional

__all__ = ["register"]

#: library copies (real paths) whose reset is already on the exit list
_registered: set = set()


def register(library: Optional[Path]) -> bool:
    """Put `library`'s ``finalizePythonInterpreter`` on the process's exit list, once per
    library copy. Returns True if it is registered (now or before); False where it does not
    apply (no such library loaded, another platform, a libc without ``__cxa_atexit``)."""
    if library is None:
        return False
    key = os.path.realpath(library)
    if key in _registered:
        return True
    try:
        # the copy the host already loaded (RTLD_NOLOAD: never load a second one), pinned
        handle = ctypes.CDLL(key, mode=os.RTLD_NOLOAD | os.RTLD_NODELETE | os.RTLD_LAZY)
        reset = handle.finalizePythonInterpreter
        cxa_atexit = ctypes.CDLL(None).__cxa_atexit
    except (OSError, AttributeError):
        return False
    cxa_atexit.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
    cxa_atexit.restype = ctypes.c_int
    if cxa_atexit(ctypes.cast(reset, ctypes.c_void_p), None, None) != 0:
        return False
    _registered.add(key)
    return True
