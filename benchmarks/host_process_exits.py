"""Process exits through every host: fresh processes that load our FMUs, simulate, and exit
normally (no ``os._exit``/``_exit``), counting those that die of a signal at exit.

Hosts (each process runs the flagship `pdff-spring-gear` export for 0.5 s, or the link model
for 200 steps in the C host):

- ``ours``: our master (`run_system` on the SSP export) in a Python process;
- ``libcosim``: OSP libcosim (libcosimpy) in a Python process;
- ``ecospy``: Ecos through its Python interface;
- ``ecos_cli``: Ecos's command-line tool (``ecos simulate``), a C++ program: the environment
  is only what `pamcosim host-env` prints;
- ``c_host``: ``tests/c_host/fmu_host.c`` returning from ``main`` (``normal-exit``), also
  with the `host-env` environment.

Prints ``<host>_processes``, ``<host>_process_aborts`` (killed by a signal: SIGABRT,
SIGSEGV...), ``<host>_process_failures`` (other non-zero exits), ``<host>_seconds_per_process``
and, as comments, how many died of which signal, with the last line they wrote to stderr.

Run: .venv/bin/python benchmarks/host_process_exits.py [--processes 50] [--host NAME ...] [--jobs 2]
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fmpy  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402

from orchestrator.interop.fmu_build import build_all  # noqa: E402
from orchestrator.interop.host_env import host_environment  # noqa: E402
from orchestrator.interop.ssp import export_ssp, parameter_set_name  # noqa: E402
from orchestrator.cosim.system import load_scenario  # noqa: E402

SCENARIO = "pdff-spring-gear"
STOP_TIME = 0.5  # s
HOSTS = ("ours", "libcosim", "ecospy", "ecos_cli", "c_host")

OURS = """
import sys, tempfile
from pathlib import Path
from orchestrator.cosim.runner import run_system
from orchestrator.interop.ssp import read_ssp, remove_extraction
system = read_ssp(sys.argv[1])
try:
    with tempfile.TemporaryDirectory(dir=sys.argv[2]) as out:
        result = run_system(system, Path(out), Path(sys.argv[3]), stop_time=float(sys.argv[4]), plot=False)
finally:
    remove_extraction(system)
sys.exit(0 if result.completed else 1)
"""

THEIRS = """
import sys
from pathlib import Path
from orchestrator.interop.crosscheck import run_ecos, run_libcosim, single_step
from orchestrator.cosim.runner import recorded_references
from orchestrator.interop.ssp import read_ssp, remove_extraction
ssp, stop_time = Path(sys.argv[2]), float(sys.argv[3])
system = read_ssp(ssp)
remove_extraction(system)  # only its structure is needed: the master reads the archive itself
run = {"libcosim": run_libcosim, "ecospy": run_ecos}[sys.argv[1]]
values = run(ssp, system, recorded_references(system), stop_time)  # reference -> one value per macro step
steps = round(stop_time / single_step(system, sys.argv[1]))
sys.exit(0 if values and all(len(column) == steps for column in values.values()) else 1)
"""


def ecos_cli(folder: Path) -> Path | None:
    """An executable copy of the ``ecos`` tool shipped in ecospy's wheel (installed without
    the executable bit), or None without ecospy."""
    try:
        import importlib.util

        spec = importlib.util.find_spec("ecospy")
    except ImportError:
        spec = None
    if spec is None:
        return None
    shipped = Path(spec.origin).parent / "binaries" / "ecos"
    if not shipped.is_file():
        return None
    tool = folder / "ecos"
    shutil.copy(shipped, tool)
    tool.chmod(tool.stat().st_mode | stat.S_IXUSR)
    return tool


def c_host(folder: Path) -> Path | None:
    if shutil.which("cc") is None:
        return None
    host = folder / "fmu_host"
    subprocess.run(["cc", "-O1", "-o", str(host), str(ROOT / "tests" / "c_host" / "fmu_host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"], check=True)
    return host


def commands(folder: Path, fmu_dir: Path) -> dict:
    """host name -> (argv, environment, working folder) of one process."""
    system = load_scenario(SCENARIO)
    ssp = export_ssp(system, folder / f"{SCENARIO}.ssp", fmu_dir)
    python_env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    python_env["PYTHONPATH"] = str(ROOT)
    native_env = {k: v for k, v in python_env.items() if k != "PYTHONPATH"} | host_environment()
    found = {
        "ours": ([sys.executable, "-c", OURS, str(ssp), str(folder), str(fmu_dir), str(STOP_TIME)],
                 python_env, folder),
        "libcosim": ([sys.executable, "-c", THEIRS, "libcosim", str(ssp), str(STOP_TIME)], python_env, folder),
        "ecospy": ([sys.executable, "-c", THEIRS, "ecospy", str(ssp), str(STOP_TIME)], python_env, folder),
    }
    tool = ecos_cli(folder)
    if tool is not None:
        found["ecos_cli"] = ([str(tool), "simulate", "--path", str(ssp), "--stepSize", "0.005",
                              "--stopTime", str(STOP_TIME), "--parameterSet", parameter_set_name(system),
                              "--noCsv", "-l", "warn"], native_env, folder)
    host = c_host(folder)
    if host is not None:
        fmu = fmu_dir / "PamLinkModel.fmu"
        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        unzipped = Path(extract(str(fmu), unzipdir=str(folder / "PamLinkModel")))
        found["c_host"] = ([str(host), str(unzipped / "binaries" / "linux64" / "PamLinkModel.so"),
                            (unzipped / "resources").as_uri(), md.guid, str(vr["valve_voltage"]), "5.3",
                            str(vr["joint_angle"]), "0.01", "200", "normal-exit"], native_env, folder)
    return found


def run_one(argv, env, cwd) -> tuple[int, str]:
    done = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    return done.returncode, lines[-1] if lines else ""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--processes", type=int, default=50, help="fresh processes per host")
    parser.add_argument("--host", action="append", choices=HOSTS, help="default: all")
    parser.add_argument("--jobs", type=int, default=2, help="processes at once")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pamcosim_exits_") as tmp:
        folder = Path(tmp)
        fmu_dir = folder / "fmus"
        build_all(fmu_dir)
        available = commands(folder, fmu_dir)
        for host in args.host or HOSTS:
            if host not in available:
                print(f"# {host}: skipped (needs {'ecospy' if host == 'ecos_cli' else 'a C compiler'})")
                continue
            command, env, cwd = available[host]
            started = time.perf_counter()
            with ThreadPoolExecutor(args.jobs) as pool:
                outcomes = list(pool.map(lambda _: run_one(command, env, cwd), range(args.processes)))
            seconds = (time.perf_counter() - started) * args.jobs / args.processes
            aborts = [(code, last) for code, last in outcomes if code < 0]
            failures = [(code, last) for code, last in outcomes if code > 0]
            print(f"{host}_processes = {len(outcomes)}")
            print(f"{host}_process_aborts = {len(aborts)}")
            print(f"{host}_process_failures = {len(failures)}")
            print(f"{host}_seconds_per_process = {seconds:.2f}")
            for (code, last), count in sorted(Counter(aborts).items()):
                print(f"# {host}: {count} x {signal.Signals(-code).name}{': ' + last if last else ''}")
            for code, last in failures[:5]:
                print(f"# {host} failure: exit {code}: {last}")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
