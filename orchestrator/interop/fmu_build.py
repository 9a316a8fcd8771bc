"""Build pythonfmu FMUs from the catalog in `fmus.catalog` (used by `pamcosim build`)."""
from __future__ import annotations

import html
import shutil
import tempfile
import zipfile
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
    """Build one FMU into `dest_dir` (with ``documentation/index.html``) and return its path."""
    from pythonfmu.builder import FmuBuilder

    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pamcosim_build_") as tmp:
        package = stage_package(source, Path(tmp))
        path = Path(FmuBuilder.build_FMU(
            source.script_path, dest=dest_dir / f"{source.model_name}.fmu", project_files=[package],
            **BUILD_OPTIONS))
    add_documentation(path, source.script_path.parent / "documentation" / f"{source.model_name}.html")
    return path


def documentation_html(fmu_path: Path, narrative: str) -> str:
    """``documentation/index.html``: the narrative (what it models, equations, sources) and a
    table of every variable with causality, variability, type, unit, start and meaning."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    e = html.escape
    rows = []
    for v in md.modelVariables:
        unit = v.unit or ""
        if v.displayUnit and v.displayUnit != unit:
            unit += f" (display {v.displayUnit})"
        rows.append(f"<tr><td><code>{e(v.name)}</code></td><td>{e(v.causality or '')}</td>"
                    f"<td>{e(v.variability or '')}</td><td>{e(v.type)}</td><td>{e(unit)}</td>"
                    f"<td>{e('' if v.start is None else str(v.start))}</td><td>{e(v.description or '')}</td></tr>")
    experiment = md.defaultExperiment
    default = (f"<p>Default experiment: start {experiment.startTime} s, stop {experiment.stopTime} s, "
               f"step {experiment.stepSize} s.</p>") if experiment else ""
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(md.modelName)}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;vertical-align:top}}code{{white-space:nowrap}}</style></head>
<body><h1>{e(md.modelName)}</h1>
<p>{e(md.description or '')}</p>
{narrative}
<h2>Interface</h2>
<p>FMI 2.0 co-simulation, built by pam-cosim with pythonfmu {e(md.generationTool or '')}. Every Real is SI
on the wire; display units are declared in the model description. The FMU needs a Python 3.11
environment with numpy, scipy, numba and python-control (see the project README for non-Python hosts).
Invalid parameters are logged as errors at initialisation and every step is then refused with
fmi2Discard; a non-finite input refuses the step without changing the state.</p>
{default}
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th>
<th>meaning</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


def add_documentation(fmu_path: Path, narrative_file: Path) -> None:
    """Append ``documentation/index.html`` to a built FMU."""
    narrative = narrative_file.read_text() if narrative_file.is_file() else ""
    page = documentation_html(fmu_path, narrative)
    with zipfile.ZipFile(fmu_path, "a", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("documentation/index.html", page)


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
