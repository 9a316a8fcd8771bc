"""Default locations: where FMUs are built and found."""
from __future__ import annotations

import os
from pathlib import Path


def fmu_dir() -> Path:
    """FMU folder: ``$PAMCOSIM_FMU_DIR`` or ``build/fmus`` under the current directory."""
    return Path(os.environ.get("PAMCOSIM_FMU_DIR", Path.cwd() / "build" / "fmus"))


def component_fmu_path(fmu: str, folder: Path) -> Path:
    """The FMU file of a component: its ``fmu`` entry if that is a ``.fmu`` path, else
    ``folder/<fmu>.fmu`` (a model name from the catalog)."""
    return Path(fmu) if fmu.endswith(".fmu") else Path(folder) / f"{fmu}.fmu"
