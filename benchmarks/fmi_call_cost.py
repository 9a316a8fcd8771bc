"""What one FMI call costs through our FMU binary and through pythonfmu's binary alone.

Every pam-cosim FMU's Linux binary is our C layer (fmus/binary/pamcosim_fmi2.c) in front of
pythonfmu's, which travels beside it as ``<model>.pythonfmu.so``; fmpy can load either (the
model identifier picks the file). This loads each FMU both ways in one process and times,
interleaved round by round, the raw ctypes calls a master makes every step: fmi2SetReal of
every Real input, fmi2GetReal of every Real output, fmi2GetInteger/Boolean/String of every
variable of those types (what libcosim's observer reads each step) and fmi2DoStep with the
inputs held. Figures are the fastest round (on a shared machine the least disturbed one), in
microseconds per call, and the ratio pythonfmu alone / ours (above 1: ours is cheaper).

Run: .venv/bin/python benchmarks/fmi_call_cost.py [--fmu-dir build/fmus] [--rounds 7] [--calls 2000]
"""
from __future__ import annotations

import argparse
import ctypes
import shutil
import sys
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmus.catalog import CATALOG  # noqa: E402

C_TYPES = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int, "String": ctypes.c_char_p}


def loaded(fmu: Path, md, identifier: str):
    folder = extract(str(fmu))
    instance = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=identifier, instanceName="cost")
    instance.instantiate(loggingOn=False)
    instance.setupExperiment(startTime=0.0)
    instance.enterInitializationMode()
    instance.exitInitializationMode()
    return instance, folder


def calls(instance, md):
    """name -> a function making that raw call once (the arguments prepared beforehand)."""
    dll, component = instance.dll, instance.component
    variables = md.modelVariables

    def references(selected):
        return (ctypes.c_uint * max(len(selected), 1))(*[v.valueReference for v in selected]), len(selected)

    made = {}
    inputs = [v for v in variables if v.causality == "input" and v.type == "Real"]
    if inputs:
        vr, n = references(inputs)
        values = (ctypes.c_double * n)(*[float(v.start or 0.0) for v in inputs])
        made["set_real_inputs"] = lambda: dll.fmi2SetReal(component, vr, n, values)
    outputs = [v for v in variables if v.causality == "output" and v.type == "Real"]
    if outputs:
        vr_out, n_out = references(outputs)
        out = (ctypes.c_double * n_out)()
        made["get_real_outputs"] = lambda: dll.fmi2GetReal(component, vr_out, n_out, out)
    for kind in ("Integer", "Boolean", "String"):
        selected = [v for v in variables if v.type == kind]
        if selected:
            vr_k, n_k = references(selected)
            buffer = (C_TYPES[kind] * n_k)()
            function = getattr(dll, f"fmi2Get{kind}")
            made[f"get_{kind.lower()}_all"] = (lambda f=function, v=vr_k, n=n_k, b=buffer: f(component, v, n, b))
    step = float(md.defaultExperiment.stepSize) if md.defaultExperiment and md.defaultExperiment.stepSize else 0.005
    clock = [0.0]

    def do_step():
        dll.fmi2DoStep(component, clock[0], step, 1)
        clock[0] += step

    made["do_step"] = do_step
    return made


def per_call_us(function, count: int) -> float:
    start = time.perf_counter()
    for _ in range(count):
        function()
    return (time.perf_counter() - start) / count * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=5000)
    args = parser.parse_args(argv)
    for source in CATALOG:
        model = source.model_name
        fmu = args.fmu_dir / f"{model}.fmu"
        md = read_model_description(str(fmu))
        hosts = {}
        for label, identifier in (("ours", model), ("pythonfmu", model + ".pythonfmu")):
            instance, folder = loaded(fmu, md, identifier)
            hosts[label] = (instance, folder, calls(instance, md))
        samples = {(label, name): [] for label, (_, _, made) in hosts.items() for name in made}
        for _ in range(args.rounds):
            for label, (_, _, made) in hosts.items():
                for name, function in made.items():
                    samples[(label, name)].append(per_call_us(function, args.calls))
        for name in hosts["ours"][2]:
            ours = min(samples[("ours", name)])
            alone = min(samples[("pythonfmu", name)])
            print(f"{model}_{name}_us_ours = {ours:.2f}")
            print(f"{model}_{name}_us_pythonfmu_alone = {alone:.2f}")
            print(f"{model}_{name}_cost_ratio_pythonfmu_alone_over_ours = {alone / ours:.2f}")
        for instance, folder, _ in hosts.values():
            instance.terminate()
            instance.freeInstance()
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
