"""Sweep specifications: grid expansion, seeded random draws, run keys, study files, errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.sweep.spec import (RandomParameter, SweepSpec, SweepSpecError, grid_values, load_study,
                                     parse_grid_axis, parse_random_parameter, study_names)


def test_grid_is_the_cartesian_product_first_axis_slowest():
    spec = SweepSpec("pdff-spring-gear", grid=[parse_grid_axis("controller.joint1_kp=0.1,0.2,0.3"),
                                               parse_grid_axis("controller.joint1_kd=0.01,0.02")])
    runs = spec.runs()
    assert [r.index for r in runs] == list(range(6))
    assert [tuple(r.parameters.values()) for r in runs] == [
        (0.1, 0.01), (0.1, 0.02), (0.2, 0.01), (0.2, 0.02), (0.3, 0.01), (0.3, 0.02)]


def test_coupled_axis_sets_every_target_to_the_same_value():
    axis = parse_grid_axis("c1.alpha+c2.alpha=0.5,0.9")
    assert axis.targets == ("c1.alpha", "c2.alpha") and axis.label == "c1.alpha+c2.alpha"
    runs = SweepSpec("s", grid=[axis]).runs()
    assert [r.parameters for r in runs] == [{"c1.alpha": 0.5, "c2.alpha": 0.5}, {"c1.alpha": 0.9, "c2.alpha": 0.9}]


def test_linspace_and_toml_values():
    assert grid_values("linspace(0, 1, 5)", "x") == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert grid_values('1, 2.5, true, "tuned"', "x") == (1, 2.5, True, "tuned")


def test_same_seed_same_draws_other_seed_other_draws():
    random = [parse_random_parameter("plant.link2_mass=uniform(0.2, 0.3)"),
              parse_random_parameter("plant.supply_pressure=normal(600000, 20000)")]
    first = SweepSpec("s", random=random, samples=8, seed=7).runs()
    again = SweepSpec("s", random=random, samples=8, seed=7).runs()
    other = SweepSpec("s", random=random, samples=8, seed=8).runs()
    assert [r.parameters for r in first] == [r.parameters for r in again]
    assert [r.parameters for r in first] != [r.parameters for r in other]
    # the draws are numpy's default_rng(seed), one vector per parameter in spec order
    rng = np.random.default_rng(7)
    masses, pressures = rng.uniform(0.2, 0.3, 8), rng.normal(600000, 20000, 8)
    assert [r.parameters["plant.link2_mass"] for r in first] == masses.tolist()
    assert [r.parameters["plant.supply_pressure"] for r in first] == pressures.tolist()


def test_draws_follow_their_distribution():
    n = 4000
    uniform = RandomParameter("a.x", "uniform", (2.0, 3.0)).draw(np.random.default_rng(1), n)
    normal = RandomParameter("a.y", "normal", (5.0, 0.5)).draw(np.random.default_rng(2), n)
    assert uniform.min() >= 2.0 and uniform.max() < 3.0
    assert abs(uniform.mean() - 2.5) < 4 * math.sqrt(1 / 12 / n)          # 4 sigma of the sample mean
    assert abs(normal.mean() - 5.0) < 4 * 0.5 / math.sqrt(n)
    assert abs(normal.std() - 0.5) < 4 * 0.5 / math.sqrt(2 * n)


def test_grid_times_random_draws():
    spec = SweepSpec("s", grid=[parse_grid_axis("c.kp=1,2")],
                     random=[parse_random_parameter("p.m=uniform(0, 1)")], samples=3, seed=0)
    runs = spec.runs()
    assert len(runs) == 6
    draws = [r.parameters["p.m"] for r in runs]
    assert draws[:3] == draws[3:]  # every grid point runs with every draw
    assert [r.parameters["c.kp"] for r in runs] == [1, 1, 1, 2, 2, 2]


def test_run_key_depends_on_everything_that_decides_the_result():
    (run,) = SweepSpec("s", grid=[parse_grid_axis("c.kp=1")]).runs()
    key = run.key("scenario text", {}, None, "0.1.0")
    assert key == run.key("scenario text", {}, None, "0.1.0")
    assert len({key, run.key("other text", {}, None, "0.1.0"), run.key("scenario text", {"c.x": 1}, None, "0.1.0"),
                run.key("scenario text", {}, 2.0, "0.1.0"), run.key("scenario text", {}, None, "0.2.0"),
                run.key("scenario text", {}, None, "0.1.0", {"plant": "another model"})}) == 6
    (other,) = SweepSpec("s", grid=[parse_grid_axis("c.kp=2")]).runs()
    assert other.key("scenario text", {}, None, "0.1.0") != key
    # the data files a run reads count by content; a run that reads none keeps its key
    assert run.key("scenario text", {}, None, "0.1.0", {}, {}) == key
    with_csv = run.key("scenario text", {}, None, "0.1.0", {}, {"ref.file": "digest a"})
    assert len({key, with_csv, run.key("scenario text", {}, None, "0.1.0", {}, {"ref.file": "digest b"})}) == 3


@pytest.mark.parametrize("make, message", [
    (lambda: parse_grid_axis("kp=1,2"), "'kp' is not INSTANCE.PARAM"),
    (lambda: parse_grid_axis("c.kp"), "expected INSTANCE.PARAM=v1,v2"),
    (lambda: parse_grid_axis("c.kp=1,2,1"), "a value is repeated"),
    (lambda: parse_grid_axis("c.kp=linspace(0, 1)"), "expected 3 finite numbers"),
    (lambda: parse_random_parameter("c.kp=uniform(2, 1)"), "needs a < b"),
    (lambda: parse_random_parameter("c.kp=normal(1, 0)"), "needs std > 0"),
    (lambda: parse_random_parameter("c.kp=gamma(1, 2)"), "expected uniform(a, b) or normal(mean, std)"),
    (lambda: parse_random_parameter("a.x+b.x=uniform(0, 1)"), "names one INSTANCE.PARAM"),
    (lambda: SweepSpec("s").runs(), "nothing to sweep"),
    (lambda: SweepSpec("s", grid=[parse_grid_axis("c.kp=1")], samples=3).runs(), "--samples needs"),
    (lambda: SweepSpec("s", grid=[parse_grid_axis("c.kp=1"), parse_grid_axis("c.kp=2")]).runs(),
     "swept more than once: c.kp"),
    (lambda: SweepSpec("s", grid=[parse_grid_axis("c.kp=1")], fixed={"c.kp": 2}).runs(), "both fixed"),
    (lambda: SweepSpec("s", grid=[parse_grid_axis("c.kp=1")], run_timeout=0.0).runs(), "run timeout must be > 0 s"),
])
def test_bad_specs_are_refused_with_the_bad_part_named(make, message):
    with pytest.raises(SweepSpecError, match=f".*{message.replace('(', '.').replace(')', '.')}"):
        make()


def test_study_files_load_and_expand():
    names = study_names()
    assert names, "no shipped study"
    for name in names:
        spec = load_study(name)
        runs = spec.runs()
        assert runs and spec.study == name and spec.description


def test_bad_study_file_names_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "pdff-spring-gear"\ngird = { "c.kp" = [1] }\n')
    with pytest.raises(SweepSpecError, match=r"unknown key 'gird' \(did you mean 'grid'\?\)"):
        load_study(str(bad))


def test_fmu_content_digest_ignores_build_stamps_but_not_content(tmp_path):
    from fmus.catalog import CATALOG
    from orchestrator.fmi.model_description import FmuDescription
    from orchestrator.interop.fmu_build import build_fmu

    source = next(entry for entry in CATALOG if entry.model_name == "SignalSource")
    first, second = build_fmu(source, tmp_path / "a"), build_fmu(source, tmp_path / "b")
    assert first.read_bytes() != second.read_bytes()  # another guid and build date
    assert FmuDescription(first).content_digest() == FmuDescription(second).content_digest()
    other = next(entry for entry in CATALOG if entry.model_name == "PamLinkModel")
    assert FmuDescription(build_fmu(other, tmp_path / "c")).content_digest() != FmuDescription(first).content_digest()


def test_the_file_parameters_a_sweep_sends_come_from_the_model_descriptions(fmu_dir):
    """No FMU names in the sweep: each FMU's String parameters named file / *_file."""
    from orchestrator.fmi.model_description import FmuDescription

    found = {path.stem: FmuDescription(path).file_parameters() for path in sorted(fmu_dir.glob("*.fmu"))}
    assert found["SignalSource"] == ["file"]
    assert found["PdFfPwmController"] == ["trajectory_file"]
    assert [name for name, parameters in found.items() if parameters] == ["PdFfPwmController", "SignalSource"]

