"""The README's recipes as argument lists, so tests run exactly what a user copies."""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"
#: how the README calls the command line
PROGRAM = ".venv/bin/pamcosim"


def readme_commands(title: str) -> list[list[str]]:
    """The commands of the first ``sh`` block after `title` in README.md, as argument lists
    without the program: comments and a trailing ``&`` dropped."""
    text = README.read_text()
    start = text.index("```sh\n", text.index(title)) + len("```sh\n")
    commands = []
    for line in text[start:text.index("```", start)].splitlines():
        words = shlex.split(line, comments=True)
        if words and words[-1] == "&":
            words = words[:-1]
        if words:
            assert words[0] == PROGRAM, line
            commands.append(words[1:])
    return commands


def as_subprocess(arguments: list[str]) -> list[str]:
    """`arguments` as a command of this interpreter (the same as ``.venv/bin/pamcosim``)."""
    return [sys.executable, "-m", "orchestrator.cli", *arguments]
