"""Per-sample cost of the controllers, side by side with other checkouts (e.g. the code before
a change): the PD + FF cascade of the flagship `pdff-spring-gear`, and STR-PP.

Per checkout, each in its own process (its own code on PYTHONPATH, its own FMUs built from it):

- ``core_step_us``: one `PdFfPwmController.step` of the pure core (no FMI), replaying the
  angles and pressures the closed loop with `SpringGearArm` produced (the loop of
  ``benchmarks/peers.py``'s floor), so every checkout runs the same samples;
- ``floor_macro_step_us``: one macro step of that closed loop, controller and plant cores;
- ``fmu_step_us``: one step of the controller FMU (fmpy: setReal of the four measurements,
  doStep, getReal of the four duties) on the same inputs: the cost every host pays;
- ``strpp_core_step_us``, ``strpp_fmu_step_us``: the same for `StrPpController` (default
  parameters, covariance RLS) on a fixed sequence of reference and measured angles
  (those of ``benchmarks/str_pp_step.py``).

Times are CPU time of the worker process (on a shared machine the steadier figure); each
is the median over ``--repeats`` interleaved rounds of the best of `PASSES` passes (noise
only adds time). "Computed the same thing": the duties of every
sample are hashed, and each other checkout's hash is compared with this one's.

Run: .venv/bin/python benchmarks/controller_speed.py [--repeats 5] [--root OTHER_CHECKOUT ...]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "pdff-spring-gear"
FIGURES = ("core_step_us", "floor_macro_step_us", "fmu_step_us", "strpp_core_step_us", "strpp_fmu_step_us")
DIGESTS = ("core_duties", "fmu_duties", "strpp_core_voltages", "strpp_fmu_voltages")
FMUS = ("PdFfPwmController", "StrPpController")
STRPP_SAMPLES = 4000
PASSES = 5


# ---------------------------------------------------------------------- worker (own process)
def _closed_loop(system):
    """The floor loop: (measurements per sample, duties per sample, loop seconds)."""
    from fmus.pam_plant.spring_gear_arm import SpringGearArm
    from fmus.pd_ff_pwm.cascade import PdFfPwmController

    controller = PdFfPwmController(dict(system.components["controller"].parameters))
    arm = SpringGearArm(dict(system.components["plant"].parameters))
    h = system.components["plant"].step
    n = int(round(system.stop_time / h))
    y = arm.outputs().tolist()
    measurements, duties = [], []
    start = time.process_time()
    for k in range(n):
        measurements.append((y[0], y[1], y[4], y[5]))
        u = controller.step((y[0], y[1]), (y[4], y[5])).duties
        duties.append(tuple(float(d) for d in u))
        y = arm.step(k * h, h, u).tolist()
    loop = time.process_time() - start
    return measurements, duties, loop


def _core_replay(system, measurements) -> float:
    from fmus.pd_ff_pwm.cascade import PdFfPwmController

    controller = PdFfPwmController(dict(system.components["controller"].parameters))
    step = controller.step
    start = time.process_time()
    for theta1, theta2, p1, p2 in measurements:
        step((theta1, theta2), (p1, p2))
    return time.process_time() - start


def _fmu_replay(fmu: Path, strings: dict, inputs: list, outputs: list, samples, h: float):
    """Step one FMU through fmpy on `samples` (rows of `inputs` values): (seconds, outputs per step)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="controller")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs, outputs = [vr[n] for n in inputs], [vr[n] for n in outputs]
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    for key, value in strings.items():
        slave.setString([vr[key]], [value])
    slave.exitInitializationMode()
    results = []
    set_real, do_step, get_real = slave.setReal, slave.doStep, slave.getReal
    start = time.process_time()
    for k, values in enumerate(samples):
        set_real(inputs, values)
        do_step(k * h, h)
        results.append(tuple(get_real(outputs)))
    loop = time.process_time() - start
    slave.terminate()
    slave.freeInstance()
    return loop, results


def _strpp_samples():
    """(reference, measured) angles [deg] of `benchmarks/str_pp_step.py`."""
    import numpy as np

    k = np.arange(STRPP_SAMPLES)
    reference = 4.0 * np.sin(0.02 * k)
    measured = 2.0 * np.sin(0.021 * k) + 0.01 * np.random.default_rng(0).normal(size=STRPP_SAMPLES)
    return list(zip(reference.tolist(), measured.tolist()))


def _strpp_core(samples):
    from fmus.str_pp_controller.str_pp import StrPpController

    controller = StrPpController()
    step = controller.step
    voltages = []
    start = time.process_time()
    for w, y in samples:
        voltages.append(step(w, y))
    return time.process_time() - start, [(v,) for v in voltages]


