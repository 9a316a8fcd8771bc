"""`pamcosim crosscheck SCENARIO [--master libcosim|ecos]`: run a scenario in our master and
in an independent C++ master (OSP libcosim or Ecos) from the same SSP file (both Jacobi) and
print the largest deviation per signal."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli.common import CliError
from orchestrator.paths import fmu_dir


#: the one line `pamcosim --help` shows for this verb
HELP = "compare our master with libcosim or Ecos on a scenario (needs [interop])"


def add_parser(sub):
    p = sub.add_parser("crosscheck", help=HELP)
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("--master", choices=("libcosim", "ecos"), default="libcosim",
                   help="the independent master (default libcosim)")
    p.add_argument("--stop-time", type=float, default=None)
    p.add_argument("--fmu-dir", type=Path, default=None)
    p.set_defaults(handler=run)


def run(args) -> int:
    from orchestrator.interop.crosscheck import crosscheck
    from orchestrator.cosim.slave import SlaveError
    from orchestrator.cosim.system import ScenarioError, load_scenario

    try:
        report = crosscheck(load_scenario(args.scenario), args.fmu_dir or fmu_dir(), args.stop_time, args.master)
    except (ScenarioError, SlaveError) as error:
        raise CliError(str(error)) from None
    width = max(len(ref) for ref in report["signals"])
    header = f"max |ours - {args.master}|"
    print(f"{'signal':<{width}}  {header:<22}  relative")
    for ref, entry in report["signals"].items():
        print(f"{ref:<{width}}  {entry['max_abs']:<22.3e}  {entry['max_relative']:.3e}")
    for ref, reason in report.get("skipped", {}).items():
        print(f"{ref:<{width}}  not compared: {reason}")
    print(f"steps = {report['steps']}")
    print(f"max_relative_deviation = {report['max_relative_deviation']:.3e}")
    return 0
