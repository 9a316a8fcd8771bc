"""The shared FMU base class fixes what pythonfmu 0.7 leaves out."""
from __future__ import annotations

import math
import zipfile
import xml.etree.ElementTree as ET

import pytest
from fmpy.validation import validate_fmu

from fmus.catalog import FmuSource
from orchestrator.cosim.fmu_slave import FmuSlave
from orchestrator.cosim.slave import SlaveError
from orchestrator.interop.fmu_build import build_all, check_unique_scripts


def model_description(path):
    with zipfile.ZipFile(path) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


def all_fmus(fmu_dir):
    return sorted(fmu_dir.glob("*.fmu"))


def test_every_fmu_passes_fmpy_validation(fmu_dir):
    fmus = all_fmus(fmu_dir)
    assert fmus
    for path in fmus:
        assert validate_fmu(str(path)) == [], path.name


def test_every_real_has_a_defined_unit_and_display_units_are_declared(fmu_dir):
    for path in all_fmus(fmu_dir):
        root = model_description(path)
        units = {u.get("name"): {d.get("name") for d in u.findall("DisplayUnit")}
                 for u in root.find("UnitDefinitions")}
        for var in root.find("ModelVariables"):
            real = var.find("Real")
            if real is None:
                continue
            assert real.get("unit") in units, (path.name, var.get("name"))
            if real.get("displayUnit"):
                assert real.get("displayUnit") in units[real.get("unit")]
            if real.get("unit") == "rad":
                assert real.get("displayUnit") == "deg"
            if real.get("unit") == "Pa":
                assert real.get("displayUnit") == "bar"
        rad = [u for u in root.find("UnitDefinitions") if u.get("name") == "rad"]
        if rad:
            deg = rad[0].find("DisplayUnit")
            assert float(deg.get("factor")) == pytest.approx(57.29577951308232, rel=1e-15)


def test_integer_boolean_string_have_explicit_variability(fmu_dir):
    for path in all_fmus(fmu_dir):
        for var in model_description(path).find("ModelVariables"):
            if var.find("Real") is None:
                assert var.get("variability") in ("constant", "fixed", "tunable", "discrete"), var.get("name")


def test_initial_unknowns_list_every_output(fmu_dir):
    for path in all_fmus(fmu_dir):
        root = model_description(path)
        variables = list(root.find("ModelVariables"))
        outputs = {str(i + 1) for i, v in enumerate(variables) if v.get("causality") == "output"}
        structure = root.find("ModelStructure")
        initial = {u.get("index") for u in structure.find("InitialUnknowns")}
        assert initial == outputs
        assert {u.get("index") for u in structure.find("Outputs")} == outputs


def test_no_external_tool_and_state_capabilities(fmu_dir):
    for path in all_fmus(fmu_dir):
        cs = model_description(path).find("CoSimulation")
        assert cs.get("needsExecutionTool") == "false"
        assert cs.get("canGetAndSetFMUstate") == "true"
        assert cs.get("canSerializeFMUstate") == "true"


def test_python_exception_becomes_a_logged_error_not_fatal(fmu_dir):
    slave = FmuSlave("ctrl", fmu_dir / "PControllerTest.fmu", 0.01)
    slave.setup(0.0, {"fail_time": 0.02})
    try:
        slave.do_step(0.0, 0.01)
        slave.do_step(0.01, 0.01)
        with pytest.raises(SlaveError, match=r"returned discard: .*injected failure at t = 0.02"):
            slave.do_step(0.02, 0.01)
        assert ("error", next(t for s, t in slave.messages if "injected failure" in t)) in slave.messages
        assert not any(status == "fatal" for status, _ in slave.messages)
    finally:
        slave.terminate()


def test_wrapper_scripts_with_the_same_name_are_refused(tmp_path):
    same = (FmuSource("A", str(tmp_path / "a" / "model_fmu.py")), FmuSource("B", str(tmp_path / "b" / "model_fmu.py")))
    with pytest.raises(ValueError, match="must be unique.*model_fmu"):
        check_unique_scripts(same)
    with pytest.raises(ValueError, match="must be unique"):
        build_all(tmp_path / "out", catalog=same)


def test_failed_instantiation_is_an_error_not_a_crash(fmu_dir):
    slave = FmuSlave("explode", fmu_dir / "FailingCtorTest.fmu", 0.01)
    with pytest.raises(SlaveError, match=r"(?s)fmi2Instantiate failed.*constructor refused on purpose"):
        slave.setup(0.0, {})
    slave.terminate()  # must not touch the instance that does not exist
    slave.terminate()


def test_fmus_instantiated_after_another_was_freed_still_import(fmu_dir):
    """All pythonfmu FMUs share one interpreter; each imports its own bundled package, so the
    first one being freed takes nothing from the later ones."""
    first = FmuSlave("first", fmu_dir / "PControllerTest.fmu", 0.01)
    first.setup(0.0, {})
    first.terminate()
    for model in ("PamAntagonisticArm", "PamSpringGearArm", "PdFfPwmController", "StrPpController"):
        later = FmuSlave(model, fmu_dir / f"{model}.fmu", 0.01)
        later.setup(0.0, {})
        later.do_step(0.0, 0.01)
        later.terminate()


def _reals(path):
    return {v.get("name"): v.find("Real") for v in model_description(path).find("ModelVariables")
            if v.find("Real") is not None}


def test_parameter_tables_ranges_are_declared_as_min_max(fmu_dir):
    """Every parameter declared from a `Parameter` table carries its finite bounds as min/max."""
    from fmus.pam_plant import spring_gear_arm
    from fmus.str_pp_controller import str_pp

    for model, table in (("PamSpringGearArm", spring_gear_arm.PARAMETERS), ("StrPpController", str_pp.PARAMETERS)):
        reals = _reals(fmu_dir / f"{model}.fmu")
        for p in table:
            for key, bound in (("min", p.minimum), ("max", p.maximum)):
                declared = reals[p.name].get(key)
                if bound in (float("inf"), float("-inf")):
                    assert declared is None, (model, p.name, key)
                else:
                    assert float(declared) == bound, (model, p.name, key)


def test_physical_ranges_and_paper_units_of_the_interfaces(fmu_dir):
    arm = _reals(fmu_dir / "PamAntagonisticArm.fmu")
    assert (arm["valve1_voltage"].get("min"), arm["valve1_voltage"].get("max")) == ("0.0", "10.0")
    assert float(arm["pam1a_pressure"].get("min")) == -101325.0  # gauge: not below vacuum
    duty = _reals(fmu_dir / "PdFfPwmController.fmu")["pam1_inlet_duty"]
    assert (duty.get("min"), duty.get("max")) == ("0.0", "1.0")
    strpp = fmu_dir / "StrPpController.fmu"
    reals = _reals(strpp)
    assert reals["b1_estimate"].get("unit") == reals["b1_initial"].get("unit") == "deg/V"
    assert reals["q0"].get("unit") == reals["beta"].get("unit") == "V/deg"
    units = {u.get("name"): u.find("BaseUnit") for u in model_description(strpp).find("UnitDefinitions")}
    assert float(units["deg/V"].get("factor")) == pytest.approx(math.pi / 180.0, rel=1e-15)
    assert float(units["V/deg"].get("factor")) == pytest.approx(180.0 / math.pi, rel=1e-15)
    source = _reals(fmu_dir / "SignalSource.fmu")
    assert source["time"].get("unit") == source["period"].get("unit") == "s"
    assert source["frequency_hz"].get("unit") == "Hz"
    assert (source["duty"].get("min"), source["duty"].get("max")) == ("0.0", "1.0")
