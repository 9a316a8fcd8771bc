"""Start-up time of the command line: `pamcosim --help`, `--version` and `scenarios`, here and
in a baseline checkout (another worktree with its own .venv, e.g. the main branch), measured
side by side in one run (interleaved, median of N).

Run: .venv/bin/python benchmarks/cli_startup.py [--baseline DIR] [--repeats N]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = (["--help"], ["--version"], ["scenarios"])


def seconds(checkout: Path, argv: list[str]) -> float | None:
    """Wall time of one ``.venv/bin/pamcosim ARGV`` in `checkout` [s], None if it fails."""
    start = time.perf_counter()
    done = subprocess.run([str(checkout / ".venv" / "bin" / "pamcosim"), *argv], cwd=checkout,
                          capture_output=True)
    elapsed = time.perf_counter() - start
    return elapsed if done.returncode == 0 else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, default=None, help="a checkout with its own .venv to compare with")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    for argv in COMMANDS:
        name = "_".join(a.strip("-") for a in argv)
        ours, theirs = [], []
        for _ in range(args.repeats):
            ours.append(seconds(ROOT, argv))
            if args.baseline:
                theirs.append(seconds(args.baseline, argv))
        ours = [t for t in ours if t is not None]
        print(f"{name}_startup_s = {statistics.median(ours):.3f}")
        theirs = [t for t in theirs if t is not None]
        if theirs:
            print(f"{name}_baseline_startup_s = {statistics.median(theirs):.3f}")
            print(f"{name}_speedup_vs_baseline = {statistics.median(theirs) / statistics.median(ours):.1f}")
        elif args.baseline:
            print(f"{name}_baseline_startup_s = n/a (fails in the baseline)")


if __name__ == "__main__":
    main()
