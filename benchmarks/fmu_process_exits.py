"""Do processes that used our FMUs exit cleanly? And does a long-lived one grow?

1. `--processes N` fresh Python processes, each simulating one FMU through
   `fmpy.simulate_fmu` (the FMUs in turn) and exiting normally (no os._exit): counts the
   processes killed by a signal at exit (SIGABRT "corrupted double-linked list" was the
   symptom of pythonfmu 0.7's use-after-free at exit, see fmus/pythonfmu_exit.py).
2. `--cycles M`: M instantiate/initialise/step/terminate/free cycles of each FMU in one
   process: no crash, the resident memory after the first and after the last cycle, and the
   FMU's Python slaves still alive after a collection of cyclic garbage (0: nothing leaks;
   the growth is then garbage awaiting the collector and memory the allocator keeps).

    .venv/bin/python benchmarks/fmu_process_exits.py                    # 200 processes, 1000 cycles
    .venv/bin/python benchmarks/fmu_process_exits.py --processes 30 --cycles 100   # quick
    .venv/bin/python benchmarks/fmu_process_exits.py --fmu-dir OTHER/build/fmus   # another build

Prints ``name = value`` lines.
"""
from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HOST = ROOT / "tests" / "fmpy_host.py"


def one_process(fmu: Path) -> tuple[str, int, str]:
    """(FMU name, return code, the last stderr line) of one fresh process."""
    done = subprocess.run([sys.executable, str(HOST), "one", str(fmu)], capture_output=True, text=True,
                          timeout=600)
    tail = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""
    return fmu.stem, done.returncode, tail


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--processes", type=int, default=200)
    parser.add_argument("--cycles", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=2, help="processes run at once")
    args = parser.parse_args(argv)

    fmus = sorted(p for p in args.fmu_dir.glob("*.fmu") if not p.stem.endswith("Test"))
    if not fmus:
        raise SystemExit(f"no FMUs in {args.fmu_dir} (run .venv/bin/pamcosim build)")
    print(f"fmu_dir = {args.fmu_dir}")

    if args.processes:
        started = time.perf_counter()
        order = [fmus[i % len(fmus)] for i in range(args.processes)]
        with ThreadPoolExecutor(args.jobs) as pool:
            results = list(pool.map(one_process, order))
        aborts = [(name, code, tail) for name, code, tail in results if code == -signal.SIGABRT]
        other = [(name, code, tail) for name, code, tail in results if code not in (0, -signal.SIGABRT)]
        print(f"fmpy_processes = {len(results)}")
        print(f"fmpy_process_aborts = {len(aborts)}")
        print(f"fmpy_process_other_failures = {len(other)}")
        for name, code, tail in (aborts + other)[:10]:
            print(f"# {name}: exit {code}: {tail}")
        print(f"fmpy_processes_wall_s = {time.perf_counter() - started:.1f}")

    if args.cycles:
        for fmu in fmus:
            done = subprocess.run([sys.executable, str(HOST), "cycles", str(fmu), str(args.cycles)],
                                  capture_output=True, text=True, timeout=3600)
            name = fmu.stem
            if done.returncode != 0:
                print(f"cycles_{name}_exit_code = {done.returncode}")
                print(f"# {done.stderr.strip().splitlines()[-1:] }")
                continue
            report = json.loads(done.stdout.strip().splitlines()[-1])
            growth = report["rss_last_kib"] - report["rss_first_kib"]
            print(f"cycles_{name} = {report['cycles']}")
            print(f"cycles_{name}_rss_first_MiB = {report['rss_first_kib'] / 1024:.1f}")
            print(f"cycles_{name}_rss_growth_MiB = {growth / 1024:.1f}")
            print(f"cycles_{name}_rss_growth_per_cycle_KiB = {growth / max(1, report['cycles'] - 1):.2f}")
            if "slaves_alive_after_gc" in report:
                print(f"cycles_{name}_slaves_alive_after_gc = {report['slaves_alive_after_gc']}")
                after = report["rss_after_gc_kib"] - report["rss_first_kib"]
                print(f"cycles_{name}_rss_growth_after_gc_per_cycle_KiB = {after / max(1, report['cycles'] - 1):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
