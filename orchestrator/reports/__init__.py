"""Reports: run a set of scenarios and judge a paper's claims on their ``summary.json``.

Each report module has ``RUNS`` (run name -> (scenario name, parameter overrides
``{"INSTANCE.PARAM": value}``)), ``TITLE``, and ``evaluate(summaries) -> list[Claim]``, a
pure function of the runs' summaries by run name.
"""
from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

#: report name -> module under orchestrator.reports
REPORTS = {"strpp": "orchestrator.reports.strpp"}

#: the verdicts a claim can get
VERDICTS = ("confirmed", "partly", "not confirmed")

#: file name of the report inside its output folder
REPORT_JSON = "report.json"


@dataclass
class Claim:
    """One claim, our measurement of it and the verdict.

    Attributes
    ----------
    key : str
        Short identifier (``lambda``).
    claim : str
        What the paper (or models.md) says, in one line.
    source : str
        Where it says it (``seed 000 Figs. 11-12``).
    paper : str
        The numbers the paper or models.md A.9 gives for it (text; models.md figures are
        its prototype study, quoted for comparison, never used in the verdict).
    ours : str
        Our numbers, formatted from `numbers`.
    numbers : dict
        Our numbers by name, read from the scenarios' summary.json.
    criterion : str
        How the verdict follows from `numbers`.
    verdict : str
        One of `VERDICTS`.
    """

    key: str
    claim: str
    source: str
    paper: str
    ours: str
    numbers: dict = field(default_factory=dict)
    criterion: str = ""
    verdict: str = ""


def report_module(name: str):
    if name not in REPORTS:
        raise ValueError(f"unknown report {name!r} (known: {', '.join(sorted(REPORTS))})")
    return importlib.import_module(REPORTS[name])


def run_report(name: str, out_dir: Path, fmu_dir: Path, *, plot: bool = True) -> dict:
    """Run every entry of the report's ``RUNS`` into ``out_dir/<run>``, judge the claims and
    write ``out_dir/report.json``; return its content.

    Claims are judged only if every run completed; otherwise ``claims`` is empty and
    ``status`` names the runs that did not.
    """
    from orchestrator.cosim.result import write_json
    from orchestrator.cosim.runner import run_system
    from orchestrator.cosim.system import load_scenario

    module = report_module(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summaries, runs, failed = {}, {}, []
    for run, (scenario, overrides) in module.RUNS.items():
        system = load_scenario(scenario)
        for target, value in overrides.items():
            system.set_parameter(target, value)
        result = run_system(system, out_dir / run, fmu_dir, plot=plot)
        summaries[run] = result.summary
        runs[run] = {"scenario": scenario, "overrides": dict(overrides), "status": result.outcome.describe(),
                     "summary": str(out_dir / run / "summary.json")}
        if not result.completed:
            failed.append(run)
    claims = [] if failed else module.evaluate(summaries)
    report = {
        "report": name,
        "title": module.TITLE,
        "status": "completed" if not failed else f"not judged: {', '.join(failed)} did not complete",
        "scenarios": runs,
        "claims": [asdict(c) for c in claims],
    }
    write_json(out_dir / REPORT_JSON, report)
    return report
