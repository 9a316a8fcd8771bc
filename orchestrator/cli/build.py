"""`pamcosim build`: write every FMU into build/fmus/."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli.common import CliError
from orchestrator.paths import fmu_dir


#: the one line `pamcosim --help` shows for this verb
HELP = "build every FMU into build/fmus/ (or --out)"


def add_parser(sub):
    p = sub.add_parser("build", help=HELP)
    p.add_argument("names", nargs="*", help="FMU model names (default: all)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: build/fmus)")
    p.add_argument("--changed", action="store_true",
                   help="rebuild only the FMUs whose sources changed since they were built (content stamps)")
    p.set_defaults(handler=run)


def run(args) -> int:
    from orchestrator.interop.fmu_build import build_all

    out = args.out or fmu_dir()
    skipped: list = []
    try:
        paths = build_all(out, args.names or None, force=not args.changed, skipped=skipped)
    except KeyError as error:
        raise CliError(error.args[0]) from None
    for path in paths:
        print(f"{path} (up to date)" if path in skipped else path)
    return 0
