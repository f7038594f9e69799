"""An FMU file's extraction folder taken again by the next instance of the same file in a process.

A sweep's or a CWC's worker runs case after case: the next case's FMUs take the folders the last case's freed
instances left (their binaries loaded, a pythonfmu FMU's Python package imported) instead of extracting and
importing again. Checked against a fresh extraction: the same results bit for bit; and that a folder is taken
only from an instance that ended normally, of the same unchanged file, never from one still alive.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from railcosim.orchestrator import fmu_component as fc
from railcosim.orchestrator.master import Execution
from railcosim.orchestrator.runner import build_components, build_system, make_master
from railcosim.orchestrator.scenario import load_scenario

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
SETS = ["simulation.stop_time_s=0.1", "assessment.transient_s=0.0"]


def _run(fmu_dir: Path) -> tuple[np.ndarray, dict[str, str]]:
    scen = load_scenario(ROOT / "scenarios" / "xu2006.toml", SETS)
    comps = build_components(scen, "fmu", fmu_dir)
    ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
    try:
        ex.run(scen.n_steps)
        folders = {c.name: c._unzip for c in comps}
        return ex.algorithm.u.copy(), folders
    finally:
        ex.terminate()


def test_the_next_run_takes_the_folders_and_gives_the_same_results(fmus, tmp_path):
    # a copy of the FMUs of its own: folders of other tests' instances are not in the way
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    for p in Path(fmus["VehicleFmu"]).parent.glob("*.fmu"):
        shutil.copy2(p, fmu_dir / p.name)
    first, f1 = _run(fmu_dir)
    second, f2 = _run(fmu_dir)
    assert f1 == f2 and all(Path(d).is_dir() for d in f1.values())
    assert np.array_equal(first, second)
    # against a fresh extraction of the same files: the folders forgotten, extracted again
    with fc._cleanup_lock:
        for key in [k for k in fc._reusable if Path(k[0]).parent == fmu_dir.resolve()]:
            fc._reusable.pop(key)
    third, f3 = _run(fmu_dir)
    assert not set(f3.values()) & set(f1.values())
    assert np.array_equal(first, third)


def test_only_a_normally_ended_instance_of_the_unchanged_file_leaves_its_folder(fmus, tmp_path):
    from railcosim.orchestrator.fmu_component import FmuComponent

    wind = tmp_path / "WindFmu.fmu"
    shutil.copy2(fmus["WindFmu"], wind)
    a = FmuComponent("a", wind)
    a.setup(0.0)
    a.initialize()
    b = FmuComponent("b", wind)
    b.setup(0.0)
    b.initialize()
    assert a._unzip != b._unzip  # two instances alive: two folders
    folder_a, folder_b = a._unzip, b._unzip
    b._failed = True  # as after an fmi2Error: freed without fmi2Terminate, its folder not offered
    b.terminate()
    a.terminate()
    c = FmuComponent("c", wind)
    c.setup(0.0)
    try:
        assert c._unzip == folder_a
    finally:
        c.terminate()
    st = os.stat(wind)
    os.utime(wind, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # the file changed: extracted anew
    d = FmuComponent("d", wind)
    d.setup(0.0)
    try:
        assert d._unzip not in (folder_a, folder_b)
    finally:
        d.terminate()


def test_the_model_description_is_read_again_when_the_file_changes(fmus, tmp_path):
    wind = tmp_path / "WindFmu.fmu"
    shutil.copy2(fmus["WindFmu"], wind)
    first = fc.model_description(wind)
    assert fc.model_description(str(wind)) is first  # the same file as it was: read once
    shutil.copy2(fmus["TrackFmu"], wind)  # another FMU under the same name: its own description
    st = os.stat(wind)
    os.utime(wind, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    second = fc.model_description(wind)
    assert second is not first and second.coSimulation.modelIdentifier != first.coSimulation.modelIdentifier
