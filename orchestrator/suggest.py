"""Did-you-mean for names the user typed, and the one check of a TOML table's keys."""
from __future__ import annotations

import difflib
from typing import Iterable, Mapping


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'mode'?)"`` for the closest of `known` to `name` (all of them if
    several are as close: ``'controller1' or 'controller2'``), else ``""``."""
    known = sorted({str(k) for k in known})
    close = difflib.get_close_matches(str(name), known, n=5, cutoff=0.6)
    if not close:
        return ""
    score = {k: difflib.SequenceMatcher(None, str(name), k).ratio() for k in close}
    best = [k for k in known if k in score and score[k] == max(score.values())]
    return f" (did you mean {' or '.join(repr(k) for k in best)}?)"


def unknown_key_message(table: Mapping, known: Iterable[str], where: str) -> str | None:
    """The message for the first key of `table` not in `known` (sorted), or None if all are known."""
    known = list(known)
    unknown = sorted(set(table) - set(known))
    if not unknown:
        return None
    return (f"{where}: unknown key {unknown[0]!r}{did_you_mean(unknown[0], known)} "
            f"(known: {', '.join(sorted(known))})")
