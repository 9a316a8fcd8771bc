"""Build pythonfmu FMUs from the catalog in `fmus.catalog` (used by `pamcosim build`)."""
from __future__ import annotations

import ast
import hashlib
import html
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Iterable, Optional, Sequence

from fmus.catalog import CATALOG, FMUS_DIR, FmuSource
from fmus.fmu_binary import BACKEND_SUFFIX
from fmus.host_requirements import REQUIREMENTS_FILE, parse_requirements

#: pythonfmu options: no external tool (PyFMI and others reject it), FMU state with
#: serialisation, fixed and variable communication steps
BUILD_OPTIONS = dict(needsExecutionTool=False, canGetAndSetFMUstate=True, canSerializeFMUstate=True)


#: the source package every wrapper and core imports from; renamed in each FMU (see `bundle`)
SOURCE_PACKAGE = "fmus"
#: third-party modules an FMU may import, and the distribution that provides each
HOST_MODULES = {"numpy": "numpy", "scipy": "scipy", "numba": "numba", "control": "control"}
_STANDARD = frozenset(sys.stdlib_module_names) | {"pythonfmu"}  # pythonfmu travels in the FMU


@dataclass(frozen=True)
class Bundle:
    """What one FMU carries of the `fmus` package, under a name of its own.

    All pythonfmu FMUs of a process share one interpreter and one `sys.modules`. With one
    package name for all, the first FMU loaded provides `fmus` to every later one, from
    its own extraction folder, which a host such as `fmpy.simulate_fmu` deletes when that
    FMU is freed: the next FMU then fails to import. Each FMU therefore bundles its code
    as the package `package` (model name plus a digest of the code, fixed at build time)
    and its script as `script_name`: two FMUs, or two builds of one FMU, never share a
    module, and a module once imported needs no file again.

    Attributes
    ----------
    package : str
        Package name inside the FMU, e.g. ``pamcosim_pamlinkmodel_3f09c1d2aa``.
    script_name : str
        File name of the wrapper script inside the FMU (its module name is the stem).
    files : tuple of Path
        Every file of `fmus` the script needs (its imports, followed transitively),
        relative to the `fmus` folder.
    host_modules : tuple of str
        Third-party modules the bundled code imports (the host must provide them).
    """

    package: str
    script_name: str
    files: tuple
    host_modules: tuple


def _module_file(module: str) -> Optional[Path]:
    """The source file of `fmus` module `module` (relative to FMUS_DIR), or None if none."""
    parts = module.split(".")[1:]
    folder = FMUS_DIR.joinpath(*parts)
    if (folder / "__init__.py").is_file():
        return folder.relative_to(FMUS_DIR) / "__init__.py"
    if folder.with_suffix(".py").is_file():
        return folder.with_suffix(".py").relative_to(FMUS_DIR)
    return None


def _imports(path: Path) -> set[str]:
    """Absolute module names `path` imports (``load_kernel("fmus.x")`` counts as an import)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise ValueError(f"{path}: relative imports are not bundled; import from {SOURCE_PACKAGE}")
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "load_kernel" and node.args
              and isinstance(node.args[0], ast.Constant)):
            found.add(node.args[0].value)
    return found


def bundle(source: FmuSource) -> Bundle:
    """The files and names of `source`'s FMU (see `Bundle`)."""
    files = {Path("__init__.py")}
    host = set()
    todo = [source.script_path]
    seen = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for module in _imports(path):
            top = module.split(".")[0]
            if top != SOURCE_PACKAGE:
                if top not in _STANDARD and top != "__future__":
                    if top not in HOST_MODULES:
                        raise ValueError(f"{path}: imports {top!r}, which is not in HOST_MODULES")
                    host.add(top)
                continue
            relative = _module_file(module)
            if relative is None:
                continue  # `from fmus.x import name` where name is not a module
            parents = relative.parents
            for parent in list(parents)[:-1]:  # every package __init__ on the way
                files.add(parent / "__init__.py")
            files.add(relative)
            todo.append(FMUS_DIR / relative)
    digest = hashlib.sha256(source.model_name.encode())
    for relative in sorted(files):
        digest.update(str(relative).encode() + b"\0" + (FMUS_DIR / relative).read_bytes())
    digest.update(source.script_path.read_bytes())
    tag = digest.hexdigest()[:10]
    return Bundle(package=f"pamcosim_{source.model_name.lower()}_{tag}",
                  script_name=f"{source.script_path.stem}_{tag}.py",
                  files=tuple(sorted(files)), host_modules=tuple(sorted(host)))


_IMPORT_LINE = re.compile(rf"^(\s*)(from|import)(\s+){SOURCE_PACKAGE}\b", re.MULTILINE)
_DOTTED = re.compile(rf"(?<![\w./]){SOURCE_PACKAGE}\.(?=\w)")


