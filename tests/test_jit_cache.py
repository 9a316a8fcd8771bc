"""The compiled plant kernels survive FMU-style extraction to a fresh folder (models.md G)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

PROBE = """
import json
from fmus.pam_plant.spring_gear_arm import SpringGearArm
arm = SpringGearArm()
arm.step(0.0, 0.005, [0.5, 0.0, 0.0, 0.0])
kernel = SpringGearArm.kernel
print(json.dumps({
    "file": kernel.__file__,
    "hits": sum(kernel.advance.stats.cache_hits.values()),
    "misses": sum(kernel.advance.stats.cache_misses.values()),
}))
"""


def _fresh_extraction_run(tmp_path, name, cache, edit=None):
    """Copy the sources to a new folder (as an FMU unpack does) and probe in a new process."""
    folder = tmp_path / name
    shutil.copytree(REPO / "fmus", folder / "fmus", ignore=shutil.ignore_patterns("__pycache__"))
    if edit:
        edit(folder)
    env = {**os.environ, "PYTHONPATH": str(folder), "PAMCOSIM_KERNEL_CACHE": str(cache)}
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                          timeout=300, cwd=folder)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_compiled_kernel_is_reused_after_a_fresh_extraction_and_renewed_after_a_change(tmp_path):
    cache = tmp_path / "kernel-cache"
    first = _fresh_extraction_run(tmp_path, "run1", cache)
    second = _fresh_extraction_run(tmp_path, "run2", cache)
    assert first["misses"] == 1 and first["hits"] == 0          # compiled once
    assert second["misses"] == 0 and second["hits"] == 1        # loaded, not compiled
    assert first["file"] == second["file"]
    assert Path(first["file"]).is_relative_to(cache)

    def change_a_formula(folder):
        source = folder / "fmus" / "common" / "pam.py"
        source.write_text(source.read_text() + "\n# changed\n")

    changed = _fresh_extraction_run(tmp_path, "run3", cache, edit=change_a_formula)
    assert changed["file"] != first["file"] and changed["misses"] == 1
