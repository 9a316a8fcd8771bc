"""What an FMU needs from its host's Python, checked before any third-party import.

pythonfmu FMUs run inside the host's Python interpreter and import numpy, scipy, numba
and python-control from the host's environment. The build writes the FMU's needs into
``resources/requirements.txt`` (pip's format, one package a line, with the import name as
a comment, and the supported Python versions in a comment line):

    # python >=3.11,<3.14
    numpy<2.5,>=2.0  # import numpy

Every wrapper script of a built FMU starts with `check_host()`: a missing package then
fails ``fmi2Instantiate`` with a message that names it and the pip command that installs
it, instead of a bare ``ModuleNotFoundError`` deep inside a core. Only the standard
library is used here.
"""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path
from typing import List, Optional, Tuple

__all__ = ["REQUIREMENTS_FILE", "HostRequirementError", "check_host", "parse_requirements"]

#: the file's name, in the FMU's resources folder (the parent of the bundled package)
REQUIREMENTS_FILE = "requirements.txt"


class HostRequirementError(ImportError):
    """The host's Python lacks something the FMU needs (the message says what and how to fix it)."""


def parse_requirements(text: str) -> Tuple[Optional[str], List[Tuple[str, str]]]:
    """(Python version specifier or None, [(requirement, import name)]) of a requirements text."""
    python = None
    requirements = []
    for line in text.splitlines():
        line = line.strip()
        match = re.fullmatch(r"#\s*python\s+(\S+)", line)
        if match:
            python = match.group(1)
            continue
        if not line or line.startswith("#"):
            continue
        requirement, _, comment = line.partition("#")
        module = re.fullmatch(r"\s*import\s+(\w+)\s*", comment)
        if module is None:
            raise ValueError(f"{REQUIREMENTS_FILE}: line {line!r} lacks its '# import NAME' comment")
        requirements.append((requirement.strip(), module.group(1)))
    return python, requirements


def _version_allowed(specifier: str, version: Tuple[int, int]) -> bool:
    """Whether Python `version` (major, minor) satisfies ``>=3.11,<3.14``-style `specifier`."""
    for clause in specifier.split(","):
        match = re.fullmatch(r"\s*(>=|<=|<|>|==)\s*(\d+)\.(\d+)\s*", clause)
        if match is None:
            continue  # a form this check does not read: leave it to pip
        bound = (int(match.group(2)), int(match.group(3)))
        ok = {">=": version >= bound, "<=": version <= bound, "<": version < bound,
              ">": version > bound, "==": version == bound}[match.group(1)]
        if not ok:
            return False
    return True


def check_host(model_name: str, resources: Optional[Path] = None) -> None:
    """Raise `HostRequirementError` naming every package of the FMU's requirements that the
    running Python cannot import, with the pip command that installs them.

    Parameters
    ----------
    model_name : str
        The FMU's model name, for the message.
    resources : Path, optional
        The FMU's resources folder (default: the parent of this package). Without a
        requirements file (the source tree, not a built FMU) nothing is checked.
    """
    folder = Path(resources) if resources is not None else Path(__file__).resolve().parent.parent
    path = folder / REQUIREMENTS_FILE
    if not path.is_file():
        return
    python, requirements = parse_requirements(path.read_text())
    running = sys.version_info[:2]
    problems = []
    if python and not _version_allowed(python, running):
        problems.append(f"it needs Python {python}, the host runs Python {running[0]}.{running[1]}")
    missing = [(req, module) for req, module in requirements if importlib.util.find_spec(module) is None]
    if missing:
        names = ", ".join(f"{module} ({req})" for req, module in missing)
        command = " ".join(f"'{req}'" for req, _ in missing)
        problems.append(f"the host's Python ({sys.executable or 'embedded'}) lacks {names}; install with "
                        f"`python -m pip install {command}` in the environment the host's Python uses "
                        f"(all requirements: {path.name} in the FMU's resources)")
    if problems:
        raise HostRequirementError(f"{model_name} cannot run in this host: " + "; ".join(problems))
