"""`pamcosim validate [FMU...]`: fmpy's validation; non-zero exit on any problem."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli.common import CliError
from orchestrator.paths import fmu_dir


#: the one line `pamcosim --help` shows for this verb
HELP = "validate FMUs with fmpy (default: every FMU in build/fmus)"


def add_parser(sub):
    p = sub.add_parser("validate", help=HELP)
    p.add_argument("fmus", nargs="*", type=Path, help=".fmu files")
    p.set_defaults(handler=run)


def validate_files(paths) -> dict:
    """Problems per FMU path (empty list = valid)."""
    from fmpy.validation import validate_fmu

    from orchestrator.fmi.archive import UnsafeArchiveError, check_archive

    problems = {}
    for path in paths:
        try:
            check_archive(path)
            problems[path] = validate_fmu(str(path))
        except UnsafeArchiveError as error:
            problems[path] = [str(error)]
    return problems


def run(args) -> int:

    paths = list(args.fmus) or sorted(fmu_dir().glob("*.fmu"))
    if not paths:
        raise CliError(f"no FMUs in {fmu_dir()} (run `pamcosim build`)")
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise CliError(f"FMU not found: {missing[0]}")
    total = 0
    for path, found in validate_files(paths).items():
        print(f"{path}: {'no problems' if not found else f'{len(found)} problem(s)'}")
        for problem in found:
            print(f"  - {problem}")
        total += len(found)
    print(f"{len(paths)} FMU(s), {total} problem(s)")
    return 1 if total else 0
