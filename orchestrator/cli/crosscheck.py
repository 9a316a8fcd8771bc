"""`pamcosim crosscheck SCENARIO`: run a scenario in our master and in OSP libcosim from the
same SSP file (both Jacobi) and print the largest deviation per signal."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli.common import CliError
from orchestrator.paths import fmu_dir


#: the one line `pamcosim --help` shows for this verb
HELP = "compare our master with libcosim on a scenario (needs [interop])"


def add_parser(sub):
    p = sub.add_parser("crosscheck", help=HELP)
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("--stop-time", type=float, default=None)
    p.add_argument("--fmu-dir", type=Path, default=None)
    p.set_defaults(handler=run)


def run(args) -> int:
    from orchestrator.interop.crosscheck import crosscheck
    from orchestrator.cosim.slave import SlaveError
    from orchestrator.cosim.system import ScenarioError, load_scenario

    try:
        report = crosscheck(load_scenario(args.scenario), args.fmu_dir or fmu_dir(), args.stop_time)
    except (ScenarioError, SlaveError) as error:
        raise CliError(str(error)) from None
    width = max(len(ref) for ref in report["signals"])
    print(f"{'signal':<{width}}  max |ours - libcosim|   relative")
    for ref, entry in report["signals"].items():
        print(f"{ref:<{width}}  {entry['max_abs']:.3e}           {entry['max_relative']:.3e}")
    print(f"steps = {report['steps']}")
    print(f"max_relative_deviation = {report['max_relative_deviation']:.3e}")
    return 0
