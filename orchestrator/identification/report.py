"""Outputs of an identification run: identification.json, validation plots, STR-PP parameters."""
from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.figure import Figure

from orchestrator.identification.arx import ArxModel
from orchestrator.identification.compare import IdentificationResult

#: STR-PP FMU parameters of the initial ARX estimate (ARX coefficient -> FMU parameter), as named
#: by fmus/str_pp_controller/str_pp_controller_fmu.py (branch strpp)
STRPP_PARAMETER_NAMES = {"a1": "a1_initial", "a2": "a2_initial",
                         "b1": "b1_initial", "b2": "b2_initial"}

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def write_report(result: IdentificationResult, out_dir: str | Path,
                 experiment: Mapping | None = None) -> list[Path]:
    """Write ``identification.json`` and ``identification_validation.png`` into `out_dir`.

    Parameters
    ----------
    result : IdentificationResult
    out_dir : str or pathlib.Path
    experiment : mapping, optional
        Facts about the experiment (plant, joint, PRBS), stored under "experiment".

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    document = result.to_dict()
    verdict = seed002_verdict(result)
    if verdict:
        document["seed002_verdict"] = verdict
    if experiment is not None:
        document["experiment"] = dict(experiment)
    json_path = out_dir / "identification.json"
    json_path.write_text(json.dumps(_finite_or_none(document), indent=2) + "\n")
    plot_path = out_dir / "identification_validation.png"
    plot_validation(result, plot_path)
    return [json_path, plot_path]


def seed002_verdict(result: IdentificationResult) -> str | None:
    """Seed 002's claim (NNARX the best model) beside this run's ranking, or None without NNARX.

    The ranking is by free-run (simulation) fit on the validation data, this project's criterion.
    """
    ranking = list(result.ranking)
    if "nnarx" not in ranking:
        return None
    place = ranking.index("nnarx")
    fit = result.metrics["nnarx"]["val_sim_fit_pct"]
    if place == 0:
        return f"seed 002 ranks NNARX best; so does this run by free-run validation fit ({fit:.1f} %)"
    ahead = ", ".join(f"{name.upper()} {result.metrics[name]['val_sim_fit_pct']:.1f} %" for name in ranking[:place])
    return (f"seed 002 ranks NNARX best; ranked by free-run validation fit, NNARX ({fit:.1f} %) comes "
            f"{place + 1}. of {len(ranking)} here, behind {ahead}: the claim does not hold on this record")


def plot_validation(result: IdentificationResult, path: str | Path) -> None:
    """One panel per model: measured vs free-run simulated angle on the validation half (PNG)."""
    data = result.validation
    names = list(result.models)
    figure = Figure(figsize=(9.0, 1.9 * len(names) + 0.8), layout="constrained")
    axes = figure.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, names):
        ax.plot(data.time, data.y, color="0.3", lw=1.0, label="measured")
        ax.plot(data.time, result.models[name].simulate(data), lw=1.0, label=name)
        fit = result.metrics[name]["val_sim_fit_pct"]
        ax.set_title(f"{name}: simulation fit {fit:.1f} %", fontsize=9, loc="left")
        ax.set_ylabel("angle dev. [deg]")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time [s]")
    figure.savefig(path, dpi=110)


def write_strpp_parameters(model: ArxModel, path: str | Path,
                           instance: str | Sequence[str] = "controller",
                           names: Mapping[str, str] = STRPP_PARAMETER_NAMES,
                           comment: str = "") -> None:
    """Write the ARX estimate as STR-PP initial parameters in a TOML table.

    Parameters
    ----------
    model : ArxModel
        An na = nb = 2, nk = 1 model (the STR-PP plant model, models.md A.1).
    path : str or pathlib.Path
        TOML file to write.
    instance : str or sequence of str
        Table name(s): the controller instance name(s) in the scenario; each gets the same values.
    names : mapping
        ARX coefficient ('a1', 'a2', 'b1', 'b2') -> FMU parameter name.
    comment : str
        One line written as a TOML comment above the table (e.g. where the model came from).
    """
    if (model.na, model.nb, model.nk) != (2, 2, 1):
        raise ValueError(f"STR-PP needs an ARX with na = nb = 2, nk = 1, got "
                         f"na = {model.na}, nb = {model.nb}, nk = {model.nk}")
    if set(names) != set(STRPP_PARAMETER_NAMES):
        raise ValueError(f"names must map exactly {sorted(STRPP_PARAMETER_NAMES)}, got {sorted(names)}")
    instances = [instance] if isinstance(instance, str) else list(instance)
    if not instances or len(set(instances)) != len(instances):
        raise ValueError(f"instance names must be given once each, got {instances}")
    values = dict(zip(("a1", "a2", "b1", "b2"), model.theta.tolist()))
    lines = [f"# {line}" for line in comment.splitlines()]
    for name in instances:
        lines.append(f"[{_toml_key(name)}]")
        lines += [f"{_toml_key(names[k])} = {values[k]!r}" for k in ("a1", "a2", "b1", "b2")]
    Path(path).write_text("\n".join(lines) + "\n")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _finite_or_none(value):
    """Replace inf / nan (not valid JSON) by None, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value
