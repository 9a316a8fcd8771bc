"""Our FMUs in a host that knows none of their quirks: plain fmpy, several FMUs one after
the other in one process, each extracted, freed and its folder deleted by `simulate_fmu`;
a host Python that lacks a package."""
from __future__ import annotations

import html
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy import extract, read_model_description

from fmus.catalog import CATALOG
from fmus.host_requirements import parse_requirements

HOST = Path(__file__).resolve().parent / "fmpy_host.py"
MODELS = [s.model_name for s in CATALOG]


def host(*args: str, timeout: float = 600) -> dict:
    """Run tests/fmpy_host.py in a fresh Python process; its JSON answer."""
    done = subprocess.run([sys.executable, str(HOST), *args], capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"fmpy host {args} exited with {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def catalog_fmus(fmu_dir, tmp_path_factory) -> Path:
    """The six catalog FMUs alone in a folder."""
    folder = tmp_path_factory.mktemp("catalog_fmus")
    for model in MODELS:
        shutil.copy2(fmu_dir / f"{model}.fmu", folder / f"{model}.fmu")
    return folder


def test_every_ordered_pair_in_one_process_three_rounds_equals_each_fmu_alone(catalog_fmus):
    alone = {model: host("one", str(catalog_fmus / f"{model}.fmu"))["digest"] for model in MODELS}
    runs = host("pairs", str(catalog_fmus), "3")["runs"]
    assert len(runs) == 3 * len(MODELS) ** 2
    wrong = [(round_, a, b, da, db) for round_, a, b, da, db in runs if (da, db) != (alone[a], alone[b])]
    assert not wrong, f"{len(wrong)} of {len(runs)} pair runs differ from the FMU alone, e.g. {wrong[:3]}"


def test_bundles_are_independent_and_hold_only_what_their_script_imports(catalog_fmus):
    packages, names_seen = {}, set()
    for model in MODELS:
        with zipfile.ZipFile(catalog_fmus / f"{model}.fmu") as archive:
            names = archive.namelist()
        tops = {n.split("/")[1] for n in names if n.startswith("resources/") and n.count("/") >= 2}
        tops -= {"pythonfmu"}
        assert len(tops) == 1, (model, tops)
        package = tops.pop()
        assert package.startswith(f"pamcosim_{model.lower()}_")
        names_seen.add(package)
        assert not any(n.startswith("resources/fmus/") for n in names)
        packages[model] = {n.split("/", 2)[2] for n in names if n.startswith(f"resources/{package}/")}
    assert len(names_seen) == len(MODELS)
    # the link plant carries neither arm nor kernel, the controllers no plant, PdFf no signal source
    assert not any("arm" in f or "kernel" in f for f in packages["PamLinkModel"])
    assert "pam_plant/spring_gear_arm.py" not in packages["PamAntagonisticArm"]
    assert "pam_plant/antagonistic_arm.py" not in packages["PamSpringGearArm"]
    assert not any(f.startswith("signal_source/") for f in packages["PdFfPwmController"])
    assert not any(f.startswith("pam_plant/") for f in packages["StrPpController"] | packages["PdFfPwmController"])


def test_requirements_are_declared_inside_every_fmu(catalog_fmus):
    for model in MODELS:
        with zipfile.ZipFile(catalog_fmus / f"{model}.fmu") as archive:
            python, requirements = parse_requirements(archive.read("resources/requirements.txt").decode())
            page = archive.read("documentation/index.html").decode()
        assert python and html.escape(python) in page, model
        modules = {module for _, module in requirements}
        assert "numpy" in modules, model
        for requirement, module in requirements:
            assert html.escape(requirement) in page, (model, requirement)
    with zipfile.ZipFile(catalog_fmus / "StrPpController.fmu") as archive:
        _, requirements = parse_requirements(archive.read("resources/requirements.txt").decode())
    assert {m for _, m in requirements} == {"numpy"}  # no numba, no scipy: it imports neither


def test_a_missing_package_fails_instantiate_with_a_message_naming_it(catalog_fmus, tmp_path):
    """A host Python without python-control (PamLinkModel needs it): fmi2Instantiate fails,
    and the log says which package and the pip command."""
    import sysconfig

    site = Path(sysconfig.get_paths()["purelib"])
    without = tmp_path / "site-without-control"
    without.mkdir()
    for entry in site.iterdir():  # the same environment, python-control left out
        if not (entry.name == "control" or entry.name.startswith("control-")):
            (without / entry.name).symlink_to(entry)
    script = (
        "import sys\n"
        "from fmpy import extract, read_model_description\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        f"path = {str(catalog_fmus / 'PamLinkModel.fmu')!r}\n"
        "md = read_model_description(path)\n"
        "messages = []\n"
        "def logger(env, name, status, category, message):\n"
        "    messages.append(message.decode())\n"
        "slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier='PamLinkModel',\n"
        "                  instanceName='x')\n"
        "try:\n"
        "    slave.instantiate(loggingOn=True, callbacks=None)\n"
        "    print('INSTANTIATED')\n"
        "except Exception as error:\n"
        "    print('REFUSED', error)\n"
    )
    env = {"PYTHONPATH": str(without), "PATH": "/usr/bin:/bin"}
    done = subprocess.run([sys.executable, "-S", "-c", script], capture_output=True, text=True, timeout=300, env=env)
    output = done.stdout + done.stderr
    assert "REFUSED" in output, output
    assert "control" in output and "pip install" in output, output