def rename_package(text: str, package: str) -> str:
    """`text` with every import of `fmus` and every dotted ``fmus.x`` name renamed to `package`."""
    text = _IMPORT_LINE.sub(lambda m: f"{m.group(1)}{m.group(2)}{m.group(3)}{package}", text)
    return _DOTTED.sub(f"{package}.", text)


def _check_renamed(path: Path) -> None:
    for module in _imports(path):
        if module.split(".")[0] == SOURCE_PACKAGE:
            raise ValueError(f"{path}: import of {module!r} survived the renaming")


def requirements_text(source: FmuSource, modules: Sequence[str]) -> str:
    """``resources/requirements.txt`` of an FMU whose code imports `modules` (see
    `fmus.host_requirements`): the version ranges pam-cosim itself requires."""
    specifiers = {}
    for line in metadata.requires("pam-cosim") or ():
        if ";" in line:
            continue  # optional extras
        name = re.match(r"[A-Za-z0-9_.-]+", line).group(0)
        specifiers[name.lower()] = line.strip()
    python = metadata.metadata("pam-cosim")["Requires-Python"].replace(" ", "")
    lines = [f"# Python packages the FMU {source.model_name} imports from its host's Python environment",
             "# (install with: python -m pip install -r requirements.txt)", f"# python {python}"]
    lines += [f"{specifiers.get(HOST_MODULES[m], HOST_MODULES[m])}  # import {m}" for m in modules]
    return "\n".join(lines) + "\n"


def stage(source: FmuSource, folder: Path) -> tuple[Path, Path, Bundle]:
    """Write `source`'s script and its bundled package, renamed, into `folder`.

    Returns (script path, package folder, bundle). The script starts with the host check
    of `fmus.host_requirements` (before any third-party import).
    """
    plan = bundle(source)
    package = folder / plan.package
    for relative in plan.files:
        target = package / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(rename_package((FMUS_DIR / relative).read_text(), plan.package))
        _check_renamed(target)
    checker = Path("host_requirements.py")
    (package / checker).write_text((FMUS_DIR / checker).read_text())
    script_text = source.script_path.read_text()
    if "from __future__" in script_text:
        raise ValueError(f"{source.script_path}: a wrapper script may not use __future__ imports")
    header = (f"from {plan.package}.host_requirements import check_host as _check_host\n"
              f"_check_host({source.model_name!r})  # fails fmi2Instantiate naming a missing package\n")
    script = folder / plan.script_name
    script.write_text(header + rename_package(script_text, plan.package))
    _check_renamed(script)
    return script, package, plan


def _forget_build_imports(script: Path, plan: Bundle) -> None:
    """Undo what pythonfmu's builder leaves in this process: the staging folder on `sys.path`
    and the staged modules in `sys.modules` (so an FMU loaded later in this process imports
    its code from its own resources folder, as in any other host)."""
    if str(script.parent) in sys.path:
        sys.path.remove(str(script.parent))
    for name in list(sys.modules):
        if name == script.stem or name == plan.package or name.startswith(plan.package + "."):
            del sys.modules[name]


def build_fmu(source: FmuSource, dest_dir: Path) -> Path:
    """Build one FMU into `dest_dir` (with ``documentation/index.html`` and
    ``resources/requirements.txt``) and return its path."""
    from pythonfmu.builder import FmuBuilder

    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pamcosim_build_") as tmp:
        script, package, plan = stage(source, Path(tmp))
        requirements = Path(tmp) / "requirements" / REQUIREMENTS_FILE
        requirements.parent.mkdir()
        requirements.write_text(requirements_text(source, plan.host_modules))
        try:
            path = Path(FmuBuilder.build_FMU(script, dest=dest_dir / f"{source.model_name}.fmu",
                                             project_files=[package, requirements], **BUILD_OPTIONS))
        finally:
            _forget_build_imports(script, plan)
    install_binary(path)
    add_documentation(path, source.script_path.parent / "documentation" / f"{source.model_name}.html")
    return path


#: the C source of every FMU's Linux binary, in front of pythonfmu's (see `install_binary`)
BINARY_SOURCE = FMUS_DIR / "binary" / "pamcosim_fmi2.c"


