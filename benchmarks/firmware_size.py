"""Flash and RAM the rig firmware takes on its boards (docs/firmware.md, README).

``python benchmarks/firmware_size.py [--arm spring-gear|antagonistic|all]`` builds

* the core alone for the Cortex-M3 of the Arduino Due (SAM3X8E, 512 KiB flash, 96 KiB RAM),
  ``arm-none-eabi-gcc -mcpu=cortex-m3 -mthumb -Os -Wall -Wextra -Werror``, one rig instance
  linked with --gc-sections (``make -C firmware cortex-m3``): flash = text + data, RAM =
  data + bss;
* the whole sketch for the Arduino Mega 2560 (256 KiB flash, 8 KiB RAM) with arduino-builder
  (firmware/tools/build_arduino.py): the sizes it prints (RAM: globals and static buffers).

and prints, per board and arm, ``<board>_<arm>_firmware_flash_bytes = N`` and
``<board>_<arm>_firmware_ram_bytes = N``. A board whose toolchain is missing is reported
on stderr and skipped.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIRMWARE = REPO / "firmware"


def cortex_m3(arm: str, build: Path) -> tuple[int, int]:
    done = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "cortex-m3", f"ARM={arm}", f"BUILD={build}",
                           f"PYTHON={sys.executable}"], capture_output=True, text=True, check=True)
    text, data, bss = (int(v) for v in re.search(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+\S+pamrig\.elf",
                                                 done.stdout, re.M).groups())
    return text + data, data + bss


def mega(arm: str, build: Path) -> tuple[int, int]:
    done = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "mega", f"ARM={arm}", f"BUILD={build}",
                           f"PYTHON={sys.executable}"], capture_output=True, text=True, check=True)
    values = dict(re.findall(r"^(firmware_\w+) = (\d+)$", done.stdout, re.M))
    return int(values["firmware_flash_bytes"]), int(values["firmware_ram_bytes"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arm", choices=["spring-gear", "antagonistic", "all"], default="all")
    args = parser.parse_args(argv)
    arms = ["spring-gear", "antagonistic"] if args.arm == "all" else [args.arm]
    boards = {"cortex_m3": (cortex_m3, "arm-none-eabi-gcc"), "mega2560": (mega, "arduino-builder")}
    with tempfile.TemporaryDirectory() as build:
        for board, (measure, tool) in boards.items():
            if shutil.which(tool) is None:
                print(f"# {board}: {tool} is not installed, skipped", file=sys.stderr)
                continue
            for arm in arms:
                flash, ram = measure(arm, Path(build))
                name = f"{board}_{arm.replace('-', '_')}"
                print(f"{name}_firmware_flash_bytes = {flash}")
                print(f"{name}_firmware_ram_bytes = {ram}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
