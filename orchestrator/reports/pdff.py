"""``pamcosim report pdff``: the seed-001 PD + feed-forward cascade against models.md D.3.

Every run is deterministic (no noise but the seeded sensor model of ``pdff-spring-gear-sensors``,
and no chaotic loop: the same numbers to the printed digits under every OpenBLAS kernel). The
cascade rows reproduce models.md D.3's prototype study of the same reconstructed arm; seed 001
itself gives 1.08 / 0.26 deg on its rig. Joint-angle RMSEs are over t >= 2 s, as D.3's 2-8 s
columns; pressure RMSEs over t >= 2 s.
"""
from __future__ import annotations

import numpy as np

from orchestrator.reports import Claim
from orchestrator.reports.strpp import _g, _verdict

TITLE = "seed 001 PD + feed-forward cascade with PWM pressure loops: our runs against models.md D.3"

#: the spring-gear arm's friction parameters (plant), doubled for the friction-robustness run
_FRICTION = {"pam_viscous_friction": 300.0, "pam_coulomb_friction": 2.0, "joint1_viscous_friction": 0.01,
             "joint2_viscous_friction": 0.01, "joint1_coulomb_friction": 0.01, "joint2_coulomb_friction": 0.005}
_PAPER_INNER_LOOP = {f"{controller}.{name}": value for controller in ("controller_slow", "controller_fast")
                     for name, value in (("pam1_k_inner", 6.0), ("pam2_k_inner", 6.0),
                                         ("pressure_rate_feedforward", False))}

RUNS = {
    "pdff-spring-gear": ("pdff-spring-gear", {}),
    "pdff-spring-gear-home": ("pdff-spring-gear-home", {}),
    "pdff-spring-gear-sensors": ("pdff-spring-gear-sensors", {}),
    "pdff-spring-gear-paper-gains": ("pdff-spring-gear-paper-gains", {}),
    "paper-pd-kfeed-1": ("pdff-spring-gear-paper-gains", {"controller.joint1_kfeed": 1.0, "controller.joint2_kfeed": 1.0}),
    "paper-torque-ratio": ("pdff-spring-gear", {"controller.torque_ratio": "paper"}),
    "friction-compensation": ("pdff-spring-gear", {"controller.friction_compensation": True}),
    "friction-compensation-2x-plant-friction": (
        "pdff-spring-gear", {"controller.friction_compensation": True}
        | {f"plant.{name}": 2.0 * value for name, value in _FRICTION.items()}),
    "pdff-pressure-sine": ("pdff-pressure-sine", {}),
    "pressure-sine-paper-inner-loop": ("pdff-pressure-sine", _PAPER_INNER_LOOP),
    "pdff-pressure-step": ("pdff-pressure-step", {}),
}

REPRODUCED = 0.2  # a number reproduces models.md D.3 when within 20 % of it
PAPER_PRESSURE_RMSE_BAR = 0.25  # seed 001's inner-loop threshold [bar]
STEP_SETTLE_S = 0.3  # models.md D.3 leaves out 0.3 s after each square-wave step [s]
FRICTION_SHARE = 0.5  # friction compensation: RMSE at most this share of the uncompensated one


def derive(run: str, run_dir) -> dict:
    """Numbers the summary does not have: the square-wave pressure RMSE without the 0.3 s after
    each step (models.md D.3's form), for the ``pdff-pressure-step`` run."""
    if run != "pdff-pressure-step":
        return {}
    results = run_dir / "results.csv"
    header = results.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(results, delimiter=",", skiprows=1)
    time = data[:, 0]
    derived = {}
    for name, speed, period in (("pam1", "slow", 2.0), ("pam2", "slow", 2.0), ("pam1_fast", "fast", 1.0),
                                ("pam2_fast", "fast", 1.0)):
        pam = name.split("_")[0]
        reference = data[:, header.index(f"demand_{speed}.pressure [bar]")]
        measured = data[:, header.index(f"plant_{speed}.{pam}_pressure [bar]")]
        since_step = np.mod(time + 1e-9, period / 2.0)
        keep = (time >= 2.0) & (since_step >= STEP_SETTLE_S)
        derived[name] = {"rmse_bar_without_0.3s_after_steps": float(np.sqrt(np.mean((measured - reference)[keep] ** 2)))}
    return derived


def _joints(summary) -> tuple[float, float]:
    return tuple(summary["tracking"][joint]["rmse_deg"] for joint in ("joint1", "joint2"))


def _pair(values, unit="deg") -> str:
    return f"{_g(values[0])} / {_g(values[1])} {unit}"


def _reproduces(ours, theirs) -> list[bool]:
    return [abs(a - b) <= REPRODUCED * b for a, b in zip(ours, theirs)]


_CASE_CRITERION = f"each RMSE within {REPRODUCED:.0%} of models.md D.3 (same reconstructed arm, prototype code)"