def compile_binary(output: Path) -> Path:
    """Compile `BINARY_SOURCE` into the shared library `output` with the C compiler named
    by ``$CC`` (default ``cc``), against the FMI 2.0 headers that ship with fmpy."""
    import fmpy

    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise RuntimeError(f"building the FMUs needs a C compiler for their Linux binary: {compiler!r} is not "
                           "on PATH (install gcc, e.g. `apt-get install gcc libc6-dev`, or set CC)")
    headers = Path(fmpy.__file__).parent / "c-code"
    command = [compiler, "-std=c11", "-D_GNU_SOURCE", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
               "-Wall", "-Werror", f"-I{headers}", "-o", str(output), str(BINARY_SOURCE), "-ldl", "-pthread"]
    run = subprocess.run(command, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"compiling {BINARY_SOURCE.name} failed ({' '.join(command)}):\n{run.stderr}")
    return output


def install_binary(fmu_path: Path) -> None:
    """Put our binary in front of pythonfmu's in the FMU's ``binaries/linux64``: pythonfmu's
    ``<model identifier>.so`` becomes ``<model identifier>.pythonfmu.so`` and
    ``<model identifier>.so`` is ours, which forwards every call to it (see
    ``fmus/binary/pamcosim_fmi2.c``). Other platforms keep pythonfmu's binary alone."""
    from fmpy import read_model_description

    model_identifier = read_model_description(str(fmu_path)).coSimulation.modelIdentifier
    binary = f"binaries/linux64/{model_identifier}.so"
    backend = f"binaries/linux64/{model_identifier}{BACKEND_SUFFIX}"
    with tempfile.TemporaryDirectory(prefix="pamcosim_binary_") as tmp:
        ours = compile_binary(Path(tmp) / f"{model_identifier}.so")
        rewritten = Path(tmp) / fmu_path.name
        with zipfile.ZipFile(fmu_path) as old, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as new:
            names = old.namelist()
            if binary not in names:
                raise RuntimeError(f"{fmu_path}: pythonfmu wrote no {binary}")
            for info in old.infolist():
                data = old.read(info)
                if info.filename == binary:
                    new.writestr(backend, data)
                    new.write(ours, binary)
                else:
                    new.writestr(info, data)
        shutil.move(str(rewritten), str(fmu_path))


def _range_text(variable) -> str:
    low, high = getattr(variable, "min", None), getattr(variable, "max", None)
    if low is None and high is None:
        return ""
    return f"{'' if low is None else low} .. {'' if high is None else high}"


