"""Default locations: where FMUs are built and found."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path


def fmu_dir() -> Path:
    """FMU folder: ``$PAMCOSIM_FMU_DIR`` or ``build/fmus`` under the current directory."""
    return Path(os.environ.get("PAMCOSIM_FMU_DIR", Path.cwd() / "build" / "fmus"))


def component_fmu_path(fmu: str, folder: Path) -> Path:
    """The FMU file of a component: its ``fmu`` entry if that is a ``.fmu`` path, else
    ``folder/<fmu>.fmu`` (a model name from the catalog)."""
    return Path(fmu) if fmu.endswith(".fmu") else Path(folder) / f"{fmu}.fmu"


def write_atomically(path: Path, content: bytes) -> None:
    """Write `content` to `path` so that a reader sees the old file or the whole new one,
    never a part (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(content)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