#: run, key, claim, models.md D.3 case and its 2-8 s RMSEs [deg]
CASES = [
    ("pdff-spring-gear", "tuned", "the tuned cascade (kp .25/.15, kfeed 1, k_inner 30 + rate FF) tracks the seed-001 "
     "trajectories; seed 001 on its rig: 1.08 / 0.26 deg", "G (no sensor noise)", (0.779, 1.204)),
    ("pdff-spring-gear-home", "home_start", "the tuned cascade from home at 0 bar (8 / 46 deg initial errors, 8 s)",
     "K", (0.982, 1.321)),
    ("pdff-spring-gear-sensors", "sensors", "the tuned cascade seen through the prototype's sensors (0.03 deg noise, "
     "0.088 deg steps, 0.01 bar)", "F", (0.781, 1.211)),
    ("pdff-spring-gear-paper-gains", "paper_gains", "the gains printed in seed 001 (kp .85/.4, kfeed 3.5/5, k_inner 6) "
     "fail on this arm: a limit cycle", "A", (9.06, 18.22)),
    ("paper-pd-kfeed-1", "paper_pd_kfeed_1", "the paper's PD and inner loop with kfeed 1/1 (--set "
     "controller.joint1_kfeed=1 ...)", "B", (7.07, 7.88)),
    ("paper-torque-ratio", "paper_torque_ratio", "the tuned cascade with the paper's torque ratio (T1+T2)/T2 (--set "
     "'controller.torque_ratio=\"paper\"')", "H", (1.431, 1.215)),
]


def evaluate(summaries: dict) -> list[Claim]:
    claims = []
    for run, key, claim, case, theirs in CASES:
        ours = _joints(summaries[run])
        claims.append(Claim(key, claim, f"scenario {RUNS[run][0]}" if not RUNS[run][1] else f"{RUNS[run][0]} with --set",
                            f"models.md D.3 case {case}: {_pair(theirs)}", f"{_pair(ours)}",
                            {"rmse_deg": list(ours), "models_md": list(theirs)}, _CASE_CRITERION,
                            _verdict(_reproduces(ours, theirs))))
    return claims + [friction(summaries), pressure_sine(summaries), pressure_step(summaries)]


def friction(summaries) -> Claim:
    plain, compensated, robust = (_joints(summaries[run]) for run in (
        "pdff-spring-gear", "friction-compensation", "friction-compensation-2x-plant-friction"))
    return Claim(
        "friction", "most of the tuned cascade's remaining error is the uncompensated friction "
        "(--set controller.friction_compensation=true)", "pdff-spring-gear with --set; not a paper claim",
        "models.md D.3 case M (friction x2-3, no compensation): 1.19 / 1.75 deg",
        f"compensated {_pair(compensated)} (uncompensated {_pair(plain)}); compensating the nominal friction on a "
        f"plant with twice that friction: {_pair(robust)}",
        {"rmse_deg": list(plain), "compensated_rmse_deg": list(compensated),
         "compensated_2x_plant_friction_rmse_deg": list(robust)},
        f"compensated RMSE <= {FRICTION_SHARE:g} x the uncompensated, per joint",
        _verdict([c <= FRICTION_SHARE * p for c, p in zip(compensated, plain)]))


def _pressures(summary, names) -> list[float]:
    return [summary["pressure_tracking"][name]["rmse_bar"] for name in names]


def pressure_sine(summaries) -> Claim:
    slow, fast = (_pressures(summaries["pdff-pressure-sine"], names) for names in (("pam1", "pam2"),
                                                                                    ("pam1_fast", "pam2_fast")))
    paper_slow = _pressures(summaries["pressure-sine-paper-inner-loop"], ("pam1", "pam2"))
    return Claim(
        "pressure_sine", "the inner pressure loops track a 4 bar p-p sine at pi/2 rad/s within seed 001's 0.25 bar",
        "scenario pdff-pressure-sine (seed 001 Figs. 10-11)",
        "seed 001: threshold 0.25 bar; models.md D.3: 0.09 / 0.10 bar (pi/2 rad/s), 0.60 / 0.63 bar (pi rad/s); "
        "paper's inner loop (k_inner 6) 0.54 / 0.54 bar",
        f"{_pair(slow, 'bar')} (pi/2 rad/s), {_pair(fast, 'bar')} (pi rad/s, slew-limited); the paper's inner loop "
        f"(k_inner 6 1/s, no rate feed-forward) {_pair(paper_slow, 'bar')} at pi/2 rad/s",
        {"rmse_bar": slow, "fast_rmse_bar": fast, "paper_inner_loop_rmse_bar": paper_slow},
        f"both PAMs at pi/2 rad/s within {PAPER_PRESSURE_RMSE_BAR:g} bar", _verdict(
            [value <= PAPER_PRESSURE_RMSE_BAR for value in slow]))


def pressure_step(summaries) -> Claim:
    summary = summaries["pdff-pressure-step"]
    names = (("pam1", "pam2"), ("pam1_fast", "pam2_fast"))
    whole = [_pressures(summary, pair) for pair in names]
    settled = [[summary["derived"][name]["rmse_bar_without_0.3s_after_steps"] for name in pair] for pair in names]
    theirs = (0.28, 0.44)
    return Claim(
        "pressure_step", "2 bar p-p pressure squares are slew-rate limited (about 7 bar/s at full duty)",
        "scenario pdff-pressure-step; models.md D.3, not a paper claim",
        "models.md D.3 (k_inner 6 and 20, without 0.3 s after each step): 0.28 bar (0.5 Hz), 0.44-0.48 bar (1 Hz)",
        f"{_pair(whole[0], 'bar')} (0.5 Hz) and {_pair(whole[1], 'bar')} (1 Hz); without the 0.3 s after each step "
        f"{_pair(settled[0], 'bar')} and {_pair(settled[1], 'bar')}",
        {"rmse_bar": whole, "rmse_bar_without_0.3s_after_steps": settled},
        f"without the 0.3 s after each step, each RMSE within {REPRODUCED:.0%} of models.md (0.28 / 0.44 bar)",
        _verdict([abs(v - t) <= REPRODUCED * t for pair, t in zip(settled, theirs) for v in pair]))
