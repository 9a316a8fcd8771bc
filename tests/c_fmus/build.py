"""Compile the C FMUs of this folder into .fmu archives (gcc or cc, FMI 2.0 headers from
the installed fmpy package): ``<name>.c`` + ``<name>.xml`` -> ``<ModelIdentifier>.fmu``."""
from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).resolve().parent
#: source stem -> model identifier
C_FMUS = {"counter": "Counter", "feedthrough": "FeedThrough"}


def c_compiler() -> str | None:
    return shutil.which("cc") or shutil.which("gcc")


def build_c_fmu(stem: str, out_dir: Path) -> Path:
    """Compile ``<stem>.c`` into a shared library and zip it with ``<stem>.xml``."""
    compiler = c_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler (cc or gcc) on PATH")
    xml = HERE / f"{stem}.xml"
    root = ET.parse(xml).getroot()
    identifier, guid = root.find("CoSimulation").get("modelIdentifier"), root.get("guid")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    library = out_dir / f"{identifier}.so"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-Wall", "-Werror", f"-I{headers}", f"-I{HERE}",
                    f'-DMODEL_GUID="{guid}"', "-o", str(library), str(HERE / f"{stem}.c")],
                   check=True, capture_output=True, text=True)
    fmu = out_dir / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.write(xml, "modelDescription.xml")
        archive.write(library, f"binaries/linux64/{identifier}.so")
        archive.write(HERE / f"{stem}.c", f"sources/{stem}.c")
        archive.write(HERE / "fmu_skeleton.h", "sources/fmu_skeleton.h")
    library.unlink()
    return fmu


def build_c_fmus(out_dir: Path) -> dict[str, Path]:
    """Every C FMU of this folder, by model identifier."""
    return {identifier: build_c_fmu(stem, out_dir) for stem, identifier in C_FMUS.items()}
