"""`pamcosim scenarios`: list the scenarios, one line each."""
from __future__ import annotations


#: the one line `pamcosim --help` shows for this verb
HELP = "list the scenarios"


def add_parser(sub):
    p = sub.add_parser("scenarios", help=HELP)
    p.set_defaults(handler=run)


def run(args) -> int:
    from orchestrator.cosim.system import scenario_description, scenario_names

    names = scenario_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {scenario_description(name)}")
    return 0
