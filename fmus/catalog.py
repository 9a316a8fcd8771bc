"""Every FMU pam-cosim builds: model name -> wrapper script and the core packages it bundles.

Adding an FMU = one entry here. Each FMU bundles `fmus/__init__.py`, `fmus/fmu_base.py`,
`fmus/common/` and the packages listed by every entry (see `orchestrator.interop.fmu_build.stage_package`:
the first pam-cosim FMU a process loads provides `fmus` to all), so it runs from its own
resources folder.
Wrapper script names must be unique (all pythonfmu FMUs share one interpreter).
"""
from __future__ import annotations

from dataclasses import dataclass, field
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
    packages : tuple of str
        Sub-packages of `fmus` the FMU's code imports besides `common`.
    """

    model_name: str
    script: str
    packages: tuple = field(default_factory=tuple)

    @property
    def script_path(self) -> Path:
        """The script (relative paths are relative to the `fmus` package)."""
        return FMUS_DIR / self.script  # an absolute `script` stays absolute


CATALOG = (
    FmuSource("PamLinkModel", "pam_plant/pam_link_model_fmu.py", ("pam_plant",)),
    FmuSource("PamAntagonisticArm", "pam_plant/pam_antagonistic_arm_fmu.py", ("pam_plant",)),
    FmuSource("PamSpringGearArm", "pam_plant/pam_spring_gear_arm_fmu.py", ("pam_plant",)),
    FmuSource("SignalSource", "signal_source/signal_source_fmu.py", ("signal_source",)),
    FmuSource("StrPpController", "str_pp_controller/str_pp_controller_fmu.py", ("str_pp_controller",)),
    FmuSource("PdFfPwmController", "pd_ff_pwm/pd_ff_pwm_controller_fmu.py", ("pd_ff_pwm", "signal_source")),
)


def by_name(model_name: str) -> FmuSource:
    for source in CATALOG:
        if source.model_name == model_name:
            return source
    known = ", ".join(s.model_name for s in CATALOG)
    raise KeyError(f"unknown FMU {model_name!r} (known: {known})")
