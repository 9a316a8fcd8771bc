"""`pamcosim report NAME`: run a report's scenarios quietly, print its claims table, write report.json.

``pamcosim report strpp`` runs the STR-PP scenarios into ``runs/report-strpp/<run>/``
(results.csv, summary.json, figures) and prints each seed-000 claim beside our numbers
and a verdict (confirmed / partly / not confirmed); ``report.json`` holds the same, with
every number and the rule that gives each verdict. Chaotic numbers (plain RLS at lambda
0.75) are given as ranges over noise seeds (``--seeds``, default 1-8); ``--markdown`` prints
the table as Markdown, the form README.md quotes.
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
    p.add_argument("--seeds", type=_seeds, default=None, metavar="A-B|A,B,...",
                   help="noise seeds of the chaotic runs (default: the report's, strpp 1-8)")
    p.add_argument("--markdown", action="store_true", help="print the claims table as Markdown (README.md's form)")
    p.set_defaults(handler=run)


def _seeds(text: str) -> tuple[int, ...]:
    import argparse

    try:
        if "-" in text:
            first, last = (int(part) for part in text.split("-"))
            seeds = tuple(range(first, last + 1))
        else:
            seeds = tuple(int(part) for part in text.split(","))
    except ValueError:
        seeds = ()
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"not a seed list: {text!r} (e.g. 1-8 or 1,4,7)")
    return seeds


def format_markdown(claims: list[dict]) -> str:
    """The claims as a Markdown table: claim | paper / models.md | ours | chaotic (only if a claim has
    chaotic numbers) | verdict."""
    def cell(text):
        return text.replace("|", "\\|") or "-"

    chaotic = any(c.get("spread") for c in claims)
    lines = ["| claim | paper / models.md | ours (deterministic) | " + ("ours, chaotic (range) | " if chaotic else "")
             + "verdict |", "|---|---|---|---|" + ("---|" if chaotic else "")]
    lines += [f"| {cell(c['claim'])} ({cell(c['source'])}) | {cell(c['paper'])} | {cell(c['ours'])} | "
              + (f"{cell(c.get('spread', ''))} | " if chaotic else "") + f"{c['verdict']} |" for c in claims]
    return "\n".join(lines) + "\n"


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
        ours = claim["ours"] + (f"; {claim['spread']}" if claim.get("spread") else "")
        lines += [row([f"{claim['claim']} ({claim['source']})", claim["paper"], ours, claim["verdict"]]), ""]
    return "\n".join(lines).rstrip() + "\n"


def run(args) -> int:
    from orchestrator.reports import REPORT_JSON, run_report
    from orchestrator.cosim.slave import SlaveError
    from orchestrator.cosim.system import ScenarioError

    out_dir = args.out or Path("runs") / f"report-{args.name}"
    try:
        report = run_report(args.name, out_dir, args.fmu_dir or fmu_dir(), plot=not args.no_plots, seeds=args.seeds)
    except (ScenarioError, SlaveError) as error:
        raise CliError(str(error)) from None
    print(report["title"])
    for scenario, entry in report["scenarios"].items():
        print(f"  {scenario}: {entry['status']}")
    print()
    if report["status"] != "completed":
        print(f"report {report['status']}")
        return 1
    print((format_markdown if args.markdown else format_table)(report["claims"]), end="")
    print(f"report: {out_dir / REPORT_JSON}; runs: {out_dir}/<run>/")
    return 0
