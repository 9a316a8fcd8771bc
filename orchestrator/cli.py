"""`pamcosim`: the command line. Each verb lives in its own module under
`orchestrator.commands` and adds its own subparser; this module only wires them."""
from __future__ import annotations

import argparse
import importlib
import sys

VERBS = ("build", "validate", "scenarios", "run", "report", "identify", "export-ssp", "crosscheck", "host-env",
         "rig-emulator", "sweep")


class CliError(Exception):
    """A user error: printed as one line ``pamcosim: error: ...``, exit code 2."""


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pamcosim", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in VERBS:
        module = importlib.import_module(f"orchestrator.commands.{verb.replace('-', '_')}")
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except CliError as error:
        print(f"pamcosim: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    # `python -m orchestrator.cli` runs this file as __main__, a second copy of the module whose
    # CliError is not the one the commands raise: hand over to the imported module
    from orchestrator import cli

    sys.exit(cli.main())
