"""`pamcosim host-env [--json]`: print the environment a host that is not a Python program
needs to load our FMUs (LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH), for ``eval``."""
from __future__ import annotations

from orchestrator.cli.common import CliError


#: the one line `pamcosim --help` shows for this verb
HELP = "print the environment a non-Python host needs for our FMUs (eval \"$(pamcosim host-env)\")"


def add_parser(sub):
    p = sub.add_parser("host-env", help=HELP)
    p.add_argument("--json", action="store_true", help="print a JSON object instead of shell lines")
    p.set_defaults(handler=run)


def run(args) -> int:
    from orchestrator.interop.host_env import HostEnvError, host_environment, json_text, shell_text

    try:
        environment = host_environment()
    except HostEnvError as error:
        raise CliError(str(error)) from None
    print(json_text(environment) if args.json else shell_text(environment), end="")
    return 0
