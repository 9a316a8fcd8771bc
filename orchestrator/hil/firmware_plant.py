"""Firmware in the loop: the host build of the rig firmware, its pins served by a plant core.

``python -m orchestrator.hil.firmware_plant --firmware build/firmware/spring-gear/pamrig-host
--plant spring-gear [--set NAME=VALUE]... [--pre-positioned] [firmware options]`` starts the
C firmware (firmware/host/host_main.c) with one end of a SOCK_SEQPACKET socket as its
pins, and serves those pins from the same plant adapters as the rig emulator
(`orchestrator.hil.plant_adapters`): the physics stays in Python, in one place. The first
line of stdout is the firmware's pseudo-terminal, for ``pamcosim run ... --plant-port``.

Who owns the clock: the firmware, as on a board. It runs its control tick on absolute
CLOCK_MONOTONIC deadlines; at tick k it writes its output pins (valve levels, run lamp) and
this process advances the plant by exactly one tick under them and hands back the sensor
counts the firmware reads at tick k + 1. So plant time is the firmware's tick count times
its tick, and the plant runs in real time because the firmware's ticks do.

The pins carry what a board's pins carry: ADC and encoder counts (this side turns the
plant's SI outputs into counts with the calibration the firmware announces in its pin
hello, so the firmware's own conversion is exercised), and for on/off valves the duty the
firmware's PWM latched at the period start, from which the plant core generates the valve
waveform and its switching delays (its ``pwm_period`` must equal the firmware's, checked).
With ``--pre-positioned`` the plant holds its initial state until the run lamp first lights
(the first COMMAND of a session), as a rig its operator has set up.

Events go to stderr as JSON lines (the firmware's own, and ``plant_held``, ``released``,
``stats`` from here).
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
from typing import Sequence

from orchestrator.hil.rig import load_plant
from orchestrator.hil.rig_emulator import parse_assignments
from orchestrator.cosim.pacing import use_realtime_scheduling

PIN_PROTOCOL_VERSION = 1
HELLO_TAG, OUTPUTS_TAG, SAMPLE_TAG = 0x48, 0x4F, 0x53
SENSOR_LINEAR, SENSOR_RATE = 0, 1
ACTUATOR_VOLTAGE, ACTUATOR_PWM_DUTY = 0, 1
#: firmware/host/pins.h, packed little-endian
HELLO_HEAD = struct.Struct("<BHIIIBB")
PIN_SENSOR = struct.Struct("<Bffii")


class PinError(RuntimeError):
    """The firmware and the plant disagree (schema, PWM period) or the pin channel broke."""


class PinServer:
    """The plant side of the pin channel (firmware/host/pins.h).

    Parameters
    ----------
    plant : PlantAdapter
        The plant core behind the pins (`orchestrator.hil.rig_emulator.PlantAdapter`).
    pins : socket.socket
        This end of the SOCK_SEQPACKET pair.
    pre_positioned : bool
        Hold the plant at its initial state until the run lamp first lights.
    events : callable, optional
        Called with a dict for every event (default: one JSON line on stderr).

    Raises
    ------
    PinError
        If the firmware's pin hello does not fit the plant (schema hash, PWM period).
    """

    def __init__(self, plant, pins: socket.socket, *, pre_positioned: bool = False, events=None) -> None:
        self.plant = plant
        self.pins = pins
        self.held = pre_positioned
        self.steps = 0
        self.report = events or (lambda event: print(json.dumps(event), file=sys.stderr, flush=True))
        self._hello()

    def _hello(self) -> None:
        data = self.pins.recv(4096)
        if len(data) < HELLO_HEAD.size or data[0] != HELLO_TAG:
            raise PinError(f"expected the firmware's pin hello, got {len(data)} bytes")
        _, version, tick_us, pwm_period_us, schema_hash, n_in, n_out = HELLO_HEAD.unpack_from(data)
        if version != PIN_PROTOCOL_VERSION:
            raise PinError(f"pin protocol version {version}, this side speaks {PIN_PROTOCOL_VERSION}")
        schema = self.plant.schema
        if schema_hash != schema.hash:
            raise PinError(
                f"the firmware is built for schema 0x{schema_hash:08X}, the plant has 0x{schema.hash:08X} "
                f"({len(schema.inputs)} inputs, {len(schema.outputs)} outputs): build it with the plant's ARM"
            )
        expected = HELLO_HEAD.size + n_in + n_out * PIN_SENSOR.size
        if len(data) != expected:
            raise PinError(f"pin hello of {len(data)} bytes, its counts say {expected}")
        self.tick_s = tick_us * 1e-6
        self.actuator_kinds = tuple(data[HELLO_HEAD.size:HELLO_HEAD.size + n_in])
        self.sensors = [PIN_SENSOR.unpack_from(data, HELLO_HEAD.size + n_in + k * PIN_SENSOR.size)
                        for k in range(n_out)]
        if ACTUATOR_PWM_DUTY in self.actuator_kinds:
            plant_period = getattr(getattr(self.plant, "core", None), "parameters", {}).get("pwm_period")
            if plant_period is not None and round(plant_period * 1e6) != pwm_period_us:
                raise PinError(f"the firmware's valve PWM period is {pwm_period_us} us, the plant core's "
                               f"pwm_period {plant_period * 1e6:.0f} us")
        self._outputs_layout = struct.Struct(f"<BIB{n_in}f")
        self._sample_layout = struct.Struct(f"<BI{n_out}i")
        # pay first-call costs (JIT compilation) before the firmware's clock runs
        self.plant.reset()
        self.plant.step(self.tick_s, self.plant.safe_inputs)
        self.outputs = tuple(self.plant.reset())
        self._send_sample(0)

    def counts(self, outputs: Sequence[float]) -> list[int]:
        """The sensor pins' counts for the plant's SI `outputs` (0 on rate outputs)."""
        counts = []
        for value, (kind, scale, offset, _, _) in zip(outputs, self.sensors):
            if kind != SENSOR_LINEAR or not math.isfinite(value):
                counts.append(0)
                continue
            counts.append(max(-(1 << 31), min((1 << 31) - 1, round((value - offset) / scale))))
        return counts

    def _send_sample(self, tick: int) -> None:
        self.pins.send(self._sample_layout.pack(SAMPLE_TAG, tick, *self.counts(self.outputs)))

    def serve(self) -> None:
        """Answer the firmware's output pins tick by tick until it closes the channel."""
        # a full garbage collection with numba loaded takes about 50 ms, ten ticks: keep
        # the objects alive now out of its view (as `RealTimePacer` does for the master)
        gc.collect()
        gc.freeze()
        while True:
            try:
                data = self.pins.recv(4096)
            except ConnectionResetError:
                return  # the firmware exited
            if not data:
                return
            if len(data) != self._outputs_layout.size or data[0] != OUTPUTS_TAG:
                raise PinError(f"expected output pins of {self._outputs_layout.size} bytes, got {len(data)}")
            _, tick, run_lamp, *levels = self._outputs_layout.unpack(data)
            if self.held and run_lamp:
                self.held = False
                self.report({"event": "released", "tick": tick})
            if not self.held:
                self.outputs = tuple(self.plant.step(self.tick_s, levels))
                self.steps += 1
            self._send_sample(tick + 1)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m orchestrator.hil.firmware_plant",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--firmware", required=True, help="the host build (make -C firmware host ARM=...)")
    parser.add_argument("--plant", required=True, help="rig emulator plant name (spring-gear, antagonistic)")
    parser.add_argument("--set", dest="plant_parameters", action="append", default=[], metavar="NAME=VALUE",
                        help="a parameter of the plant core (repeatable)")
    parser.add_argument("--pre-positioned", action="store_true",
                        help="hold the plant at its initial state until the firmware's run lamp lights")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="SCHED_FIFO priority of the firmware and of this process (needs the privilege)")
    parser.add_argument("firmware_options", nargs="*", metavar="-- FIRMWARE OPTION",
                        help="passed to the firmware after '--': --tick-us N --watchdog-periods N "
                        "--drop R --corrupt R --fault-dir rx|tx|both --stall-after S --stall-for S --seed N")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        plant = load_plant(args.plant, parse_assignments(args.plant_parameters))
    except ValueError as error:
        print(f"firmware_plant: {error}", file=sys.stderr)
        return 2
    if args.rt_priority:
        refused = use_realtime_scheduling(args.rt_priority)
        if refused:
            print(f"firmware_plant: {refused}", file=sys.stderr)
            return 2
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    command = [args.firmware, "--pins", str(theirs.fileno()), *args.firmware_options]
    if args.rt_priority:
        command += ["--rt-priority", str(args.rt_priority)]
    try:
        firmware = subprocess.Popen(command, pass_fds=[theirs.fileno()], stdout=subprocess.PIPE, text=True)
    except OSError as error:
        print(f"firmware_plant: cannot start the firmware {args.firmware}: {error}", file=sys.stderr)
        return 2
    theirs.close()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: firmware.send_signal(signal.SIGTERM))
    try:
        server = PinServer(plant, ours, pre_positioned=args.pre_positioned)
    except (PinError, OSError) as error:
        print(f"firmware_plant: {error}", file=sys.stderr)
        ours.close()  # the firmware waits on the pins: closing them ends it
        firmware.terminate()
        firmware.wait(timeout=10)
        return 2
    device = firmware.stdout.readline().strip()
    print(device, flush=True)
    if server.held:
        server.report({"event": "plant_held", "until": "the run lamp (first COMMAND)"})
    failure = None
    try:
        server.serve()  # returns when the firmware exits and its end of the pins closes
    except (PinError, OSError) as error:
        failure = error
        firmware.terminate()
    status = firmware.wait()
    ours.close()
    server.report({"event": "stats", "plant_steps": server.steps, "firmware_status": status})
    if failure is not None:
        print(f"firmware_plant: {failure}", file=sys.stderr)
        return 1
    return 0 if status in (0, -signal.SIGTERM) else 1


if __name__ == "__main__":
    sys.exit(main())
