"""`pamcosim`: each bad input gives a one-line message naming the bad thing, and exit code 2."""
from __future__ import annotations

import json

import pytest


def test_scenarios_lists_one_line_each(run_cli):
    code, out, _ = run_cli("scenarios")
    assert code == 0
    lines = out.strip().splitlines()
    assert any(line.startswith("link-prbs ") for line in lines)
    assert all(len(line.split(None, 1)) == 2 for line in lines)  # name + description


def test_run_default_scenario_writes_results_summary_and_plot(env_fmus, tmp_path, run_cli):
    code, out, _ = run_cli("run", "link-prbs", "--out", str(tmp_path), "--stop-time", "2")
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("scenario", "stop_time_s", "wall_time_s", "real_time_factor", "status", "versions"):
        assert key in summary
    assert summary["status"] == "completed" and summary["stop_time_s"] == 2.0
    assert (tmp_path / "results.csv").read_text().count("\n") == 1 + 201  # header + t = 0..2 s
    assert list(tmp_path.glob("*.png"))
    assert "real-time factor" in out


@pytest.mark.parametrize("argv, message", [
    (["run", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
    (["run", "link-prbs", "--set", "plant.no_such_param=1"], "plant: unknown parameter 'no_such_param'"),
    (["run", "link-prbs", "--set", "ctrl.kp=1"], "unknown instance 'ctrl'"),
    (["run", "link-prbs", "--set", "plant.link=abc"], "plant.link: value 'abc' is not a valid Integer"),
    (["run", "link-prbs", "--set", "plant.link"], "expected INSTANCE.PARAM=VALUE"),
    (["run", "link-prbs", "--set", "plant.link=3"], "link must be 1 or 2, got 3"),
    (["run", "link-prbs", "--stop-time", "-1"], "--stop-time must be > 0 s"),
])
def test_bad_run_input_gives_a_clear_error(env_fmus, tmp_path, run_cli, argv, message):
    code, _, err = run_cli(*argv, "--out", str(tmp_path / "r"))
    assert code == 2
    assert err.startswith("pamcosim: error: ") and message in err
    assert err.count("\n") == 1


def test_unknown_signal_name_in_a_scenario_is_named(env_fmus, tmp_path, run_cli):
    scenario = tmp_path / "bad.toml"
    scenario.write_text('stop_time = 1.0\nconnections = [["src", "plant.no_such_input"]]\n'
                        '[components.plant]\nfmu = "PamLinkModel"\nstep = 0.01\n'
                        '[sources.src]\nkind = "constant"\nunit = "V"\nvalue = 5.0\n')
    code, _, err = run_cli("run", str(scenario), "--out", str(tmp_path / "r"))
    assert code == 2 and "no variable 'no_such_input' in PamLinkModel.fmu" in err
    scenario.write_text('stop_time = 1.0\nconnections = [["nowhere.x", "plant.valve_voltage"]]\n'
                        '[components.plant]\nfmu = "PamLinkModel"\nstep = 0.01\n')
    code, _, err = run_cli("run", str(scenario), "--out", str(tmp_path / "r"))
    assert code == 2 and "unknown signal 'nowhere.x'" in err


def test_unknown_source_setting_is_named(env_fmus, tmp_path, run_cli):
    scenario = tmp_path / "bad.toml"
    scenario.write_text('stop_time = 1.0\n[components.plant]\nfmu = "PamLinkModel"\nstep = 0.01\n'
                        '[sources.src]\nkind = "constant"\nunit = "V"\nvalue = 5.0\nconnections = []\n')
    code, _, err = run_cli("run", str(scenario))
    assert code == 2 and "unknown parameter 'connections'" in err


def test_missing_fmus_say_run_pamcosim_build(tmp_path, monkeypatch, run_cli):
    monkeypatch.setenv("PAMCOSIM_FMU_DIR", str(tmp_path / "empty"))
    code, _, err = run_cli("run", "link-prbs", "--out", str(tmp_path / "r"))
    assert code == 2 and "FMU not found" in err and "run `pamcosim build`" in err
    code, _, err = run_cli("validate")
    assert code == 2 and "pamcosim build" in err


def test_validate_passes_built_fmus_and_fails_a_broken_one(env_fmus, tmp_path, run_cli):
    code, out, _ = run_cli("validate")
    assert code == 0 and ", 0 problem(s)" in out
    broken = tmp_path / "Broken.fmu"
    broken.write_bytes(b"not a zip")
    code, out, _ = run_cli("validate", str(broken))
    assert code == 1 and "not a zip archive" in out
