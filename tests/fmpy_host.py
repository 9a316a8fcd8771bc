"""Our FMUs in a plain fmpy host, as a new user runs them: one process, `fmpy.simulate_fmu`
(which extracts the FMU to a temporary folder, loads, simulates, frees it and deletes the
folder). Used by tests/test_any_host.py and benchmarks/fmu_process_exits.py; the process
exits normally (no os._exit), so what pythonfmu does at exit is part of the run.

    python tests/fmpy_host.py one FMU_PATH            -> prints the digest of one run
    python tests/fmpy_host.py pairs FMU_DIR ROUNDS    -> every ordered pair, ROUNDS times
    python tests/fmpy_host.py cycles FMU_PATH N       -> N instantiate/step/free cycles

Each prints one JSON object on its last stdout line.
"""
from __future__ import annotations

import hashlib
import json
import resource
import sys
from pathlib import Path

#: a short run: a few communication steps of each FMU's default step size
STOP_TIME = 0.03


def run_digest(fmu: Path) -> str:
    """SHA-256 of the result array of one `fmpy.simulate_fmu` run with the default inputs."""
    import fmpy

    result = fmpy.simulate_fmu(str(fmu), stop_time=STOP_TIME)
    return hashlib.sha256(result.tobytes()).hexdigest()


def run_pairs(fmu_dir: Path, rounds: int) -> dict:
    """Every ordered pair (A, B) of the FMUs in `fmu_dir`, A then B, `rounds` times.
    Returns {"runs": [[round, first, second, digest of first, digest of second], ...]}; a
    failed run has the digest ``"FAILED: <message>"``."""
    names = sorted(p.stem for p in fmu_dir.glob("*.fmu"))
    runs = []
    for round_ in range(rounds):
        for first in names:
            for second in names:
                digests = []
                for name in (first, second):
                    try:
                        digests.append(run_digest(fmu_dir / f"{name}.fmu"))
                    except Exception as error:  # record and go on: the test names every failure
                        digests.append(f"FAILED: {type(error).__name__}: {error}")
                runs.append([round_, first, second, *digests])
    return {"runs": runs}


def rss_kib() -> int:
    """Resident set size of this process now [KiB] (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def run_cycles(fmu: Path, cycles: int) -> dict:
    """`cycles` x (instantiate, initialise, 5 steps, terminate, free) of one extracted FMU.
    Returns the RSS after the first cycle and after the last [KiB], and how many of the FMU's
    Python slaves are still alive after a collection of cyclic garbage (a slave holds bound
    methods of itself, so it waits for Python's cycle collector; one alive then is a leak)."""
    import gc

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    import shutil

    md = read_model_description(str(fmu))
    folder = extract(str(fmu))
    step = float(md.defaultExperiment.stepSize) if md.defaultExperiment and md.defaultExperiment.stepSize else 0.01
    rss = []
    try:
        for cycle in range(cycles):
            slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"c{cycle}")
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
            for k in range(5):
                slave.doStep(k * step, step)
            slave.terminate()
            slave.freeInstance()
            if cycle == 0 or cycle == cycles - 1:
                rss.append(rss_kib())
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    gc.collect()
    model = md.coSimulation.modelIdentifier
    alive = sum(1 for o in gc.get_objects() if type(o).__name__ == model and hasattr(o, "do_step"))
    return {"cycles": cycles, "rss_first_kib": rss[0], "rss_last_kib": rss[-1], "slaves_alive_after_gc": alive,
            "rss_after_gc_kib": rss_kib()}


def main(argv: list[str]) -> int:
    command = argv[0]
    if command == "one":
        print(json.dumps({"digest": run_digest(Path(argv[1]))}))
    elif command == "pairs":
        print(json.dumps(run_pairs(Path(argv[1]), int(argv[2]))))
    elif command == "cycles":
        print(json.dumps(run_cycles(Path(argv[1]), int(argv[2]))))
    else:
        raise SystemExit(f"unknown command {command!r} (one, pairs, cycles)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
