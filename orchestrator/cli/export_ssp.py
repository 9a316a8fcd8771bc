"""`pamcosim export-ssp SCENARIO OUT.ssp`: the scenario as an SSP 1.0 archive with its FMUs."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli.common import CliError, apply_overrides
from orchestrator.paths import fmu_dir


#: the one line `pamcosim --help` shows for this verb
HELP = "write a scenario as an SSP 1.0 archive (FMUs under resources/)"


def add_parser(sub):
    p = sub.add_parser("export-ssp", help=HELP)
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("out", type=Path, help="the .ssp file to write")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="INSTANCE.PARAM=VALUE")
    p.add_argument("--fmu-dir", type=Path, default=None)
    p.set_defaults(handler=run)


def run(args) -> int:
    from orchestrator.interop.ssp import export_ssp, validate_ssp
    from orchestrator.cosim.system import ScenarioError, load_scenario

    try:
        system = load_scenario(args.scenario)
        apply_overrides(system, args.assignments, [])
        path = export_ssp(system, args.out, args.fmu_dir or fmu_dir())
    except ScenarioError as error:
        raise CliError(str(error)) from None
    problems = validate_ssp(path)
    for problem in problems:
        print(f"  - {problem}")
    print(f"{path}: {'valid SSP 1.0' if not problems else f'{len(problems)} problem(s)'}")
    return 1 if problems else 0