def documentation_html(fmu_path: Path, narrative: str) -> str:
    """``documentation/index.html``: the narrative (what it models, equations, sources) and a
    table of every variable with causality, variability, type, unit, start and meaning."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    with zipfile.ZipFile(fmu_path) as archive:
        python, requirements = parse_requirements(archive.read(f"resources/{REQUIREMENTS_FILE}").decode())
    e = html.escape
    needs = "".join(f"<li><code>{e(requirement)}</code> (imported as <code>{e(module)}</code>)</li>"
                    for requirement, module in requirements)
    rows = []
    for v in md.modelVariables:
        unit = v.unit or ""
        if v.displayUnit and v.displayUnit != unit:
            unit += f" (display {v.displayUnit})"
        rows.append(f"<tr><td><code>{e(v.name)}</code></td><td>{e(v.causality or '')}</td>"
                    f"<td>{e(v.variability or '')}</td><td>{e(v.type)}</td><td>{e(unit)}</td>"
                    f"<td>{e('' if v.start is None else str(v.start))}</td>"
                    f"<td>{e(_range_text(v))}</td><td>{e(v.description or '')}</td></tr>")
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
<p>FMI 2.0 co-simulation, built by pam-cosim with pythonfmu {e(md.generationTool or '')}. Every Real is in its
declared unit: SI, except the seed-000 ARX coefficients in deg/V and V/deg, whose unit definitions give
the factor to SI; display units are declared in the model description, physical ranges as min/max.</p>
<h2>What the host must provide</h2>
<p>The FMU runs inside the host's Python interpreter (Python {e(python or '')}) and imports these
packages from the host's environment (also in <code>resources/{REQUIREMENTS_FILE}</code>; install with
<code>python -m pip install -r requirements.txt</code>):</p>
<ul>{needs}</ul>
<p>A missing package fails <code>fmi2Instantiate</code> with a log message naming it. A host that is not
Python must load libpython first (for example <code>LD_PRELOAD</code> of <code>libpython3.X.so</code>) and
point <code>PYTHONPATH</code> at that environment's site-packages.</p>
<h2>Errors</h2>
<p>No call returns fmi2Fatal. A caller's error (an unknown value reference, a type mismatch, a fixed
parameter or an output set after initialisation, a call out of order, a zero, negative or non-finite
step) returns fmi2Error with a log message naming the reference, changes nothing, and leaves the instance
in FMI's error state: every later doStep returns fmi2Error until the host resets the instance or
restores a saved FMU state. Invalid parameters make exitInitializationMode return fmi2Error with a
message naming the parameter. A non-finite input refuses the step with fmi2Discard without changing the
state. The Linux binary <code>binaries/linux64/{e(md.coSimulation.modelIdentifier)}.so</code> is pam-cosim's
C layer in front of pythonfmu's binary (<code>{e(md.coSimulation.modelIdentifier)}{e(BACKEND_SUFFIX)}</code>); it
returns fmi2Error, which pythonfmu 0.7 cannot, serves the variables' values from a store without calling
Python, and calls the Python step directly; where the step has a compiled form (the plants without a noisy
sensor model, the PD+FF controller without friction model or trajectory inputs) it takes every ordinary
step without Python, and leaves a step with anything to log or refuse to the Python step. The Windows binary is pythonfmu's alone: there a caller's error is logged the same way but the
call returns fmi2OK, and the error state refuses every doStep with fmi2Discard.</p>
{default}
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th>
<th>range</th><th>meaning</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


#: the project's model reference; every FMU carries a copy as ``documentation/models.md``
MODEL_REFERENCE = FMUS_DIR.parent / "docs" / "models.md"


def add_documentation(fmu_path: Path, narrative_file: Path) -> None:
    """Append ``documentation/index.html`` and the model reference it cites
    (``documentation/models.md``, when the source tree has it) to a built FMU."""
    narrative = narrative_file.read_text() if narrative_file.is_file() else ""
    reference = MODEL_REFERENCE.read_text() if MODEL_REFERENCE.is_file() else None
    if reference is not None:
        narrative += ("<p>Section numbers such as \u201cmodels.md B.3\u201d refer to the model reference that travels "
                      "with this FMU: <a href=\"models.md\">documentation/models.md</a> (equations, parameters with "
                      "their sources, findings).</p>")
    page = documentation_html(fmu_path, narrative)
    with zipfile.ZipFile(fmu_path, "a", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("documentation/index.html", page)
        if reference is not None:
            archive.writestr("documentation/models.md", reference)


def check_unique_scripts(sources: Sequence[FmuSource]) -> None:
    stems = [Path(s.script).stem for s in sources]
    duplicates = sorted({s for s in stems if stems.count(s) > 1})
    if duplicates:
        raise ValueError(f"wrapper script names must be unique across FMUs: {', '.join(duplicates)}")


#: where `build_all` keeps the content stamp of each FMU it built (beside the FMUs)
STAMP_DIR = ".stamps"


def content_stamp(source: FmuSource) -> str:
    """SHA-256 of everything an FMU is built from: the bundled `fmus` files and the wrapper
    script, its documentation, the model reference, this builder and the pythonfmu version."""
    from importlib.metadata import version

    plan = bundle(source)
    digest = hashlib.sha256(f"{source.model_name}\0{version('pythonfmu')}\0{plan.package}".encode())
    narrative = source.script_path.parent / "documentation" / f"{source.model_name}.html"
    for path in (source.script_path, narrative, MODEL_REFERENCE, Path(__file__), BINARY_SOURCE):
        digest.update(str(path.name).encode() + b"\0" + (path.read_bytes() if path.is_file() else b""))
    for relative in plan.files:
        digest.update(str(relative).encode() + b"\0" + (FMUS_DIR / relative).read_bytes())
    return digest.hexdigest()


def build_all(dest_dir: Path, names: Optional[Iterable[str]] = None,
              catalog: Sequence[FmuSource] = CATALOG, force: bool = True,
              skipped: Optional[list] = None) -> list[Path]:
    """Build every FMU of `catalog` (or those in `names`) into `dest_dir`. With `force`
    False, an FMU whose content stamp (`content_stamp`) matches the one recorded when it was
    built is left as it is (its path is appended to `skipped`, if given)."""
    check_unique_scripts(catalog)
    wanted = set(names) if names else None
    if wanted:
        unknown = wanted - {s.model_name for s in catalog}
        if unknown:
            raise KeyError(f"unknown FMU(s): {', '.join(sorted(unknown))}")
    paths = []
    for source in catalog:
        if wanted is not None and source.model_name not in wanted:
            continue
        fmu = Path(dest_dir) / f"{source.model_name}.fmu"
        stamp_file = Path(dest_dir) / STAMP_DIR / f"{source.model_name}.sha256"
        stamp = content_stamp(source)
        if not force and fmu.is_file() and stamp_file.is_file() and stamp_file.read_text().strip() == stamp:
            if skipped is not None:
                skipped.append(fmu)
            paths.append(fmu)
            continue
        stamp_file.unlink(missing_ok=True)
        paths.append(build_fmu(source, Path(dest_dir)))
        stamp_file.parent.mkdir(parents=True, exist_ok=True)
        stamp_file.write_text(stamp + "\n")
    return paths
