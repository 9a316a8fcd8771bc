"""The flagship scenario against the rig emulator on a real pseudo-terminal, in real time:
`pamcosim run pdff-spring-gear --plant-port PORT --stop-time 5` tracks like the simulation."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib

import pytest

from orchestrator.cosim.system import scenario_path


def plant_settings():
    """The scenario's plant parameters, given to the emulator (a rig has its own)."""
    data = tomllib.loads(scenario_path("pdff-spring-gear").read_text())
    return [f"{k}={v!r}" for k, v in data["components"]["plant"]["parameters"].items()]


@pytest.fixture
def emulator(rig_rt_priority_args):
    """A spring-gear rig set up at the scenario's start (pre-positioned: held there until the
    first COMMAND, as its operator would charge and place it), on a pseudo-terminal."""
    args = [sys.executable, "-m", "orchestrator.cli", "rig-emulator", "--plant", "spring-gear", "--port", "pty",
            "--watchdog-periods", "20", "--pre-positioned", *rig_rt_priority_args]
    for setting in plant_settings():
        args += ["--set", setting]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    port = proc.stdout.readline().strip()
    assert port.startswith("/dev/"), proc.stderr.read()
    yield port
    proc.terminate()
    proc.wait(timeout=10)


def run_cli(*argv, env):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *argv], env=env, capture_output=True,
                          text=True, timeout=120)


def test_flagship_against_the_rig_emulator_tracks_like_the_simulation(fmu_dir, tmp_path, emulator,
                                                                      rt_priority_args):
    env = dict(os.environ, PAMCOSIM_FMU_DIR=str(fmu_dir))
    simulated = run_cli("run", "pdff-spring-gear", "--stop-time", "5", "--out", str(tmp_path / "sim"),
                        "--no-plots", env=env)
    assert simulated.returncode == 0, simulated.stdout + simulated.stderr
    hil = run_cli("run", "pdff-spring-gear", "--plant-port", emulator, "--stop-time", "5",
                  "--out", str(tmp_path / "hil"), "--no-plots", *rt_priority_args, env=env)
    assert hil.returncode == 0, hil.stdout + hil.stderr
    sim = json.loads((tmp_path / "sim" / "summary.json").read_text())
    real = json.loads((tmp_path / "hil" / "summary.json").read_text())
    assert real["status"] == "completed" and real["replaced_by_hil"] == ["plant"]
    assert real["end_time_s"] == pytest.approx(5.0)
    assert real["real_time"]["periods"] == 1000  # paced: one pacer period per macro step
    assert real["hil"]["plant"]["steps"] == 1000  # 5 s at 5 ms, every exchange counted
    for joint in ("joint1", "joint2"):
        difference = abs(real["tracking"][joint]["rmse_deg"] - sim["tracking"][joint]["rmse_deg"])
        assert difference <= 0.3, (joint, real["tracking"][joint], sim["tracking"][joint])


def test_identification_experiment_runs_on_the_rig(fmu_dir, tmp_path, rt_priority_args, rig_rt_priority_args):
    """`pamcosim identify --plant-port`: the PRBS experiment through the HIL adapter."""
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "rig-emulator", "--plant", "link",
                             "--watchdog-periods", "20", *rig_rt_priority_args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        env = dict(os.environ, PAMCOSIM_FMU_DIR=str(fmu_dir))
        done = run_cli("identify", "--plant", "link", "--joint", "1", "--duration", "4", "--methods", "ls_arx",
                       "oe_arx", "--plant-port", port, "--out", str(tmp_path), *rt_priority_args, env=env)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads((tmp_path / "identification.json").read_text())
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["replaced_by_hil"] == ["plant"] and summary["hil"]["plant"]["steps"] == 400
    # the rig's link model is the Fig. 9 TF: the fitted OE model must explain most of it
    assert report["models"]["oe_arx"]["val_sim_fit_pct"] > 50.0
