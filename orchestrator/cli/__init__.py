"""`pamcosim`: the command line. Each verb lives in its own module of this package and adds
its own subparser (`add_parser`); `orchestrator.cli.common` holds what the verbs share. This
module only wires them; ``python -m orchestrator.cli`` runs `main` (`__main__.py`)."""
from __future__ import annotations

import argparse
import sys

from orchestrator.cli import (build, crosscheck, export_ssp, host_env, identify, report, rig_emulator, run,
                              scenarios, sweep, validate)
from orchestrator.cli.common import CliError

#: the verbs, in the order `pamcosim --help` lists them
VERBS = (build, validate, scenarios, run, report, identify, export_ssp, crosscheck, host_env, rig_emulator, sweep)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pamcosim", description="the pam-cosim command line")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in VERBS:
        verb.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except CliError as error:
        print(f"pamcosim: error: {error}", file=sys.stderr)
        return 2
