"""Build pythonfmu FMUs from the catalog in `fmus.catalog` (used by `pamcosim build`)."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Iterable, Optional, Sequence

from fmus.catalog import CATALOG, FMUS_DIR, FmuSource

#: pythonfmu options: no external tool (PyFMI and others reject it), FMU state with
#: serialisation, fixed and variable communication steps
BUILD_OPTIONS = dict(needsExecutionTool=False, canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def _ignore(directory, names):
    return [n for n in names if n == "__pycache__" or n.endswith("_fmu.py") or n.endswith(".pyc")]


def stage_package(source: FmuSource, stage: Path) -> Path:
    """Copy `fmus` into `stage/fmus` and return that path.

    Every FMU gets `common` and the packages of *every* catalog entry, not only its own:
    all pythonfmu FMUs in one process share `sys.modules`, so the first pam-cosim FMU a
    process loads provides the `fmus` package to all the others. With only its own
    packages, the next FMU fails to instantiate (``No module named fmus.pam_plant...``).
    """
    package = stage / "fmus"
    package.mkdir(parents=True)
    for name in ("__init__.py", "fmu_base.py"):
        shutil.copy2(FMUS_DIR / name, package / name)
    subpackages = ["common"]
    for entry in tuple(CATALOG) + (source,):
        subpackages.extend(p for p in entry.packages if p not in subpackages)
    for sub in subpackages:
        shutil.copytree(FMUS_DIR / sub, package / sub, ignore=_ignore)
    return package


def build_fmu(source: FmuSource, dest_dir: Path) -> Path:
    """Build one FMU into `dest_dir` and return its path."""
    from pythonfmu.builder import FmuBuilder

    dest_dir.mkdir(parents=True, exist_ok=True)
    doc = source.script_path.parent / "documentation" / source.model_name
    with tempfile.TemporaryDirectory(prefix="pamcosim_build_") as tmp:
        package = stage_package(source, Path(tmp))
        path = FmuBuilder.build_FMU(
            source.script_path, dest=dest_dir / f"{source.model_name}.fmu", project_files=[package],
            documentation_folder=doc if doc.is_dir() else None, **BUILD_OPTIONS)
    return Path(path)


def check_unique_scripts(sources: Sequence[FmuSource]) -> None:
    stems = [Path(s.script).stem for s in sources]
    duplicates = sorted({s for s in stems if stems.count(s) > 1})
    if duplicates:
        raise ValueError(f"wrapper script names must be unique across FMUs: {', '.join(duplicates)}")


def build_all(dest_dir: Path, names: Optional[Iterable[str]] = None,
              catalog: Sequence[FmuSource] = CATALOG) -> list[Path]:
    """Build every FMU of `catalog` (or those in `names`) into `dest_dir`."""
    check_unique_scripts(catalog)
    wanted = set(names) if names else None
    if wanted:
        unknown = wanted - {s.model_name for s in catalog}
        if unknown:
            raise KeyError(f"unknown FMU(s): {', '.join(sorted(unknown))}")
    return [build_fmu(s, dest_dir) for s in catalog if wanted is None or s.model_name in wanted]
