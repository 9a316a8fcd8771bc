"""Build the Mega 2560 sketch with Debian's arduino-builder; print its flash and RAM use.

``python firmware/tools/build_arduino.py --arm spring-gear [--build DIR]`` stages the sketch
(firmware/arduino/pamrig_mega) with the core, the arm's wiring table and the schema header
generated from the Python side in its ``src/`` folder, runs ``arduino-builder`` (packages
arduino-builder, arduino-core-avr, arduino-ctags) and prints ``firmware_flash_bytes = N`` and
``firmware_ram_bytes = N`` (static RAM: globals and static buffers; the stack comes on top).
Warnings are on (``-warnings all``); one in the sketch or the core fails the build.
The .hex to flash is ``DIR/out/pamrig_mega.ino.hex`` (docs/firmware.md).
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(FIRMWARE / "tools"))

from gen_schema import ARMS, header  # noqa: E402

#: the command measured on Debian 12 (-DDECIMAL_DIG=17: the packaged core's WString.cpp
#: needs it with avr-gcc 5.4)
BUILDER = ["arduino-builder", "-hardware", "/usr/share/arduino/hardware", "-hardware",
           "/usr/share/arduino-builder", "-tools", "/usr/bin", "-fqbn", "arduino:avr:mega:cpu=atmega2560",
           "-prefs=compiler.cpp.extra_flags=-DDECIMAL_DIG=17", "-warnings", "all"]


def stage(arm: str, build: Path, schema_header: Path | None = None) -> Path:
    """The sketch folder, with src/ holding everything the core needs for `arm`."""
    sketch = build / "pamrig_mega"
    if sketch.exists():
        shutil.rmtree(sketch)
    (sketch / "src").mkdir(parents=True)
    shutil.copy(FIRMWARE / "arduino" / "pamrig_mega" / "pamrig_mega.ino", sketch)
    for name in ("pamrig.h", "wiring.h", "framing.c", "rig.c", f"wiring_{arm.replace('-', '_')}.c"):
        shutil.copy(FIRMWARE / "core" / name, sketch / "src")
    text = schema_header.read_text() if schema_header else header(arm)
    (sketch / "src" / "pamrig_schema.h").write_text(text)
    return sketch


def sizes(log: str) -> tuple[int, int]:
    flash = re.search(r"Sketch uses (\d+) bytes", log)
    ram = re.search(r"Global variables use (\d+) bytes", log)
    if not flash or not ram:
        raise RuntimeError(f"arduino-builder printed no sizes:\n{log}")
    return int(flash.group(1)), int(ram.group(1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arm", choices=sorted(ARMS), default="spring-gear")
    parser.add_argument("--header", type=Path, help="the generated pamrig_schema.h of ARM (default: generate it)")
    parser.add_argument("--build", type=Path, help="default: build/firmware/ARM/mega (as make -C firmware mega)")
    args = parser.parse_args(argv)
    if shutil.which("arduino-builder") is None:
        print("build_arduino: arduino-builder is not installed "
              "(apt-get install arduino-builder arduino-core-avr arduino-ctags)", file=sys.stderr)
        return 2
    build = (args.build or FIRMWARE.parent / "build" / "firmware" / args.arm / "mega").resolve()
    sketch = stage(args.arm, build, args.header)
    out = build / "out"
    out.mkdir(parents=True, exist_ok=True)
    done = subprocess.run([*BUILDER, "-build-path", str(out), str(sketch / "pamrig_mega.ino")],
                          capture_output=True, text=True)
    if done.returncode != 0:
        print(done.stdout + done.stderr, file=sys.stderr)
        return 1
    # -Werror for our code: any warning in the sketch or the core fails the build (the
    # packaged Arduino core has warnings of its own, which are not ours to fix)
    ours = [line for line in (done.stdout + done.stderr).splitlines() if "warning" in line and "/sketch/" in line]
    if ours:
        print("\n".join(ours), file=sys.stderr)
        return 1
    flash, ram = sizes(done.stdout)
    print(f"board = arduino:avr:mega:cpu=atmega2560 ({args.arm})")
    print(f"firmware_flash_bytes = {flash}")
    print(f"firmware_ram_bytes = {ram}")
    print(f"hex = {out / 'pamrig_mega.ino.hex'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
