"""`pamcosim report pdff`: the seed-001 cascade runs against models.md D.3, and README.md's PD+FF
table is what the report prints (every number there is deterministic: no chaotic loop, seeded
sensor noise only)."""
import contextlib
import io
import json
from pathlib import Path

import pytest

from orchestrator.cli import main
from orchestrator.reports import REPORT_JSON, pdff

pytestmark = pytest.mark.numerics

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def report(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report-pdff")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["report", "pdff", "--out", str(out), "--fmu-dir", str(fmu_dir), "--no-plots", "--markdown"])
    return {"code": code, "printed": printed.getvalue(), "json": json.loads((out / REPORT_JSON).read_text())}


def markdown_table(text: str) -> list[str]:
    """The lines of the first Markdown table in `text`."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| "))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return lines[start:end]


def test_report_runs_every_run_and_judges_every_claim(report):
    assert report["code"] == 0 and report["json"]["status"] == "completed"
    assert set(report["json"]["scenarios"]) == set(pdff.RUNS)
    verdicts = {claim["key"]: claim["verdict"] for claim in report["json"]["claims"]}
    # models.md D.3 reproduced by every cascade case; the square-wave pressure RMSEs are not (ours are
    # lower at 0.5 Hz: 0.20-0.23 against 0.28 bar)
    assert verdicts == {"tuned": "confirmed", "home_start": "confirmed", "sensors": "confirmed",
                        "paper_gains": "confirmed", "paper_pd_kfeed_1": "confirmed", "paper_torque_ratio": "confirmed",
                        "friction": "confirmed", "pressure_sine": "confirmed", "pressure_step": "partly"}


def test_step_rmse_without_the_settling_is_below_the_whole_rmse(report):
    numbers = next(c for c in report["json"]["claims"] if c["key"] == "pressure_step")["numbers"]
    for whole, settled in zip(numbers["rmse_bar"], numbers["rmse_bar_without_0.3s_after_steps"]):
        assert all(0.0 < s < w for s, w in zip(settled, whole))


def test_readme_pdff_table_is_the_report_output(report):
    section = README.read_text().split("## The seed-001 cascade (PdFfPwmController)", 1)[1].split("\n## ", 1)[0]
    assert markdown_table(section) == markdown_table(report["printed"])
