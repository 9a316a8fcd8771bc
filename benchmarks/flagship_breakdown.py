"""Where a macro step of the flagship goes in our master, piece by piece.

Runs `pdff-spring-gear` (4000 macro steps, recording every connected signal) through our
master in this process and times, with perf_counter wrappers (each adds about 0.2 us):

- the whole loop, per macro step;
- each slave's stepper (the master's raw FMI calls: set inputs, doStep, get outputs);
- inside each FMU, its Python `do_step` (the FMU layer) and the wrapper's `step` in it
  (the FMU's Python slave lives in this interpreter: it is found among the live objects);
- the recorder's block writes (handing each block to the results.csv writer process);
- the same loop with every stepper replaced by a function that does nothing (then the
  master outruns the writer process, so this measures the writer's throughput, a row at a
  time).

So: stepper - do_step = ctypes, our binary and the call into Python; do_step - step =
the FMU layer (contract checks, store read and write); step = the wrapper and its core;
loop - steppers = the master's loop and recording. An FMU whose step has a compiled form
runs its Python `do_step` only for the first step and for steps with something to say
(`<model>_python_do_step_calls`); its stepper is then ctypes, our binary and the compiled step.
The best of `--repeats` runs is printed (the least disturbed on a shared machine).

Run: .venv/bin/python benchmarks/flagship_breakdown.py [--fmu-dir build/fmus] [--repeats 3]
"""
from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from orchestrator.cosim.master import Master  # noqa: E402
from orchestrator.cosim.recorder import Recorder  # noqa: E402
from orchestrator.cosim.runner import make_fmu_slaves, recorded_references  # noqa: E402
from orchestrator.cosim.system import load_scenario  # noqa: E402

SCENARIO = "pdff-spring-gear"


def timed(function, total: list, calls: list | None = None):
    clock = time.perf_counter

    def wrapper(*args):
        start = clock()
        result = function(*args)
        total[0] += clock() - start
        if calls is not None:
            calls[0] += 1
        return result

    return wrapper


def one_run(fmu_dir: Path, steppers_do_nothing: bool) -> dict:
    system = load_scenario(SCENARIO)
    before = {id(o) for o in gc.get_objects()}
    slaves = make_fmu_slaves(system, fmu_dir, {})
    for name, slave in slaves.items():
        slave.setup(0.0, dict(system.components[name].parameters))
    master = Master(system, slaves, recorded_references(system))
    totals, counts = {}, {}
    for port_name, (index, stepper) in zip((p.name for p in master.ports), enumerate(master._steppers)):
        totals[f"{port_name}_stepper"] = [0.0]
        master._steppers[index] = ((lambda t, h: None) if steppers_do_nothing
                                   else timed(stepper, totals[f"{port_name}_stepper"]))
    if not steppers_do_nothing:
        for slave_object in [o for o in gc.get_objects() if id(o) not in before and not isinstance(o, type)
                             and hasattr(o, "_step_from_binary")]:
            name = type(slave_object).__name__
            totals[f"{name}_python_do_step"], totals[f"{name}_wrapper_step"] = [0.0], [0.0]
            counts[f"{name}_python_do_step_calls"] = [0]
            slave_object.step = timed(slave_object.step, totals[f"{name}_wrapper_step"])
            slave_object.do_step = timed(slave_object.do_step, totals[f"{name}_python_do_step"],
                                         counts[f"{name}_python_do_step_calls"])
    with tempfile.TemporaryDirectory() as folder:
        recorder = Recorder(Path(folder) / "results.csv", master.recorded_signals)
        totals["recorder_write_block"] = [0.0]
        recorder.write_block = timed(recorder.write_block, totals["recorder_write_block"])
        start = time.perf_counter()
        outcome = master.run(system.stop_time, recorder)
        loop = time.perf_counter() - start
        recorder.close()
    for slave in slaves.values():
        slave.terminate()
    assert outcome.completed, outcome
    steps = round(system.stop_time / system.components["plant"].step)
    figures = {"loop": loop / steps}
    figures.update({name: total[0] / steps for name, total in totals.items()})
    return figures, {name: count[0] for name, count in counts.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    for label, do_nothing in (("", False), ("master_alone_", True)):
        runs = [one_run(args.fmu_dir, do_nothing) for _ in range(args.repeats)]
        best, counts = min(runs, key=lambda run: run[0]["loop"])
        for name, seconds in best.items():
            if not (do_nothing and name != "loop"):
                print(f"{label}{name}_us_per_macro_step = {seconds * 1e6:.1f}")
        for name, count in counts.items():
            print(f"{label}{name} = {count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
