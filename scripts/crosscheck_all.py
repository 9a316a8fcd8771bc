"""Cross-check every shipped closed-loop scenario (and `link-prbs`) against every independent
master over the full run: our master (Jacobi) against OSP libcosim and against Ecos, from one
SSP export each. Prints a table and one ``name = value`` line per scenario and master.

    .venv/bin/python scripts/crosscheck_all.py [--master libcosim|ecos ...] [--stop-time T]

Exit code 1 if any deviation is not 0 (the exports are meant to match bit for bit).
"""
from __future__ import annotations

import argparse
import sys
import time

from orchestrator.interop.crosscheck import MASTERS, closed_loop_scenarios, crosscheck
from orchestrator.paths import fmu_dir
from orchestrator.cosim.system import load_scenario


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--master", action="append", choices=MASTERS, help="default: all")
    parser.add_argument("--stop-time", type=float, default=None, help="default: each scenario's own")
    parser.add_argument("--scenario", action="append", help="default: link-prbs and every closed-loop scenario")
    args = parser.parse_args(argv)
    masters = args.master or list(MASTERS)
    names = args.scenario or ["link-prbs"] + closed_loop_scenarios()
    rows = []
    for name in names:
        system = load_scenario(name)
        row = [name, f"{args.stop_time or system.stop_time:g}"]
        for master in masters:
            started = time.perf_counter()
            report = crosscheck(load_scenario(name), fmu_dir(), args.stop_time, master)
            seconds = time.perf_counter() - started
            deviation = report["max_relative_deviation"]
            row.append(f"{deviation:.3e}")
            print(f"{name}_{master}_max_relative_deviation = {deviation:.3e}", flush=True)
            print(f"{name}_{master}_steps = {report['steps']}", flush=True)
            print(f"{name}_{master}_crosscheck_s = {seconds:.1f}", flush=True)
        rows.append(row)
    header = ["scenario", "stop [s]"] + [f"max rel. deviation, {m}" for m in masters]
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    print()
    for r in [header] + rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip())
    return 0 if all(float(cell) == 0.0 for r in rows for cell in r[2:]) else 1


if __name__ == "__main__":
    sys.exit(main())
