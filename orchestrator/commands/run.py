"""`pamcosim run [SCENARIO]`: run a scenario, write results.csv, summary.json and plots."""
from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from orchestrator.paths import component_fmu_path, fmu_dir
from orchestrator.system import parse_value

#: the scenario `pamcosim run` and `make run` use when none is named
DEFAULT_SCENARIO = "pdff-spring-gear"


def add_parser(sub):
    p = sub.add_parser("run", help="run a scenario (default: %s)" % DEFAULT_SCENARIO)
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name, .toml or .ssp file")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/SCENARIO)")
    p.add_argument("--stop-time", type=float, default=None, help="override the stop time [s]")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                   help="override a parameter (repeatable); VALUE is a TOML value (1, 0.5, true, \"text\")")
    p.add_argument("--params", type=Path, action="append", default=[], metavar="FILE",
                   help="TOML file of [INSTANCE] tables of parameters (e.g. from `pamcosim identify --emit`)")
    p.add_argument("--fmu-dir", type=Path, default=None, help="where the FMUs are (default: build/fmus)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--real-time", action="store_true", help="pace every macro step to the wall clock")
    p.add_argument("--plant-port", default=None, metavar="PORT",
                   help="replace the plant FMU by a HIL rig on PORT (a serial device or a pyserial URL such as "
                        "socket://host:port); implies --real-time")
    p.add_argument("--plant-instance", default="plant", metavar="NAME",
                   help="the component the rig replaces (default: plant)")
    p.add_argument("--handshake-timeout", type=float, default=5.0,
                   help="seconds to wait for the rig's HELLO after opening the port (boards that reset on open)")
    add_rt_priority_option(p)
    p.set_defaults(handler=run)


def add_rt_priority_option(p) -> None:
    p.add_argument("--rt-priority", type=int, default=0, metavar="P",
                   help="run the paced loop under SCHED_FIFO priority P (1-99; needs root or CAP_SYS_NICE)")


def check_rt_priority(priority: int, paced: bool) -> None:
    """Refuse --rt-priority without a paced run, or when the OS would refuse it (before any rig is touched)."""
    from orchestrator.cli import CliError
    from orchestrator.realtime import RealTimeSchedulingRefused, realtime_scheduling

    if not priority:
        return
    if not paced:
        raise CliError("--rt-priority needs a paced run: give --real-time or --plant-port")
    try:
        with realtime_scheduling(priority):
            pass
    except RealTimeSchedulingRefused as error:
        raise CliError(f"--rt-priority {priority}: {error}") from None


def read_overrides(assignments, param_files) -> dict:
    """``--params`` files then ``--set`` assignments, as ``{"INSTANCE.PARAM": value}`` in order."""
    from orchestrator.cli import CliError

    overrides = {}
    for file in param_files:
        if not file.is_file():
            raise CliError(f"--params: file not found: {file}")
        try:
            tables = tomllib.loads(file.read_text())
        except tomllib.TOMLDecodeError as error:
            raise CliError(f"--params {file}: malformed TOML: {error}") from None
        for instance, table in tables.items():
            if not isinstance(table, dict):
                raise CliError(f"--params {file}: {instance!r} must be a table [INSTANCE]")
            for name, value in table.items():
                overrides[f"{instance}.{name}"] = value
    for assignment in assignments:
        target, sep, text = assignment.partition("=")
        if not sep or "." not in target:
            raise CliError(f"--set {assignment!r}: expected INSTANCE.PARAM=VALUE")
        overrides[target.strip()] = parse_value(text.strip())
    return overrides


def apply_overrides(system, assignments, param_files) -> None:
    from orchestrator.cli import CliError
    from orchestrator.system import ScenarioError

    try:
        for target, value in read_overrides(assignments, param_files).items():
            system.set_parameter(target, value)
    except ScenarioError as error:
        raise CliError(str(error)) from None


