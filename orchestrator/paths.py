"""Default locations: where FMUs are built and found."""
from __future__ import annotations

import os
from pathlib import Path


def fmu_dir() -> Path:
    """FMU folder: ``$PAMCOSIM_FMU_DIR`` or ``build/fmus`` under the current directory."""
    return Path(os.environ.get("PAMCOSIM_FMU_DIR", Path.cwd() / "build" / "fmus"))
