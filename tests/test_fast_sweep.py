"""The master's compiled sweep over FMUs (``orchestrator/fast_sweep.py``) against its Python sweep.

The second method is the master's own Python sweep (``RAILCOSIM_MASTER_SWEEP=python``): the same FMI calls made
one by one through ctypes. The paper's case through the FMUs, with the iterated master (one sweep a step with
the predictive coupling) and with Jacobi, must give the same interface and the same recorded results, bit for
bit; an FMU's refusal of an input must end the run with the same error. The statuses (warning, discard with
terminate, error, fatal) and a non-finite output are run through both sweeps in ``tests/test_fmi_stop.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from railcosim.orchestrator import fast_sweep
from railcosim.orchestrator.master import Execution, Recorder
from railcosim.orchestrator.runner import build_components, build_system, make_master
from railcosim.orchestrator.scenario import load_scenario

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
SETS = ["simulation.stop_time_s=0.2", "assessment.transient_s=0.0"]


def _interfaces(fmu_dir: Path, sets: list[str], monkeypatch, sweep: str) -> tuple[np.ndarray, list, bool]:
    if sweep == "python":
        monkeypatch.setenv(fast_sweep.SWEEP_ENV, "python")
    else:
        monkeypatch.delenv(fast_sweep.SWEEP_ENV, raising=False)
    scen = load_scenario(ROOT / "scenarios" / "xu2006.toml", sets)
    comps = build_components(scen, "fmu", fmu_dir)
    obs = Recorder(interface=True)
    master = make_master(scen)
    ex = Execution(build_system(scen, comps), master, scen.step_size_s, t0=scen.start_time_s, observers=[obs],
                   observe={"vehicle": ["lift_off", "carbody_Y"]})
    try:
        ex.run(scen.n_steps)
        last = [ex.last_outputs(c.name)[1].copy() for c in comps]
    finally:
        ex.terminate()
    return np.array(obs.interfaces), last, master._fast is not None


@pytest.mark.parametrize("algorithm", ["gauss-seidel-iterative", "jacobi"])
def test_the_compiled_sweep_gives_the_python_sweeps_interface_bit_for_bit(fmus, monkeypatch, algorithm):
    fmu_dir = Path(fmus["VehicleFmu"]).parent
    sets = SETS + ([] if algorithm == "gauss-seidel-iterative" else ['algorithm.name="jacobi"', 'algorithm.acceleration="none"'])
    fast, fast_last, used = _interfaces(fmu_dir, sets, monkeypatch, "compiled")
    slow, slow_last, unused = _interfaces(fmu_dir, sets, monkeypatch, "python")
    assert used and not unused
    assert fast.shape == slow.shape and fast.shape[0] == 201
    assert np.array_equal(fast, slow)
    assert all(np.array_equal(a, b) for a, b in zip(fast_last, slow_last))
    # not a constant: the interface moves (the wheel forces change with the irregularities)
    assert np.ptp(fast[1:], axis=0).max() > 0.0


def test_an_fmu_refusing_an_input_ends_both_sweeps_with_the_same_error(fmus, monkeypatch):
    """The track FMU given a NaN wheel force refuses it in fmi2SetReal (fmi2Error with its message): both sweeps
    raise the same FmuError, after the same components' steps (the same last outputs)."""
    from railcosim.orchestrator.fmu_component import FmuError

    fmu_dir = Path(fmus["VehicleFmu"]).parent
    errors = []
    for sweep in ("compiled", "python"):
        if sweep == "python":
            monkeypatch.setenv(fast_sweep.SWEEP_ENV, "python")
        scen = load_scenario(ROOT / "scenarios" / "xu2006.toml", SETS)
        comps = build_components(scen, "fmu", fmu_dir)
        master = make_master(scen)
        ex = Execution(build_system(scen, comps), master, scen.step_size_s, t0=scen.start_time_s)
        try:
            ex.initialize()
            ex.step()
            before = [np.asarray(ex.last_outputs(c.name)[1]).copy() for c in comps]
            assert (master._fast is not None) == (sweep == "compiled")
            names = [c.name for c in comps]
            track = names.index("track")
            assert names.index("wind") < track  # the sweep order: the wind FMU's step comes first and succeeds
            sys_ = master.system
            k = next(k for k, p in zip(sys_.input_index[track], sys_.input_names[track]) if p.endswith("left_Fy"))
            master.u[k] = math.nan  # a wheel force from the vehicle that is not a number
            with pytest.raises(FmuError) as err:
                ex.step()
            after = [np.asarray(ex.last_outputs(c.name)[1]).copy() for c in comps]
            errors.append((str(err.value), err.value.status, [not np.array_equal(a, b) for a, b in zip(before, after)]))
        finally:
            ex.terminate()
    (a, sa, ma), (b, sb, mb) = errors
    assert a == b and sa == sb == 3
    assert "fmi2SetReal returned fmi2Error" in a and "ws1_left_Fy = nan is not finite" in a
    assert ma == mb == [n == "wind" for n in names]  # the wind stepped and was read, nothing else


def test_the_python_sweep_runs_where_a_component_is_not_an_fmu(tmp_path):
    """In process (Python components), no compiled sweep."""
    scen = load_scenario(ROOT / "scenarios" / "xu2006.toml", SETS)
    master = make_master(scen)
    ex = Execution(build_system(scen, build_components(scen, "in-process", tmp_path)), master, scen.step_size_s,
                   t0=scen.start_time_s)
    try:
        ex.initialize()
        assert master._fast is None
        assert fast_sweep.describe(master) == "Python (wind is not an FMU)"  # what summary.json says
    finally:
        ex.terminate()


def test_a_method_replaced_on_the_instance_keeps_the_python_sweep(fmus):
    """A wrapper put on an FMU component's do_step (a benchmark's timer, a test's spy) is honoured."""
    scen = load_scenario(ROOT / "scenarios" / "xu2006.toml", SETS)
    comps = build_components(scen, "fmu", Path(fmus["VehicleFmu"]).parent)
    calls = []
    vehicle = next(c for c in comps if c.name == "vehicle")
    step = vehicle.do_step
    vehicle.do_step = lambda t, h: (calls.append(t), step(t, h))
    master = make_master(scen)
    ex = Execution(build_system(scen, comps), master, scen.step_size_s, t0=scen.start_time_s)
    try:
        ex.run(3)
        assert master._fast is None and len(calls) == 3
    finally:
        ex.terminate()
