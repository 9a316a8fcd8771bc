"""PD+FF on plants with x0.5 ... x3 muscle friction: uncompensated vs identified vs adaptive.

Runs the studies ``pdff-friction-viscous`` and ``pdff-friction-coulomb`` (``pamcosim sweep``:
uncompensated and adaptive) and, per friction level, the identify -> run chain (``pamcosim
identify --plant spring-gear`` on that plant, sensor seed 2, then ``pamcosim run
pdff-spring-gear-identified --params`` what it emitted), prints one table and draws
docs/images/pdff-friction-study.png. About 3 minutes on 2 cores.

Usage: .venv/bin/python scripts/friction_study.py [--out runs/friction-study] [--figure PATH]
"""
from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAMCOSIM = str(Path(sys.executable).parent / "pamcosim")
STUDY_DIR = ROOT / "orchestrator" / "scenarios" / "studies"
#: kind -> (study, plant parameter, nominal value, unit)
KINDS = {"viscous": ("pdff-friction-viscous", "pam_viscous_friction", 300.0, "N.s/m"),
         "coulomb": ("pdff-friction-coulomb", "pam_coulomb_friction", 2.0, "N")}
VARIANTS = ("uncompensated", "identified", "adaptive")
#: seed 001's joint RMSE [deg] and the issue's robustness bound [deg]
PAPER = (1.08, 0.26)
BOUND = 0.3


def pamcosim(*argv: str) -> None:
    completed = subprocess.run([PAMCOSIM, *argv], cwd=ROOT, capture_output=True, text=True)
    if completed.returncode != 0:
        raise SystemExit(f"pamcosim {' '.join(argv)} failed:\n{completed.stdout}\n{completed.stderr}")


def rmse(summary: dict) -> tuple:
    return tuple(summary["tracking"][f"joint{j}"]["rmse_deg"] for j in (1, 2))


def run_kind(kind: str, out: Path) -> dict:
    """{value: {variant: (joint-1, joint-2 RMSE deg)}} for one friction kind."""
    study, parameter, _, _ = KINDS[kind]
    values = tomllib.loads((STUDY_DIR / f"{study}.toml").read_text())["grid"][f"plant.{parameter}"]
    sweep_dir = out / f"sweep-{kind}"
    pamcosim("sweep", "--study", study, "--out", str(sweep_dir), "--no-plots")
    table: dict = {float(v): {} for v in values}
    with open(sweep_dir / "sweep.csv", newline="") as stream:
        for row in csv.DictReader(stream):
            variant = "adaptive" if row["controller.friction_adaptation"].lower() == "true" else "uncompensated"
            table[float(row[f"plant.{parameter}"])][variant] = (float(row["tracking.joint1.rmse_deg"]),
                                                                 float(row["tracking.joint2.rmse_deg"]))
    for value in table:
        setting = f"plant.{parameter}={value!r}"
        identify_dir = out / f"identify-{kind}-{value:g}"
        pamcosim("identify", "--plant", "spring-gear", "--set", setting, "--set", "plant.sensor_seed=2",
                 "--emit", "pdff", "--out", str(identify_dir))
        run_dir = out / f"identified-{kind}-{value:g}"
        pamcosim("run", "pdff-spring-gear-identified", "--params", str(identify_dir / "pdff_friction.toml"),
                 "--set", setting, "--out", str(run_dir), "--no-plots")
        table[value]["identified"] = rmse(json.loads((run_dir / "summary.json").read_text()))
    return table


def figure(results: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 6.4), layout="constrained")
    axes = fig.subplots(2, 2, sharey=True)
    for row, (kind, table) in enumerate(results.items()):
        _, parameter, nominal, unit = KINDS[kind]
        scale = [v / nominal for v in table]
        for joint in range(2):
            ax = axes[row, joint]
            for variant, marker in zip(VARIANTS, "osd"):
                ax.plot(scale, [table[v][variant][joint] for v in table], marker=marker, label=variant)
            ax.axhline(BOUND, color="0.4", ls="--", lw=0.8, label=f"{BOUND} deg")
            ax.axhline(PAPER[joint], color="tab:red", ls=":", lw=1.0, label="seed 001")
            ax.set_yscale("log")
            ax.set_xlabel(f"plant muscle {kind} friction / nominal ({nominal:g} {unit})")
            ax.set_ylabel(f"joint-{joint + 1} RMSE [deg]")
            ax.grid(True, lw=0.3, which="both")
            ax.set_title(f"{kind} friction, joint {joint + 1}", fontsize=9, loc="left")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("PD+FF on the spring-gear arm with prototype sensors, t >= 2 s", fontsize=10)
    fig.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "friction-study")
    parser.add_argument("--figure", type=Path, default=ROOT / "docs" / "images" / "pdff-friction-study.png")
    args = parser.parse_args()
    results = {kind: run_kind(kind, args.out) for kind in KINDS}
    print(f"{'friction':<10} {'x':>5}  " + "  ".join(f"{v + ' [deg]':>22}" for v in VARIANTS))
    for kind, table in results.items():
        nominal = KINDS[kind][2]
        for value, entry in table.items():
            print(f"{kind:<10} {value / nominal:>5g}  " + "  ".join(
                f"{entry[v][0]:>10.3f} / {entry[v][1]:<9.3f}" for v in VARIANTS))
    figure(results, args.figure)
    (args.out / "friction_study.json").write_text(json.dumps(
        {kind: {repr(v): e for v, e in table.items()} for kind, table in results.items()}, indent=2) + "\n")
    print(f"wrote: {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
