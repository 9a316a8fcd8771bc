"""Run every shipped scenario and print (or compare) the SHA-256 of its results.csv.

A refactoring that must keep results bit-identical is checked on one machine by
recording the digests before the change and comparing after it::

    .venv/bin/python scripts/scenario_digests.py --record /tmp/before.txt
    ... change the code, rebuild the FMUs (.venv/bin/pamcosim build) ...
    .venv/bin/python scripts/scenario_digests.py --compare /tmp/before.txt

`--rows` hashes the data rows only (the header line left out), for a change that corrects a
column's declared unit and nothing else. The digests are one machine's: a chaotic scenario (plain RLS at a low forgetting factor)
gives other bits under another CPU's BLAS kernel, so compare only on the machine that
recorded them. Exit status 1 when any digest differs.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAMCOSIM = [sys.executable, "-m", "orchestrator.cli"]


def scenario_names() -> list[str]:
    listing = subprocess.run(PAMCOSIM + ["scenarios"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout
    return [line.split()[0] for line in listing.splitlines() if line.strip()]


def results_digest(scenario: str, out_dir: Path, rows_only: bool = False) -> str:
    """SHA-256 of results.csv of one run of *scenario* (plots off); of its data rows only
    (the header line left out) when *rows_only*."""
    run = subprocess.run(PAMCOSIM + ["run", scenario, "--out", str(out_dir), "--no-plots"],
                         cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        return f"run-failed-exit-{run.returncode}"
    data = (out_dir / "results.csv").read_bytes()
    if rows_only:
        data = data.split(b"\n", 1)[1]
    return hashlib.sha256(data).hexdigest()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--record", type=Path, help="write 'scenario digest' lines to FILE")
    group.add_argument("--compare", type=Path, help="compare against a recorded FILE")
    parser.add_argument("--rows", action="store_true", help="hash the data rows only, not the header line")
    parser.add_argument("scenarios", nargs="*", help="default: every shipped scenario")
    args = parser.parse_args()
    names = args.scenarios or scenario_names()
    digests = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            digests[name] = results_digest(name, Path(tmp) / name, args.rows)
            print(f"{name} {digests[name]}", flush=True)
    if args.record:
        args.record.write_text("".join(f"{n} {d}\n" for n, d in digests.items()))
        return 0
    if args.compare:
        recorded = dict(line.split() for line in args.compare.read_text().splitlines() if line)
        changed = [n for n in names if recorded.get(n) != digests[n]]
        for name in changed:
            print(f"DIFFERS: {name} (recorded {recorded.get(name)}, now {digests[name]})")
        print(f"scenarios_compared = {len(names)}")
        print(f"scenarios_differing = {len(changed)}")
        return 1 if changed else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
