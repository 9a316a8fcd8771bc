"""The environment a host that is not a Python program needs to load pam-cosim's FMUs.

The FMUs' binaries (pythonfmu) embed CPython and link none of it: inside a Python program
the interpreter is already there, but a C/C++ host (a C program, Ecos's or OMSimulator's
command-line tool, Simulink) has to provide it. Three variables do that on Linux:

- ``LD_PRELOAD``: the shared libpython of this interpreter (else ``fmi2Instantiate`` fails
  with ``undefined symbol: _Py_NoneStruct``);
- ``PYTHONHOME``: the base installation, where the standard library lives;
- ``PYTHONPATH``: the folders of this environment's packages (numpy, scipy, numba,
  python-control, ...): site-packages and every folder a ``.pth`` file added to `sys.path`.

`pamcosim host-env` prints them for ``eval`` in a shell (or as JSON with ``--json``).
"""
from __future__ import annotations

import json
import shlex
import subprocess
import sys
import sysconfig
from pathlib import Path

#: what each variable is for, printed as a comment above it
PURPOSES = {
    "LD_PRELOAD": "libpython, loaded before the host: else fmi2Instantiate fails (undefined symbol _Py_NoneStruct)",
    "PYTHONHOME": "the base Python installation (standard library)",
    "PYTHONPATH": "this environment's packages (site-packages and the folders its .pth files add)",
}


class HostEnvError(Exception):
    """This Python cannot serve a non-Python host (no shared libpython, unsupported platform)."""


def libpython() -> Path:
    """The shared library of the running interpreter (``libpython3.X.so.1.0``)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise HostEnvError(f"{sys.executable} is built without a shared libpython (Py_ENABLE_SHARED=0); "
                           "a non-Python host needs one: use a Python built with --enable-shared")
    path = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not path.is_file():
        raise HostEnvError(f"libpython not found at {path} (LIBDIR/INSTSONAME of {sys.executable})")
    return path


def package_folders() -> list[str]:
    """The folders that hold this environment's packages: the `sys.path` of this interpreter
    started isolated (``-I``: no script folder, no PYTHONPATH, no user site) less the
    standard library, i.e. site-packages and the folders its ``.pth`` files add. Path hooks
    (an editable install's finder) cannot travel in PYTHONPATH; our FMUs bundle their code."""
    isolated = subprocess.run([sys.executable, "-I", "-c", "import json, sys; print(json.dumps(sys.path))"],
                              capture_output=True, text=True, check=True)
    stdlib = {Path(sysconfig.get_paths()[key]).resolve() for key in ("stdlib", "platstdlib")}
    folders = []
    for entry in json.loads(isolated.stdout):
        if not entry or not Path(entry).is_dir():
            continue
        path = Path(entry).resolve()
        if any(path == lib or lib in path.parents for lib in stdlib) and "site-packages" not in path.parts:
            continue
        if str(path) not in folders:
            folders.append(str(path))
    return folders


def host_environment() -> dict[str, str]:
    """``{"LD_PRELOAD": ..., "PYTHONHOME": ..., "PYTHONPATH": ...}`` for this interpreter."""
    if not sys.platform.startswith("linux"):
        raise HostEnvError(f"host-env knows Linux hosts only (this is {sys.platform}); pythonfmu ships "
                           "linux64 and win64 binaries, see the README for Windows")
    return {"LD_PRELOAD": str(libpython()), "PYTHONHOME": sys.base_prefix,
            "PYTHONPATH": ":".join(package_folders())}


def shell_text(environment: dict[str, str]) -> str:
    """`environment` as ``export`` lines with a comment above each, for ``eval`` in sh/bash/zsh."""
    lines = ["# The environment a host that is not a Python program (a C/C++ tool) needs to load",
             f"# pam-cosim's FMUs with Python {sys.version.split()[0]} from {sys.prefix}.",
             '# Use: eval "$(pamcosim host-env)"; then start the tool from this shell.']
    for name, value in environment.items():
        lines.append(f"# {PURPOSES[name]}")
        lines.append(f"export {name}={shlex.quote(value)}")
    return "\n".join(lines) + "\n"


def json_text(environment: dict[str, str]) -> str:
    return json.dumps(environment, indent=2) + "\n"
