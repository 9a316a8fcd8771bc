"""What an FMU declares, read from its ``modelDescription.xml``: the one reader the master's
FMU slave, the HIL schema and the sweep use.

- `signal_of`: the `Signal` of a Real variable (unit, display unit and factor, start);
- `FmuDescription`: one FMU file, with its variables by name, its parameters, the
  parameters that name a data file the FMU reads (`file_parameters`) and the digest of
  what it computes (`content_digest`).
"""
from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
import zipfile
from functools import cached_property
from pathlib import Path

from fmpy import read_model_description

from orchestrator.signals import Signal

#: attributes of ``<fmiModelDescription>`` that stamp a build and not what the FMU computes
BUILD_STAMPS = ("guid", "generationDateAndTime")


class ModelDescriptionError(ValueError):
    """An FMU declares something the master cannot use; the message names it."""


def signal_of(model_description, variable) -> Signal:
    """`Signal` description of an fmpy `ScalarVariable` (Real), display factor from its
    unit's ``<DisplayUnit>``."""
    start = float(variable.start) if variable.start not in (None, "") else 0.0
    unit, display, factor = variable.unit or "1", variable.displayUnit or "", 1.0
    if display and display != unit:
        for definition in model_description.unitDefinitions:
            if definition.name == unit:
                for candidate in definition.displayUnits:
                    if candidate.name == display:
                        factor = float(candidate.factor)
                        if candidate.offset:
                            raise ModelDescriptionError(f"{variable.name}: display unit {display} has an offset")
    return Signal(variable.name, unit, display if factor != 1.0 or display != unit else "",
                  variable.description or "", start, factor)


def is_file_parameter(variable) -> bool:
    """The convention of the project's FMUs: a String parameter named ``file`` or ``*_file``
    holds the path of a data file the FMU reads."""
    return (variable.type == "String" and variable.causality == "parameter"
            and (variable.name == "file" or variable.name.endswith("_file")))


class FmuDescription:
    """The model description of the FMU file `path` (read once, on first use)."""

    def __init__(self, path):
        self.path = Path(path)

    @cached_property
    def model_description(self):
        """fmpy's `ModelDescription` of the file."""
        return read_model_description(str(self.path))

    @cached_property
    def variables(self) -> dict:
        """Variable name -> fmpy `ScalarVariable`."""
        return {v.name: v for v in self.model_description.modelVariables}

    def signals(self, causality: str) -> tuple[Signal, ...]:
        """Every Real variable of `causality` (``input``, ``output``), in declaration order."""
        return tuple(signal_of(self.model_description, v) for v in self.model_description.modelVariables
                     if v.type == "Real" and v.causality == causality)

    def parameter_names(self) -> list[str]:
        return [v.name for v in self.model_description.modelVariables if v.causality == "parameter"]

    def settable_names(self) -> set[str]:
        """What a scenario may set: the parameters and the start values of the inputs."""
        return {v.name for v in self.model_description.modelVariables if v.causality in ("parameter", "input")}

    def file_parameters(self) -> list[str]:
        """The parameters that name a data file (`is_file_parameter`)."""
        return [v.name for v in self.model_description.modelVariables if is_file_parameter(v)]

    def content_digest(self) -> str:
        """SHA-256 of everything in the FMU that decides what it computes: every member's
        bytes, ``modelDescription.xml`` as canonical XML (C14N 2.0) without the build stamps
        (`BUILD_STAMPS`), so rebuilding unchanged sources gives the same digest and any
        change another."""
        digest = hashlib.sha256()
        with zipfile.ZipFile(self.path) as archive:
            for name in sorted(archive.namelist()):
                content = archive.read(name)
                if name == "modelDescription.xml":
                    content = _without_build_stamps(content)
                digest.update(f"{name}\0{len(content)}\0".encode())
                digest.update(content)
        return digest.hexdigest()


def _without_build_stamps(xml: bytes) -> bytes:
    root = ET.fromstring(xml)
    for attribute in BUILD_STAMPS:
        root.attrib.pop(attribute, None)
    return ET.canonicalize(ET.tostring(root, encoding="unicode")).encode()
