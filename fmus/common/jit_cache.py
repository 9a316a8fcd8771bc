"""Load numba kernel modules so that their compiled code survives FMU extraction.

numba's ``cache=True`` stores machine code beside the source file (or under
NUMBA_CACHE_DIR in a folder named after the source's *path*). An FMU is unpacked
into a fresh temporary folder for every run, so both locations change and the
compile cost (seconds) lands in every run (models.md G).

`load_kernel` therefore imports a kernel module from a copy kept in a persistent
per-user folder whose name is the SHA-256 of everything the compiled code depends
on: the kernel's source, every source file of `fmus.common` (the formulas kernels
inline), the Python and numba versions. The path is stable across runs and
extractions, so numba's own cache beside the copy is found again; any change of a
formula yields a new folder, so stale machine code is never used.

Folder: ``$PAMCOSIM_KERNEL_CACHE`` if set, else ``$XDG_CACHE_HOME/pam-cosim/kernels``
(``~/.cache`` by default; ``%LOCALAPPDATA%`` on Windows). If it cannot be written,
the kernel is imported in place (correct, only slower to start) with a warning.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
import warnings
from pathlib import Path
from types import ModuleType

import numba

from fmus.common.files import write_atomically

__all__ = ["kernel_cache_folder", "load_kernel"]

_COMMON_DIR = Path(__file__).resolve().parent


def kernel_cache_folder() -> Path:
    """The persistent per-user folder holding kernel copies and their numba caches."""
    configured = os.environ.get("PAMCOSIM_KERNEL_CACHE")
    if configured:
        return Path(configured)
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        base = Path(os.environ["LOCALAPPDATA"])
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "pam-cosim" / "kernels"


def _dependency_digest(kernel_source: bytes) -> str:
    digest = hashlib.sha256()
    digest.update(f"python {sys.version_info[:3]} numba {numba.__version__}\n".encode())
    digest.update(kernel_source)
    for path in sorted(_COMMON_DIR.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:20]


def load_kernel(module_name: str) -> ModuleType:
    """Import the numba kernel module `module_name` from its persistent copy.

    Parameters
    ----------
    module_name : str
        Absolute module name, e.g. ``fmus.pam_plant.spring_gear_arm_kernel``. The
        kernel may import compiled code only from `fmus.common` (that is what the
        cache key covers).

    Returns
    -------
    module
        The loaded kernel (the same object on every call in one process).
    """
    spec = importlib.util.find_spec(module_name)
    if spec is None or spec.origin is None:
        raise ImportError(f"kernel module {module_name!r} not found")
    source = Path(spec.origin).read_bytes()
    short_name = module_name.rsplit(".", 1)[-1]
    digest = _dependency_digest(source)
    cached_name = f"_pamcosim_{short_name}_{digest}"
    if cached_name in sys.modules:
        return sys.modules[cached_name]
    copy = kernel_cache_folder() / f"{short_name}-{digest}" / f"{short_name}.py"
    try:
        if not copy.is_file() or copy.read_bytes() != source:
            write_atomically(copy, source)
    except OSError as error:
        warnings.warn(f"kernel cache {copy.parent} not writable ({error}); "
                      f"{module_name} compiles in every process", RuntimeWarning, stacklevel=2)
        return importlib.import_module(module_name)
    cached_spec = importlib.util.spec_from_file_location(cached_name, copy)
    module = importlib.util.module_from_spec(cached_spec)
    sys.modules[cached_name] = module
    try:
        cached_spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[cached_name]
        raise
    return module
