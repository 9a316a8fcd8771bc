"""`pamcosim report NAME`: run a report's scenarios quietly, print its claims table, write report.json.

``pamcosim report strpp`` runs the STR-PP scenarios into ``runs/report-strpp/<run>/``
(results.csv, summary.json, figures) and prints each seed-000 claim beside our numbers
and a verdict (confirmed / partly / not confirmed); ``report.json`` holds the same, with
every number and the rule that gives each verdict.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

from orchestrator.cli.common import CliError
from orchestrator.paths import fmu_dir

#: column widths of the printed table [characters]
COLUMNS = (("claim", 30), ("paper / models.md", 34), ("ours", 46), ("verdict", 13))


#: the one line `pamcosim --help` shows for this verb
HELP = "run a report's scenarios and judge the paper's claims (strpp)"


def add_parser(sub):
    from orchestrator.reports import REPORTS

    p = sub.add_parser("report", help=HELP)
    p.add_argument("name", choices=sorted(REPORTS), help="which report")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/report-NAME)")
    p.add_argument("--fmu-dir", type=Path, default=None, help="where the FMUs are (default: build/fmus)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures of the runs")
    p.set_defaults(handler=run)


def format_table(claims: list[dict]) -> str:
    """The claims as a fixed-width text table, cells wrapped to `COLUMNS`."""
    def row(cells):
        wrapped = [textwrap.wrap(text, width) or [""] for text, (_, width) in zip(cells, COLUMNS)]
        height = max(len(lines) for lines in wrapped)
        return "\n".join("  ".join(f"{(lines[i] if i < len(lines) else ''):<{width}}"
                                   for lines, (_, width) in zip(wrapped, COLUMNS)).rstrip()
                         for i in range(height))

    rule = "  ".join("-" * width for _, width in COLUMNS)
    lines = [row([name for name, _ in COLUMNS]), rule]
    for claim in claims:
        lines += [row([f"{claim['claim']} ({claim['source']})", claim["paper"], claim["ours"], claim["verdict"]]), ""]
    return "\n".join(lines).rstrip() + "\n"


def run(args) -> int:
    from orchestrator.reports import REPORT_JSON, run_report
    from orchestrator.cosim.slave import SlaveError
    from orchestrator.cosim.system import ScenarioError

    out_dir = args.out or Path("runs") / f"report-{args.name}"
    try:
        report = run_report(args.name, out_dir, args.fmu_dir or fmu_dir(), plot=not args.no_plots)
    except (ScenarioError, SlaveError) as error:
        raise CliError(str(error)) from None
    print(report["title"])
    for scenario, entry in report["scenarios"].items():
        print(f"  {scenario}: {entry['status']}")
    print()
    if report["status"] != "completed":
        print(f"report {report['status']}")
        return 1
    print(format_table(report["claims"]), end="")
    print(f"report: {out_dir / REPORT_JSON}; runs: {out_dir}/<run>/")
    return 0
