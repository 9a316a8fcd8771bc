"""`pamcosim report strpp` end to end: the STR-PP runs (20 s each, run once for the
module), the claims table, report.json, and the A.9 numbers against models.md."""
import contextlib
import copy
import io
import json

import control
import numpy as np
import pytest

from fmus.pam_plant.link_model import link_transfer_function
from orchestrator.cli import main
from orchestrator.cosim.system import load_scenario
from orchestrator.reports import REPORT_JSON, VERDICTS
from orchestrator.reports import strpp

# models.md 0.4 / A.9 verdicts: lambda 0.75 worse, 1 + j1 unstable, overshoot-free for link 2 only; and
# models.md 0.3: 0.5 + j0.1 is extremely aggressive (here: a saturated limit cycle on the physical arm)
MODELS_MD_VERDICTS = {"lambda": "confirmed", "poles_1j1": "confirmed", "link2_ramp": "confirmed",
                      "link1_ramp": "partly", "convergence": "confirmed", "link1_prefilter": "confirmed",
                      "physical_arm": "not confirmed"}


@pytest.fixture(scope="module")
def report(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report-strpp")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["report", "strpp", "--out", str(out), "--fmu-dir", str(fmu_dir), "--no-plots"])
    summaries = {name: json.loads((out / name / "summary.json").read_text()) for name in strpp.RUNS}
    return {"code": code, "printed": printed.getvalue(), "out": out, "summaries": summaries,
            "json": json.loads((out / REPORT_JSON).read_text())}


def claims_by_key(report):
    return {claim["key"]: claim for claim in report["json"]["claims"]}


def test_report_runs_every_scenario_and_prints_each_claim_with_its_verdict(report):
    assert report["code"] == 0 and report["json"]["status"] == "completed"
    assert all(report["summaries"][name]["status"] == "completed" for name in strpp.RUNS)
    printed = report["printed"]
    lines = printed.splitlines()
    assert lines[0] == strpp.TITLE
    for claim in report["json"]["claims"]:
        assert claim["verdict"] in VERDICTS
        first_line = next(line for line in lines if line.startswith(claim["claim"][:20]))
        assert first_line.rstrip().endswith(claim["verdict"])  # verdict column on the claim's first line
    assert set(claims_by_key(report)) == set(MODELS_MD_VERDICTS)


def test_verdicts_reproduce_those_of_models_md(report):
    assert {key: claim["verdict"] for key, claim in claims_by_key(report).items()} == MODELS_MD_VERDICTS


@pytest.mark.parametrize("claim, path, scenario, section", [
    ("lambda", ("link1", "parameter_rms_deviation_075"), "strpp-forgetting",
     ("estimates", "link1_lambda075", "parameter_rms_deviation")),
    ("lambda", ("link2", "total_variation_V_099"), "strpp-forgetting",
     ("saturation", "link2_lambda099", "total_variation_V")),
    ("poles_1j1", ("link1_saw", "saturated_fraction_last_5s"), "strpp-poles-1j1",
     ("saturation", "link1_saw_last_5s", "saturated_fraction")),
    ("link2_ramp", ("hold_mean_error_deg",), "strpp-link2", ("tracking", "link2", "hold_mean_error_deg")),
    ("link1_ramp", ("prefilter", "overshoot_pct"), "strpp-link1", ("tracking", "link1_prefilter", "overshoot_pct")),
    ("convergence", ("link1", "cold_start_settling_time_s"), "strpp-cold-start",
     ("estimates", "link1", "settling_time_s")),
    ("link1_prefilter", ("sine_rmse_deg",), "strpp-link1", ("tracking", "link1_sine", "rmse_deg")),
    ("physical_arm", ("paper_poles", "joint2", "saturated_fraction_last_5s"), "strpp-antagonistic-paper-poles",
     ("saturation", "joint2_last_5s", "saturated_fraction")),
])
def test_report_numbers_are_those_of_the_runs_summaries(report, claim, path, scenario, section):
    value = claims_by_key(report)[claim]["numbers"]
    for key in path:
        value = value[key]
    expected = report["summaries"][scenario]
    for key in section:
        expected = expected[key]
    assert value == expected and value is not None


def test_verdicts_follow_their_criteria(report):
    summaries = copy.deepcopy(report["summaries"])
    tracking2 = summaries["strpp-link2"]["tracking"]["link2"]
    tracking2["overshoot_pct"] = 5.0
    assert strpp.link2_ramp(summaries).verdict == "partly"
    tracking2["hold_mean_error_deg"] = -0.1
    assert strpp.link2_ramp(summaries).verdict == "not confirmed"
    summaries["strpp-cold-start"]["estimates"]["link2"]["settling_time_s"] = None  # never settled
    assert strpp.estimator_convergence(summaries).verdict == "partly"
    forgetting = summaries["strpp-forgetting"]
    for link in ("link1", "link2"):  # 0.75 as good as 0.99 in every number
        for section, number in (("estimates", "parameter_rms_deviation"), ("saturation", "total_variation_V"),
                                ("tracking", "rmse_deg")):
            forgetting[section][f"{link}_lambda075"][number] = 0.5 * forgetting[section][f"{link}_lambda099"][number]
    assert strpp.forgetting_factor(summaries).verdict == "not confirmed"
    poles = summaries["strpp-poles-1j1"]["saturation"]
    poles["link2_last_5s"]["saturated_fraction"] = 0.1  # link 2 settles
    assert strpp.poles_1j1(summaries).verdict == "partly"
    arm = summaries["strpp-antagonistic-paper-poles"]  # as if (19) behaved like our 0.85 + j0.05 on the arm
    arm["tracking"], arm["saturation"] = (summaries["strpp-antagonistic"][key] for key in ("tracking", "saturation"))
    assert strpp.physical_arm(summaries).verdict == "confirmed"


def test_poles_at_one_plus_j_one_keep_the_reference_out_of_the_control(report):
    # D(1) = 0 gives beta = D(1)/B(1) = 0 (models.md A.4), here to the rounding of the 4x4 solve (cond(M)
    # 2.8e6 for link 1): the ramp and the saw-tooth loop of link 1 apply the same u, to 1e-6 of its 1 V swing
    results = report["out"] / "strpp-poles-1j1" / "results.csv"
    header = results.read_text().splitlines()[0].split(",")
    data = np.loadtxt(results, delimiter=",", skiprows=1)
    ramp = data[:, header.index("controller_link1.valve_voltage [V]")]
    saw = data[:, header.index("controller_link1_saw.valve_voltage [V]")]
    assert np.max(np.abs(data[:, header.index("controller_link1.beta [V/deg]")])) <= 1e-10
    assert np.max(np.abs(ramp - saw)) <= 1e-6
    assert np.ptp(ramp) == pytest.approx(1.0)  # the limit cycle swings between the limits


# models.md A.9 columns (prototype study, other noise realisation): value, our scenario and entry, tolerance
A9_COLUMNS = [
    ("link1 ramp param RMS dev", 1.2e-4, ("strpp-link1", "estimates", "link1", "parameter_rms_deviation"), 0.2),
    ("link1 ramp + prefilter param RMS dev", 1.5e-4,
     ("strpp-link1", "estimates", "link1_prefilter", "parameter_rms_deviation"), 0.2),
    ("link1 ramp TV(u)", 98.0, ("strpp-link1", "saturation", "link1", "total_variation_V"), 0.05),
    ("link1 saw sat. frac.", 0.14, ("strpp-link1", "saturation", "link1_saw", "saturated_fraction"), 0.1),
    ("link1 ramp lambda .75 param RMS dev", 1.23,
     ("strpp-forgetting", "estimates", "link1_lambda075", "parameter_rms_deviation"), 0.3),
    ("link1 ramp lambda .75 + trace bound param RMS dev", 1.4e-3,
     ("strpp-forgetting", "estimates", "link1_lambda075_bounded", "parameter_rms_deviation"), 0.2),
    ("link1 ramp 1 + j1 sat. frac.", 0.66, ("strpp-poles-1j1", "saturation", "link1", "saturated_fraction"), 0.03),
    ("link1 ramp 1 + j1 TV(u)", 659.0, ("strpp-poles-1j1", "saturation", "link1", "total_variation_V"), 0.03),
    ("link2 ramp 1 + j1 sat. frac.", 0.66, ("strpp-poles-1j1", "saturation", "link2", "saturated_fraction"), 0.03),
    ("link2 ramp lambda .99 param RMS dev", 1.2e-3,
     ("strpp-forgetting", "estimates", "link2_lambda099", "parameter_rms_deviation"), 0.2),
    ("link2 ramp TV(u)", 4.0, ("strpp-forgetting", "saturation", "link2_lambda099", "total_variation_V"), 0.05),
    ("link2 saw sat. frac.", 0.06, ("strpp-link2", "saturation", "link2_saw", "saturated_fraction"), 0.1),
]


@pytest.mark.parametrize("row, models_md, where, relative", A9_COLUMNS, ids=[row[0] for row in A9_COLUMNS])
def test_a9_columns_match_models_md(report, row, models_md, where, relative):
    scenario, section, entry, number = where
    assert report["summaries"][scenario][section][entry][number] == pytest.approx(models_md, rel=relative)


def test_unknown_report_and_missing_fmus_give_clear_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["report", "pdff"])
    assert exit_info.value.code == 2 and "invalid choice: 'pdff'" in capsys.readouterr().err
    code = main(["report", "strpp", "--out", str(tmp_path), "--fmu-dir", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert code == 2 and "FMU not found" in err and "pamcosim build" in err


def test_scenario_estimate_references_are_the_zoh_arx_of_their_plant():
    # the true values written into the scenarios are models.md A.8's ZOH images of the Fig. 9 TFs
    checked = 0
    for name in {scenario for scenario, _ in strpp.RUNS.values()}:
        system = load_scenario(name)
        plant_of = {src.partition(".")[0]: dst.partition(".")[0] for src, dst in system.connections
                    if src.endswith(".valve_voltage")}
        for section in system.estimates:
            if section.reference is None:
                continue
            controller = system.signal_owner(section.signals[0])[0]
            link = system.components[plant_of[controller]].parameters["link"]
            zoh = control.sample_system(link_transfer_function(link), 0.01, "zoh")
            arx = np.concatenate([np.ravel(zoh.den[0][0])[1:], np.ravel(zoh.num[0][0])])
            assert section.reference == pytest.approx(arx, abs=1e-9), (name, section.name)
            checked += 1
    assert checked >= 15
