"""HIL headroom of the flagship: the share of the 5 ms period the master spends on the
controller FMU per step when the plant is a rig (`pdff-spring-gear --plant-port`).

In a HIL run the master steps the controller FMU through `FmuSlave.stepper` and then does
one COMMAND/TELEMETRY exchange with the rig (`benchmarks/hil_timing.py` measures that
exchange); the rest of the period is waiting. Here the rig is the plant core in-process
(no FMI, untimed), so the figure is the controller FMU's cost alone: set inputs, doStep,
get outputs, per macro step, as wall and CPU time, and its share of the period.

Run: .venv/bin/python benchmarks/hil_headroom.py [--fmu-dir DIR]  (default: build FMUs into
a temporary folder from this checkout; PYTHONPATH=OTHER_CHECKOUT with its own FMUs measures
another checkout)
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.append(str(ROOT))

from fmus.pam_plant.spring_gear_arm import SpringGearArm  # noqa: E402
from orchestrator.cosim.fmu_slave import FmuSlave  # noqa: E402
from orchestrator.cosim.system import load_scenario  # noqa: E402

INPUTS = ["joint1_angle", "joint2_angle", "pam1_pressure", "pam2_pressure"]
OUTPUTS = ["pam1_inlet_duty", "pam1_exhaust_duty", "pam2_inlet_duty", "pam2_exhaust_duty"]


def one_run(fmu_dir: Path) -> tuple[float, float]:
    system = load_scenario("pdff-spring-gear")
    h = system.components["controller"].step
    n = int(round(system.stop_time / h))
    slave = FmuSlave("controller", fmu_dir / "PdFfPwmController.fmu", h, INPUTS, OUTPUTS)
    slave.setup(0.0, dict(system.components["controller"].parameters))
    arm = SpringGearArm(dict(system.components["plant"].parameters))
    measured, duties = np.zeros(4), np.zeros(4)
    step = slave.stepper(measured, np.arange(4), duties)
    wall = cpu = 0.0
    y = arm.outputs()
    for k in range(n):
        measured[:] = (y[0], y[1], y[4], y[5])
        w0, c0 = time.perf_counter(), time.thread_time()
        step(k * h, h)
        wall += time.perf_counter() - w0
        cpu += time.thread_time() - c0
        y = arm.step(k * h, h, duties)
    slave.terminate()
    return wall / n, cpu / n


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            from orchestrator.interop.fmu_build import build_all
            fmu_dir = Path(tmp) / "fmus"
            build_all(fmu_dir, names=["PdFfPwmController"])
        runs = [one_run(fmu_dir) for _ in range(args.repeats)]
    wall, cpu = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
    period = 0.005
    print(f"controller_fmu_step_wall_us = {wall * 1e6:.1f}")
    print(f"controller_fmu_step_cpu_us = {cpu * 1e6:.1f}")
    print(f"hil_period_share_wall_pct = {100 * wall / period:.2f}")
    print(f"hil_period_share_cpu_pct = {100 * cpu / period:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
