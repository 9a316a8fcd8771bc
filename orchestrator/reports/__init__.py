"""Reports: run a set of scenarios and judge a paper's claims on their ``summary.json``.

Each report module has ``RUNS`` (run name -> (scenario name, parameter overrides
``{"INSTANCE.PARAM": value}``)), ``TITLE``, and ``evaluate(summaries) -> list[Claim]``, a
pure function of the runs' summaries by run name. A module may add ``derive(run, run_dir) ->
dict``, numbers computed from a run's results.csv, found under the summary's ``derived``.

A report may also name ``SEED_RUNS``: runs whose numbers are chaotic or set by one noise
realisation (plain RLS at a small forgetting factor is: its covariance grows to 1e11, so the
last bit of one number, and with it the CPU's BLAS kernel, decides the trajectory). Each of
them runs again once per noise seed of ``SEEDS`` (every ``noise_seed``/``sensor_seed``
parameter of the scenario set to the seed), as ``RUN@seedN``, and its claims give the range
over the seeds instead of one machine's value.
"""
from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

#: report name -> module under orchestrator.reports
REPORTS = {"strpp": "orchestrator.reports.strpp", "pdff": "orchestrator.reports.pdff"}

#: the verdicts a claim can get
VERDICTS = ("confirmed", "partly", "not confirmed")

#: file name of the report inside its output folder
REPORT_JSON = "report.json"

#: the parameters a seeded run sets to its seed
SEED_PARAMETERS = ("noise_seed", "sensor_seed")


def seeded_run(run: str, seed: int) -> str:
    """Name of the run `run` with every noise seed set to `seed`."""
    return f"{run}@seed{seed}"


@dataclass
class Claim:
    """One claim, our measurement of it and the verdict.

    Attributes
    ----------
    key : str
        Short identifier (``lambda``).
    claim : str
        What the paper (or models.md) says, in one line.
    source : str
        Where it says it (``seed 000 Figs. 11-12``).
    paper : str
        The numbers the paper or models.md A.9 gives for it (text; models.md figures are
        its prototype study, quoted for comparison, never used in the verdict).
    ours : str
        Our deterministic numbers (the same on every CPU, to the printed digits), formatted
        from `numbers`.
    numbers : dict
        Our numbers by name, read from the scenarios' summary.json.
    criterion : str
        How the verdict follows from `numbers`.
    verdict : str
        One of `VERDICTS`.
    spread : str
        Our chaotic numbers, as ranges over noise seeds (or named as this machine's values),
        empty if the claim has none.
    """

    key: str
    claim: str
    source: str
    paper: str
    ours: str
    numbers: dict = field(default_factory=dict)
    criterion: str = ""
    verdict: str = ""
    spread: str = ""


def report_module(name: str):
    if name not in REPORTS:
        raise ValueError(f"unknown report {name!r} (known: {', '.join(sorted(REPORTS))})")
    return importlib.import_module(REPORTS[name])


def run_report(name: str, out_dir: Path, fmu_dir: Path, *, plot: bool = True, seeds=None) -> dict:
    """Run every entry of the report's ``RUNS`` into ``out_dir/<run>``, and each of its
    ``SEED_RUNS`` once per noise seed (`seeds`, default the report's ``SEEDS``) into
    ``out_dir/<run>@seed<N>``, judge the claims and write ``out_dir/report.json``; return its
    content.

    Claims are judged only if every run completed; otherwise ``claims`` is empty and
    ``status`` names the runs that did not.
    """
    from orchestrator.cosim.result import write_json
    from orchestrator.cosim.runner import run_system
    from orchestrator.cosim.system import load_scenario

    module = report_module(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = tuple(getattr(module, "SEEDS", ()) if seeds is None else seeds)
    jobs = [(run, scenario, overrides, None) for run, (scenario, overrides) in module.RUNS.items()]
    jobs += [(seeded_run(run, seed), *module.RUNS[run], seed) for run in getattr(module, "SEED_RUNS", ())
             for seed in seeds]
    summaries, runs, failed = {}, {}, []
    for run, scenario, overrides, seed in jobs:
        system = load_scenario(scenario)
        for target, value in overrides.items():
            system.set_parameter(target, value)
        if seed is not None:
            overrides = dict(overrides)
            for instance, component in system.components.items():
                for parameter in SEED_PARAMETERS:
                    if parameter in component.parameters:
                        system.set_parameter(f"{instance}.{parameter}", seed)
                        overrides[f"{instance}.{parameter}"] = seed
        result = run_system(system, out_dir / run, fmu_dir, plot=plot)
        summaries[run] = result.summary
        if hasattr(module, "derive") and result.completed:
            # numbers a report computes from the run's results.csv, beside its summary
            summaries[run] = result.summary | {"derived": module.derive(run, out_dir / run)}
        runs[run] = {"scenario": scenario, "overrides": dict(overrides), "status": result.outcome.describe(),
                     "summary": str(out_dir / run / "summary.json")}
        if not result.completed:
            failed.append(run)
    claims = [] if failed else module.evaluate(summaries)
    report = {
        "report": name,
        "title": module.TITLE,
        "status": "completed" if not failed else f"not judged: {', '.join(failed)} did not complete",
        "seeds": list(seeds),
        "scenarios": runs,
        "claims": [asdict(c) for c in claims],
    }
    write_json(out_dir / REPORT_JSON, report)
    return report
