"""`pamcosim identify`: PRBS experiment through the master and the link FMU, fit, report, emit."""
from __future__ import annotations

import json
import tomllib

import control
import numpy as np
import pytest

from fmus.pam_plant.link_model import link_transfer_function
from orchestrator.identification.data import RawRecord
from orchestrator.identification.experiment import PLANTS, experiment_system
from orchestrator.identification.prbs import Prbs

pytestmark = pytest.mark.numerics

QUICK = ["--duration", "10", "--ga-generations", "5", "--nn-max-nfev", "3", "--hidden-units", "3"]


def test_identify_link2_recovers_its_zoh_arx_and_emits_it_for_strpp(env_fmus, tmp_path, run_cli):
    out = tmp_path / "id"
    code, stdout, _ = run_cli("identify", "--plant", "link", "--joint", "2", "--out", str(out),
                              "--emit", "strpp", "--strpp-instance", "strpp", *QUICK)
    assert code == 0
    for name in ("results.csv", "summary.json", "identification_raw.csv", "identification.json",
                 "identification_validation.png", "strpp_initial.toml"):
        assert (out / name).is_file(), name
    document = json.loads((out / "identification.json").read_text())
    assert set(document["models"]) == {"ls_arx", "oe_arx", "mga", "nnarx", "nnoe", "nnarmax"}
    assert document["experiment"]["plant"] == "link" and document["experiment"]["joint"] == 2
    assert document["experiment"]["plant_parameters"]["link"] == 2
    # the noise-free link FMU integrates the TF exactly (ZOH), so the best ARX is its ZOH
    zoh = control.sample_system(link_transfer_function(2), 0.01, "zoh")
    den, num = zoh.den[0][0], zoh.num[0][0]
    table = tomllib.loads((out / "strpp_initial.toml").read_text())["strpp"]
    emitted = [table[f"{k}_initial"] for k in ("a1", "a2", "b1", "b2")]
    assert np.abs(np.array(emitted) - np.r_[den[1:], num] / den[0]).max() <= 1e-8
    # the raw record is the PRBS the master applied and the angle it recorded, in deg
    raw = RawRecord.load_csv(out / "identification_raw.csv")
    assert np.array_equal(raw.valve_voltage, Prbs().at(raw.time))   # SignalSource FMU = Prbs
    assert len(raw.time) == 1001 and raw.sample_time == pytest.approx(0.01)
    assert "val. sim. fit %" in stdout and "ls_arx" in stdout
    # seed 002's claim (NNARX best) is judged against this run's free-run ranking, in the report
    place = document["ranking"].index("nnarx") + 1
    verdict = document["seed002_verdict"]
    assert verdict in stdout and (f"comes {place}. of 6" in verdict if place > 1 else "so does this run" in verdict)


def test_identify_refits_a_saved_record(env_fmus, tmp_path, run_cli):
    first = tmp_path / "first"
    assert run_cli("identify", "--plant", "link", "--joint", "1", "--out", str(first),
                   "--methods", "ls_arx", *QUICK)[0] == 0
    code, _, _ = run_cli("identify", "--data", str(first / "identification_raw.csv"),
                         "--out", str(tmp_path / "again"), "--methods", "ls_arx", *QUICK)
    assert code == 0
    before = json.loads((first / "identification.json").read_text())["models"]["ls_arx"]["theta"]
    after = json.loads((tmp_path / "again" / "identification.json").read_text())["models"]["ls_arx"]["theta"]
    assert after == before


@pytest.mark.parametrize("argv, message", [
    (["--plant", "link", "--joint", "3"], "plant link has joints (1, 2), got joint 3"),
    (["--joint", "1"], "give --plant and --joint (or --data CSV)"),
    (["--plant", "link", "--joint", "1", "--duration", "0"], "--duration must be > 0 s"),
    (["--plant", "link", "--joint", "1", "--set", "plant.no_such=1"], "plant: unknown parameter 'no_such'"),
    (["--data", "missing.csv"], "--data: file not found: missing.csv"),
])
def test_bad_identify_input_gives_a_clear_error(env_fmus, tmp_path, run_cli, argv, message):
    code, _, err = run_cli("identify", *QUICK, *argv, "--out", str(tmp_path / "r"))
    assert code == 2
    assert err.startswith("pamcosim: error: ") and message in err


def test_identify_names_a_missing_plant_fmu(tmp_path, monkeypatch, run_cli):
    empty = tmp_path / "no_fmus"
    empty.mkdir()
    monkeypatch.setenv("PAMCOSIM_FMU_DIR", str(empty))
    code, _, err = run_cli("identify", *QUICK, "--plant", "antagonistic", "--joint", "1",
                           "--out", str(tmp_path / "r"))
    assert code == 2 and err.startswith("pamcosim: error: ") and "run `pamcosim build`" in err


def test_identify_runs_on_the_physical_antagonistic_arm(env_fmus, tmp_path, run_cli):
    out = tmp_path / "id"
    code, _, _ = run_cli("identify", "--plant", "antagonistic", "--joint", "2", "--out", str(out),
                         "--methods", "ls_arx", *QUICK)
    assert code == 0
    raw = RawRecord.load_csv(out / "identification_raw.csv")
    assert np.array_equal(raw.valve_voltage, Prbs().at(raw.time))
    assert 2.0 < np.ptp(raw.joint_angle) < 40.0  # P-cal joint 2: some 10 deg/V around 5 V


def test_identify_names_the_nan_row_of_a_saved_record(tmp_path, run_cli):
    time = 0.01 * np.arange(1000)
    angle = np.sin(time)
    angle[123] = np.nan
    RawRecord(time, np.where(np.sin(7 * time) > 0, 5.5, 4.5), angle).save_csv(tmp_path / "raw.csv")
    code, _, err = run_cli("identify", "--data", str(tmp_path / "raw.csv"), "--out",
                           str(tmp_path / "r"), "--methods", "ls_arx", *QUICK)
    assert code == 2 and "column 'y'" in err and "row 123 (t = 1.23 s)" in err


def test_antagonistic_experiment_excites_one_valve_and_holds_the_other_at_5_volt():
    system = experiment_system("antagonistic", 2)
    assert system.components["plant"].fmu == PLANTS["antagonistic"].fmu
    assert sorted(system.connections) == [("valve_command.voltage", "plant.valve2_voltage"),
                                          ("valve_hold.voltage", "plant.valve1_voltage")]
    assert system.components["plant"].record == ["joint2_angle"]
    assert system.components["valve_hold"].parameters == {"kind": "constant", "unit": "V", "value": 5.0}


def test_emitted_strpp_parameters_start_the_strpp_scenario(env_fmus, tmp_path, run_cli):
    identified = tmp_path / "id"
    assert run_cli("identify", "--plant", "link", "--joint", "1", "--out", str(identified),
                   "--methods", "ls_arx", "oe_arx", "--emit", "strpp", "--strpp-instance", "controller_ramp",
                   "--strpp-instance", "controller_sine", *QUICK)[0] == 0
    emitted = tomllib.loads((identified / "strpp_initial.toml").read_text())
    code, _, err = run_cli("run", "strpp-link1", "--params", str(identified / "strpp_initial.toml"),
                           "--out", str(tmp_path / "run"), "--stop-time", "0.5", "--no-plots")
    assert code == 0, err
    parameters = json.loads((tmp_path / "run" / "summary.json").read_text())["parameters"]
    for instance in ("controller_ramp", "controller_sine"):
        for name, value in emitted[instance].items():
            assert parameters[instance][name] == value
