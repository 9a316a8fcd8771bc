"""Memory of a long run: peak RSS of `pamcosim run SCENARIO --no-plots` at two stop times
(default 1e3 s and 1e4 s), sampled from /proc while it runs, both measured in one run.

The master keeps no time grid and the recorder keeps its SI copy of the columns on disk
(unnamed files in the run folder, read back as memory maps), so the growth should be about 0;
`recorded_columns_MiB_per_1000s` is what that copy would add per 1000 s if it were kept in
memory ((1 + signals) x 8 bytes per macro step), printed beside the measured growth.

Run: .venv/bin/python benchmarks/run_memory.py [--scenario open-loop-antagonistic] [--stop-times 1e3 1e4]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def peak_rss(scenario: str, stop_time: float, out: Path) -> tuple[float, dict]:
    """Peak RSS [MiB] of one run and its summary."""
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", scenario, "--stop-time", str(stop_time),
                             "--no-plots", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            cwd=ROOT)
    peak = 0.0
    while proc.poll() is None:
        peak = max(peak, rss_mib(proc.pid) or 0.0)
        time.sleep(0.05)
    return peak, json.loads((out / "summary.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="open-loop-antagonistic")
    parser.add_argument("--stop-times", type=float, nargs=2, default=[1e3, 1e4])
    args = parser.parse_args()
    short, long = args.stop_times
    with tempfile.TemporaryDirectory() as tmp:
        peak_short, _ = peak_rss(args.scenario, short, Path(tmp) / "short")
        peak_long, summary = peak_rss(args.scenario, long, Path(tmp) / "long")
        columns = len((Path(tmp) / "long" / "results.csv").open().readline().split(","))
    rows_per_1000s = 1000.0 / summary["macro_step_s"]
    print(f"scenario = {args.scenario}")
    print(f"rss_peak_MiB_stop_{short:g}s = {peak_short:.1f}")
    print(f"rss_peak_MiB_stop_{long:g}s = {peak_long:.1f}")
    print(f"rss_growth_MiB_per_1000s = {(peak_long - peak_short) / ((long - short) / 1000.0):.2f}")
    print(f"recorded_columns_MiB_per_1000s = {rows_per_1000s * columns * 8 / 2**20:.2f}")
    print(f"status_of_long_run = {summary['status']}")


if __name__ == "__main__":
    main()
