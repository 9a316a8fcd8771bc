"""Every FMU pam-cosim builds: model name -> wrapper script.

Adding an FMU = one entry here. Each FMU bundles the modules of `fmus` its script imports
(followed transitively), under a package name of its own, so any number of FMUs run in one
process (see `orchestrator.interop.fmu_build.Bundle`). Wrapper script names must be unique.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

FMUS_DIR = Path(__file__).resolve().parent


@dataclass(frozen=True)
class FmuSource:
    """How to build one FMU.

    Attributes
    ----------
    model_name : str
        FMI model name and file stem, e.g. ``PamLinkModel``.
    script : str
        Wrapper script, relative to the `fmus` package.
    """

    model_name: str
    script: str

    @property
    def script_path(self) -> Path:
        """The script (relative paths are relative to the `fmus` package)."""
        return FMUS_DIR / self.script  # an absolute `script` stays absolute


CATALOG = (
    FmuSource("PamLinkModel", "pam_plant/pam_link_model_fmu.py"),
    FmuSource("PamAntagonisticArm", "pam_plant/pam_antagonistic_arm_fmu.py"),
    FmuSource("PamSpringGearArm", "pam_plant/pam_spring_gear_arm_fmu.py"),
    FmuSource("SignalSource", "signal_source/signal_source_fmu.py"),
    FmuSource("StrPpController", "str_pp_controller/str_pp_controller_fmu.py"),
    FmuSource("PdFfPwmController", "pd_ff_pwm/pd_ff_pwm_controller_fmu.py"),
)


def by_name(model_name: str) -> FmuSource:
    for source in CATALOG:
        if source.model_name == model_name:
            return source
    known = ", ".join(s.model_name for s in CATALOG)
    raise KeyError(f"unknown FMU {model_name!r} (known: {known})")