class ProgressBar:
    """A one-line progress bar on stderr (shown by the master only for runs longer than 1 s)."""

    def __init__(self, stream=None, width=30):
        # sys.stderr looked up now, not at import: a host (pytest's capture) may have replaced it since
        self.stream = stream if stream is not None else sys.stderr
        self.width, self.shown = width, False

    def __call__(self, t, stop):
        done = min(1.0, t / stop) if stop > 0 else 1.0
        filled = int(done * self.width)
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {t:7.2f}/{stop:.2f} s")
        self.stream.flush()
        self.shown = True

    def close(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def print_summary(summary: dict, out_dir: Path) -> None:
    from orchestrator.runner import scalar_metrics

    print(f"scenario: {summary['scenario']}  status: {summary['status']}")
    print(f"simulated {summary['end_time_s']:.3f} s in {summary['wall_time_s']:.3f} s wall "
          f"(real-time factor {summary['real_time_factor']:.1f})" if isinstance(summary['real_time_factor'], float)
          else f"simulated {summary['end_time_s']:.3f} s")
    lines: dict = {}
    for column, value in scalar_metrics(summary).items():
        entry, _, key = column.rpartition(".")
        lines.setdefault(entry, []).append(f"{key} = {value:.4g}")
    for entry, numbers in lines.items():
        print(f"  {entry}: {', '.join(numbers)}")
    print(f"results: {out_dir / 'results.csv'}, {out_dir / 'summary.json'}")


def hil_plant(system, instance: str, port: str, fmus: Path, handshake_timeout: float):
    """A `HilSlave` on `port` that must carry exactly the signals of `instance`'s plant FMU."""
    from orchestrator.cli import CliError
    from orchestrator.hil.schema import Schema
    from orchestrator.hil.slave import HilSlave

    if instance not in system.components:
        raise CliError(f"--plant-instance {instance!r}: no such component "
                       f"(components: {', '.join(sorted(system.components))})")
    component = system.components[instance]
    fmu = component_fmu_path(component.fmu, fmus)
    if not fmu.is_file():
        raise CliError(f"FMU not found: {fmu} (run `pamcosim build`; the rig's schema is checked against it)")
    if component.parameters:
        print(f"note: the rig has its own parameters; the scenario's {instance} parameters "
              f"({', '.join(sorted(component.parameters))}) are not applied", file=sys.stderr)
    return HilSlave(port, Schema.from_model_description(fmu), name=instance, step_size=component.step,
                    handshake_timeout=handshake_timeout)


def run(args) -> int:
    from orchestrator.cli import CliError
    from orchestrator.realtime import RealTimeSchedulingRefused
    from orchestrator.runner import run_system
    from orchestrator.slave import SlaveError
    from orchestrator.system import ScenarioError, load_scenario

    from orchestrator.ssp import read_ssp, remove_extraction

    try:
        system = read_ssp(Path(args.scenario)) if args.scenario.endswith(".ssp") else load_scenario(args.scenario)
    except ScenarioError as error:
        raise CliError(str(error)) from None
    apply_overrides(system, args.assignments, args.params)
    if args.stop_time is not None and not args.stop_time > 0:
        raise CliError(f"--stop-time must be > 0 s, got {args.stop_time}")
    check_rt_priority(args.rt_priority, paced=args.real_time or bool(args.plant_port))
    out_dir = args.out or Path("runs") / system.name
    fmus = args.fmu_dir or fmu_dir()
    replace = {}
    bar = ProgressBar()
    try:
        if args.plant_port:
            replace[args.plant_instance] = hil_plant(system, args.plant_instance, args.plant_port, fmus,
                                                     args.handshake_timeout)
        result = run_system(system, out_dir, fmus, stop_time=args.stop_time, replace=replace,
                            real_time=args.real_time, rt_priority=args.rt_priority, progress=bar,
                            plot=not args.no_plots)
    except (ScenarioError, SlaveError, RealTimeSchedulingRefused) as error:
        raise CliError(str(error)) from None
    finally:
        bar.close()
        remove_extraction(system)
    print_summary(result.summary, out_dir)
    for figure in result.figures:
        print(f"plot: {figure}")
    return 0 if result.completed else 1
