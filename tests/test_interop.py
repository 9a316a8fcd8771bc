"""Interoperability: SSP export/import, OSP libcosim, a C host, FMU documentation, archive safety."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

import fmpy
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.slave import SlaveError
from orchestrator.cosim.master import common_step
from orchestrator.cosim.runner import run_system
from orchestrator.cosim.system import load_scenario, scenario_names
from orchestrator.fmi.archive import UnsafeArchiveError, check_archive
from orchestrator.interop.ssp import export_ssp, read_ssp, remove_extraction, validate_ssp

HERE = Path(__file__).resolve().parent


def closed_loop_scenarios():
    """Every scenario with a controller in it (feedback through FMUs)."""
    names = []
    for name in scenario_names():
        system = load_scenario(name)
        fmus = {c.fmu for c in system.components.values()}
        if any("Controller" in f for f in fmus):
            names.append(name)
    return names


@pytest.mark.parametrize("name", ["link-prbs"] + closed_loop_scenarios())
def test_ssp_export_is_valid_and_runs_back_identically(fmu_dir, tmp_path, name):
    system = load_scenario(name)
    ssp = export_ssp(system, tmp_path / f"{name}.ssp", fmu_dir)
    assert validate_ssp(ssp) == []
    direct = run_system(system, tmp_path / "toml", fmu_dir, stop_time=2.0, plot=False)
    loaded = read_ssp(ssp)
    try:
        back = run_system(loaded, tmp_path / "ssp", fmu_dir, stop_time=2.0, plot=False)
    finally:
        remove_extraction(loaded)
    assert direct.completed and back.completed
    assert (tmp_path / "toml" / "results.csv").read_bytes() == (tmp_path / "ssp" / "results.csv").read_bytes()


# Known deviations from libcosim, each with its cause (strict: the mark must go once fixed)
@pytest.mark.parametrize("name", closed_loop_scenarios())
def test_libcosim_matches_our_jacobi_master(fmu_dir, name):
    pytest.importorskip("libcosimpy")
    from orchestrator.interop.crosscheck import crosscheck

    system = load_scenario(name)
    report = crosscheck(system, fmu_dir, stop_time=5.0)
    # bound of the issue: 1e-9 relative in the matching (Jacobi) mode; measured: 0
    assert report["max_relative_deviation"] <= 1e-9, report
    assert report["steps"] == round(5.0 / common_step([c.step for c in system.components.values()]))


def test_archive_with_parent_member_is_refused_before_extraction(fmu_dir, tmp_path):
    evil = tmp_path / "Evil.fmu"
    with zipfile.ZipFile(fmu_dir / "PamLinkModel.fmu") as good, zipfile.ZipFile(evil, "w") as bad:
        for item in good.infolist():
            bad.writestr(item, good.read(item))
        bad.writestr("../escaped.txt", "x")
    with pytest.raises(UnsafeArchiveError, match=r"unsafe archive member '\.\./escaped\.txt'"):
        check_archive(evil)
    with pytest.raises(SlaveError, match=r"Evil\.fmu is not a usable FMU: .*unsafe archive member"):
        FmuSlave("evil", evil, 0.01)
    assert not (tmp_path.parent / "escaped.txt").exists()
    absolute = tmp_path / "Abs.ssp"
    with zipfile.ZipFile(absolute, "w") as bad:
        bad.writestr("/etc/evil", "x")
    assert "unsafe archive member" in validate_ssp(absolute)[0]


def test_every_fmu_documents_itself(fmu_dir):
    for path in sorted(fmu_dir.glob("*.fmu")):
        if path.stem.endswith("Test"):
            continue
        with zipfile.ZipFile(path) as archive:
            assert "documentation/index.html" in archive.namelist(), path.name
            html = archive.read("documentation/index.html").decode()
        md = read_model_description(str(path))
        assert md.defaultExperiment is not None, path.name
        for variable in md.modelVariables:
            assert variable.description, (path.name, variable.name)
            assert variable.name in html, (path.name, variable.name)


def libpython() -> Path:
    return Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
@pytest.mark.skipif(not sysconfig.get_config_var("Py_ENABLE_SHARED"), reason="needs a shared libpython")
def test_c_host_loads_and_steps_the_link_model_like_fmpy(fmu_dir, tmp_path):
    host = tmp_path / "fmu_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["cc", "-O1", "-o", str(host), str(HERE / "c_host" / "fmu_host.c"), f"-I{headers}", "-ldl"],
                   check=True)
    fmu = fmu_dir / "PamLinkModel.fmu"
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = Path(extract(str(fmu)))
    binary = unzipped / "binaries" / "linux64" / "PamLinkModel.so"
    # the recipe documented in README "Using the FMUs in other tools"
    site_packages = sysconfig.get_paths()["purelib"]
    env = dict(os.environ, LD_PRELOAD=str(libpython()), PYTHONPATH=site_packages,
               PYTHONHOME=sys.base_prefix)
    args = [str(host), str(binary), (unzipped / "resources").as_uri(), md.guid, str(vr["valve_voltage"]), "5.3",
            str(vr["joint_angle"]), "0.01", "200"]
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    from_c = np.array([float(x) for x in done.stdout.split()])
    slave = FmuSlave("plant", fmu, 0.01)
    slave.setup(0.0, {})
    try:
        expected = []
        for k in range(200):
            slave.set_inputs([5.3])
            slave.do_step(k * 0.01, 0.01)
            expected.append(slave.get_outputs()[0])
    finally:
        slave.terminate()
    assert np.array_equal(from_c, np.array(expected))
    assert from_c[-1] > 0.05  # 0.3 V for 2 s moves link 1 by several degrees
    without_preload = subprocess.run(args, env={k: v for k, v in env.items() if k != "LD_PRELOAD"},
                                     capture_output=True, text=True, timeout=60)
    assert without_preload.returncode != 0  # the documented trap: libpython must be preloaded

