"""The rig emulator as a program: ``python -m orchestrator.hil.rig_emulator --plant PLANT``
(also the CLI verb ``pamcosim rig-emulator``). See `orchestrator.hil.rig` for what it does,
its stdout (the device) and its stderr events."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import tomllib
from typing import Sequence

from orchestrator.cosim.pacing import use_realtime_scheduling
from orchestrator.hil.faults import FaultSpec
from orchestrator.hil.link import open_link
from orchestrator.hil.rig import PLANTS, RigEmulator, load_plant


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The rig-emulator options (added to `parser` if given, e.g. a CLI subparser)."""
    parser = parser or argparse.ArgumentParser(
        prog="pamcosim rig-emulator", description="Rig emulator: serves a plant core in real time over the HIL protocol."
    )
    parser.add_argument(
        "--plant",
        required=True,
        help=f"plant to serve: {' | '.join(PLANTS)} | MODULE:FACTORY (a PlantAdapter factory)",
    )
    parser.add_argument(
        "--set", dest="plant_parameters", action="append", default=[], metavar="NAME=VALUE",
        help="a parameter of the plant core (repeatable); VALUE in TOML syntax (2, 0.5, true)",
    )
    parser.add_argument(
        "--port", default="pty", help="'pty' (default) or socket://HOST:PORT (PORT 0: any free)"
    )
    parser.add_argument("--tick", type=float, default=0.005, help="control loop period [s]")
    parser.add_argument(
        "--watchdog-periods", type=int, default=4,
        help="safe state after this many master periods without a valid COMMAND (default 4)",
    )
    parser.add_argument(
        "--latency", type=float, default=0.0, help="added to every frame the rig sends [ms]"
    )
    parser.add_argument(
        "--pre-positioned", action="store_true",
        help="hold the plant at its initial state until the first COMMAND (a rig set up by its operator)",
    )
    parser.add_argument(
        "--boot-time", type=float, default=0.0,
        help="the rig ignores the line this long after start and after a reset [s]",
    )
    parser.add_argument(
        "--fault", type=_fault_argument, action="append", default=[],
        help="inject a fault (repeatable): drop:rate=R[,dir=rx|tx|both] |"
        " corrupt:rate=R[,dir=rx|tx|both] | delay:rate=R,ms=D | stall:after=T[,for=D] |"
        " disconnect:after=T | reset:after=T (T, D in s from the first session)",
    )
    parser.add_argument("--seed", type=int, default=None, help="seed of the fault injector")
    parser.add_argument(
        "--rt-priority", type=int, default=0,
        help="run under SCHED_FIFO with this priority (1-99; needs the privilege)",
    )
    return parser


def _fault_argument(text: str) -> FaultSpec:
    try:
        return FaultSpec.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def parse_assignments(assignments: Sequence[str]) -> dict:
    parameters = {}
    for assignment in assignments:
        name, separator, text = assignment.partition("=")
        if not separator or not name.strip():
            raise ValueError(f"--set {assignment!r}: expected NAME=VALUE")
        try:
            parameters[name.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            parameters[name.strip()] = text.strip()
    return parameters


def main(argv: Sequence[str] | None = None) -> int:
    """Serve a plant until SIGINT/SIGTERM; print the device on the first stdout line."""
    return run(build_parser().parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Run with parsed options (see `build_parser`); returns the exit status."""
    try:
        plant = load_plant(args.plant, parse_assignments(args.plant_parameters))
        link = open_link(args.port)
        emulator = RigEmulator(
            plant,
            link,
            tick_s=args.tick,
            watchdog_periods=args.watchdog_periods,
            latency_s=args.latency * 1e-3,
            boot_s=args.boot_time,
            pre_positioned=args.pre_positioned,
            faults=args.fault,
            seed=args.seed,
        )
    except (ValueError, OSError) as error:
        print(f"rig-emulator: {error}", file=sys.stderr)
        return 2
    if args.rt_priority:
        refused = use_realtime_scheduling(args.rt_priority)
        if refused:
            print(f"rig-emulator: {refused}", file=sys.stderr)
            return 2
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    print(link.device, flush=True)
    emulator.report(
        "ready", device=link.device, plant=args.plant, schema_hash=f"0x{emulator.schema.hash:08X}"
    )
    try:
        emulator.serve(stop)
    finally:
        emulator.report("stats", **emulator.statistics())
        link.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
