"""Per-macro-step cost of our master on typed signals against a hand-written raw-ctypes loop
(the floor), on the C test FMUs (tests/c_fmus, compiled here): Counter feeds FeedThrough
over an Integer, a Boolean and a String connection; everything connected is recorded.
A second pair of figures drops the String connection (Integer and Boolean only, which
the master moves without allocating). Needs a C compiler.

Run: .venv/bin/python benchmarks/typed_signals.py [--steps N] [--repeats R]
"""
from __future__ import annotations

import argparse
import ctypes
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from orchestrator.cosim.master import Master  # noqa: E402
from orchestrator.cosim.recorder import Recorder  # noqa: E402
from orchestrator.cosim.runner import make_fmu_slaves, recorded_references  # noqa: E402
from orchestrator.cosim.system import parse_system  # noqa: E402
from tests.c_fmus.build import build_c_fmus  # noqa: E402

STEP = 0.01
CONNECTIONS = [["counter.count", "ft.int_in"], ["counter.odd", "ft.bool_in"], ["counter.text", "ft.string_in"]]


def time_ours(fmu_dir: Path, n: int, out_dir: Path, connections) -> float:
    system = parse_system({"stop_time": n * STEP, "components": {
        "counter": {"fmu": "Counter", "step": STEP}, "ft": {"fmu": "FeedThrough", "step": STEP}},
        "connections": connections}, "typed")
    slaves = make_fmu_slaves(system, fmu_dir, {})
    for slave in slaves.values():
        slave.setup(0.0, {})
    master = Master(system, slaves, recorded_references(system))
    recorder = Recorder(out_dir / "results.csv", master.recorded_signals)
    outcome = master.run(n * STEP, recorder)
    recorder.close()
    for slave in slaves.values():
        slave.terminate()
    assert outcome.completed, outcome
    return outcome.wall_time_s / n


def time_floor(fmu_dir: Path, n: int, strings: bool) -> float:
    """The same FMI calls, raw ctypes on preallocated arrays, nothing recorded."""
    instances = []
    for name in ("FeedThrough", "Counter"):
        path = fmu_dir / f"{name}.fmu"
        md = read_model_description(str(path))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=name, instanceName=name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        instances.append((fmu, {v.name: v.valueReference for v in md.modelVariables}))
    (ft, fvr), (counter, cvr) = instances
    dll_ft, dll_c = ft.dll, counter.dll
    uint2 = ctypes.c_uint * 2
    c_int_vr, ft_int_vr = uint2(cvr["count"], 0), uint2(fvr["int_in"], 0)
    c_bool_vr, ft_bool_vr = uint2(cvr["odd"], 0), uint2(fvr["bool_in"], 0)
    c_text_vr, ft_text_vr = uint2(cvr["text"], 0), uint2(fvr["string_in"], 0)
    integer, boolean, text = (ctypes.c_int * 1)(), (ctypes.c_int * 1)(), (ctypes.c_char_p * 1)(b"")
    fc, cc = ft.component, counter.component
    start = time.perf_counter()
    for k in range(n):
        t = k * STEP
        dll_ft.fmi2SetInteger(fc, ft_int_vr, 1, integer)
        dll_ft.fmi2SetBoolean(fc, ft_bool_vr, 1, boolean)
        if strings:
            dll_ft.fmi2SetString(fc, ft_text_vr, 1, text)
        dll_ft.fmi2DoStep(fc, t, STEP, 1)
        dll_c.fmi2DoStep(cc, t, STEP, 1)
        dll_c.fmi2GetInteger(cc, c_int_vr, 1, integer)
        dll_c.fmi2GetBoolean(cc, c_bool_vr, 1, boolean)
        if strings:
            dll_c.fmi2GetString(cc, c_text_vr, 1, text)
            text[0] = text[0]  # the value outlives the next call, as the master's copy does
    elapsed = time.perf_counter() - start
    for fmu, _ in instances:
        fmu.terminate()
        fmu.freeInstance()
    return elapsed / n


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu_dir = tmp / "fmus"
        build_c_fmus(fmu_dir)
        figures = {key: [] for key in ("floor", "master", "floor_numbers", "master_numbers")}
        for _ in range(args.repeats):  # interleaved, best of each
            figures["floor"].append(time_floor(fmu_dir, args.steps, strings=True))
            figures["master"].append(time_ours(fmu_dir, args.steps, tmp, CONNECTIONS))
            figures["floor_numbers"].append(time_floor(fmu_dir, args.steps, strings=False))
            figures["master_numbers"].append(time_ours(fmu_dir, args.steps, tmp, CONNECTIONS[:2]))
    best = {key: min(values) * 1e6 for key, values in figures.items()}
    print(f"macro_steps = {args.steps}")
    print(f"floor_int_bool_string_us_per_step = {best['floor']:.2f}")
    print(f"master_int_bool_string_us_per_step = {best['master']:.2f}")
    print(f"master_int_bool_string_ratio_vs_floor = {best['master'] / best['floor']:.3f}")
    print(f"floor_int_bool_us_per_step = {best['floor_numbers']:.2f}")
    print(f"master_int_bool_us_per_step = {best['master_numbers']:.2f}")
    print(f"master_int_bool_ratio_vs_floor = {best['master_numbers'] / best['floor_numbers']:.3f}")


if __name__ == "__main__":
    main()