def _digest(rows) -> str:
    digest = hashlib.sha256()
    for row in rows:
        digest.update(struct.pack(f"{len(row)}d", *row))
    return digest.hexdigest()[:16]


def run_worker(fmu_dir: Path) -> None:
    import math

    from orchestrator.cosim.system import load_scenario

    system = load_scenario(SCENARIO)
    controller = system.components["controller"]
    assert dict(controller.parameters) == {"parameter_set": "tuned"}
    loops = [_closed_loop(system) for _ in range(PASSES)]
    measurements, duties, _ = loops[0]
    n = len(measurements)
    fmu_runs = [_fmu_replay(fmu_dir / "PdFfPwmController.fmu", dict(controller.parameters),
                            ["joint1_angle", "joint2_angle", "pam1_pressure", "pam2_pressure"],
                            ["pam1_inlet_duty", "pam1_exhaust_duty", "pam2_inlet_duty", "pam2_exhaust_duty"],
                            measurements, controller.step) for _ in range(PASSES)]
    strpp = _strpp_samples()
    strpp_core = [_strpp_core(strpp) for _ in range(PASSES)]
    strpp_radians = [(math.radians(w), math.radians(y)) for w, y in strpp]
    strpp_fmu = [_fmu_replay(fmu_dir / "StrPpController.fmu", {}, ["reference_angle", "measured_angle"],
                             ["valve_voltage"], strpp_radians, 0.01) for _ in range(PASSES)]
    result = {
        "core_step_us": min(_core_replay(system, measurements) for _ in range(PASSES)) / n * 1e6,
        "floor_macro_step_us": min(loop for _, _, loop in loops) / n * 1e6,
        "fmu_step_us": min(loop for loop, _ in fmu_runs) / n * 1e6,
        "strpp_core_step_us": min(loop for loop, _ in strpp_core) / STRPP_SAMPLES * 1e6,
        "strpp_fmu_step_us": min(loop for loop, _ in strpp_fmu) / STRPP_SAMPLES * 1e6,
        "core_duties": _digest(duties),
        "fmu_duties": _digest(fmu_runs[0][1]),
        "strpp_core_voltages": _digest(strpp_core[0][1]),
        "strpp_fmu_voltages": _digest(strpp_fmu[0][1]),
    }
    print(json.dumps(result))


# ---------------------------------------------------------------------- driver
def _env(root: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root)
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # leave the other checkout as it is
    return env


def prepare(root: Path, folder: Path) -> Path:
    """Build the controller FMUs from `root`'s code into `folder`."""
    code = ("from pathlib import Path; from orchestrator.interop.fmu_build import build_all; "
            f"build_all(Path({str(folder)!r}), names={list(FMUS)!r})")
    subprocess.run([sys.executable, "-c", code], cwd=root, env=_env(root), check=True, capture_output=True)
    return folder


def measure(root: Path, fmu_dir: Path) -> dict:
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "controller_speed.py"), "--worker", str(fmu_dir)],
                         cwd=root, env=_env(root), capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"worker in {root}: exit {run.returncode}: {run.stderr.strip()[-800:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--root", type=Path, action="append", default=[],
                        help="another checkout to measure beside this one (its own code and FMUs)")
    parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        run_worker(args.worker)
        return 0
    roots = [ROOT] + [r.resolve() for r in args.root]
    labels = {root: ("this" if root == ROOT else root.name.replace("-", "_")) for root in roots}
    samples = {root: [] for root in roots}
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dirs = {root: prepare(root, Path(tmp) / f"checkout{i}") for i, root in enumerate(roots)}
        for _ in range(args.repeats):  # interleaved: every checkout once per round
            for root in roots:
                samples[root].append(measure(root, fmu_dirs[root]))
    print(f"scenario = {SCENARIO}")
    print(f"repeats = {args.repeats}")
    print(f"machine = {os.uname().machine} {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    median = {(root, f): statistics.median(r[f] for r in samples[root]) for root in roots for f in FIGURES}
    for root in roots:
        for figure in FIGURES:
            print(f"{labels[root]}_{figure} = {median[(root, figure)]:.2f}")
    for root in roots[1:]:
        for figure in FIGURES:
            print(f"{figure}_ratio_{labels[root]}_over_this = {median[(root, figure)] / median[(ROOT, figure)]:.2f}")
        for kind in DIGESTS:
            same = samples[root][0][kind] == samples[ROOT][0][kind]
            print(f"{kind}_identical_{labels[root]}_and_this = {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
