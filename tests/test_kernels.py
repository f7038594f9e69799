"""The compiled kernels of the vehicle's and the track's predictive step against the numpy reference they were
written from (:mod:`railcosim.models.kernels`), in process and inside FMUs built with and without a compiler.

The reference is the second method here: the kernels are a re-implementation in C of the same formulas, so
every output of 3 s of the paper's case (the wheel forces, the rail motions and the rail model the track
publishes, the Newton iteration counts) must agree to rounding, on the elastic and the rigid track (each with its
kernel), with the 27- and the 31-DOF vehicle. The iteration counts agreeing step for step also checks the compiled contact
Jacobian: the chord iteration converges to the same forces with a wrong Jacobian, only in other counts.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from railcosim.models import kernels
from railcosim.orchestrator.master import Execution
from railcosim.orchestrator.runner import build_components, build_system, make_master
from railcosim.orchestrator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
REL_TOL = 1e-10
"""Largest difference of an output over the run, relative to the largest magnitude of that output."""


def _run(scenario: Path, sets: list[str], steps: int, monkeypatch, impl: str):
    monkeypatch.setenv(kernels.KERNELS_ENV, impl)
    scen = load_scenario(scenario, sets)
    comps = build_components(scen, "in-process", None)
    ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
    ex.initialize()
    by_name = {c.name: c for c in comps}
    out = {c.name: [] for c in comps}
    for _ in range(steps):
        ex.step()
        for c in comps:
            out[c.name].append(c._y.copy())
    ex.terminate()
    return by_name, {k: np.array(v) for k, v in out.items()}


def _worst(got: np.ndarray, ref: np.ndarray) -> float:
    """Largest difference relative to the largest magnitude, per column (per output), over rows (steps)."""
    got, ref = np.atleast_2d(got), np.atleast_2d(ref)
    scale = np.abs(ref).max(axis=0)
    return float((np.abs(got - ref).max(axis=0) / np.where(scale > 0, scale, 1.0)).max())


def _worst_state(got: np.ndarray, ref: np.ndarray, nv: int) -> float:
    """:func:`_worst` of a track window's state ``S`` [2, 4n] by block: each state's V, A, X and scratch, each
    plane (vertical DOF ``0 .. nv - 1``, lateral the rest), relative to the block's largest magnitude. (Element
    by element would compare the far field's values, some 1e-25 of their block's, where any other order of a
    sum differs in the leading digits, and the kernel's sums are ordered for speed.)"""
    n = got.shape[1] // 4
    worst = 0.0
    for b in range(4):
        for lo, hi in ((0, nv), (nv, n)):
            g, r = got[:, b * n + lo:b * n + hi], ref[:, b * n + lo:b * n + hi]
            scale = np.abs(r).max(axis=1, keepdims=True)
            worst = max(worst, float((np.abs(g - r) / np.where(scale > 0, scale, 1.0)).max()))
    return worst


def _compiled(comp) -> bool:
    if hasattr(comp, "_kernels"):
        return any(k is not None for k in comp._kernels.values())
    return getattr(comp, "_kernel", None) is not None


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["xu2006.toml", "xu2006-rigid.toml"])
@pytest.mark.parametrize("yaw", [False, True], ids=["27dof", "31dof"])
def test_kernels_reproduce_the_numpy_reference_over_3_s_of_the_papers_case(scenario, yaw, monkeypatch):
    assert kernels.library() is not None, f"the compiled kernels are needed here: {kernels.status()}"
    sets = ["simulation.stop_time_s=3.0", "assessment.transient_s=0.0", f"vehicle.wheelset_yaw={str(yaw).lower()}"]
    path = ROOT / "scenarios" / scenario
    ref_comps, ref = _run(path, sets, 3000, monkeypatch, "numpy")
    got_comps, got = _run(path, sets, 3000, monkeypatch, "compiled")
    assert not any(_compiled(c) for c in ref_comps.values())
    assert _compiled(got_comps["vehicle"])
    assert _compiled(got_comps["track"])
    if scenario == "xu2006.toml":  # the window moved (the kernel's copies of its factor and operator still hold)
        assert got_comps["track"].origin > 0
    for name, comp in got_comps.items():
        scale = np.abs(ref[name]).max(axis=0)
        rel = np.abs(got[name] - ref[name]).max(axis=0) / np.where(scale > 0, scale, 1.0)
        worst = int(np.argmax(rel))
        assert rel[worst] <= REL_TOL, f"{name}.{comp._out_names[worst]}: {rel[worst]:.2e}"
    veh = got_comps["vehicle"]
    its = got["vehicle"][:, veh._out_pos["newton_iterations"]]
    np.testing.assert_array_equal(its, ref["vehicle"][:, veh._out_pos["newton_iterations"]])
    assert its.min() >= 2  # the iteration ran (a step that stops at its start would agree trivially)
    fy = got["vehicle"][:, veh.output_index([f"ws{w}_{s}_Fy" for w in range(1, 5) for s in ("left", "right")])]
    assert 3e5 < fy.sum(axis=1).mean() < 5e5  # the wheels carry the car's ~4e5 N: the case is the real one


def test_the_track_kernels_layouts_of_its_operator_and_factor_hold_them_exactly():
    """:func:`kernels.rhs_operator_stencils` (the three blocks on one pattern, the rows that are the same as one
    stencil) and
    :func:`kernels.factor_bands` (each plane's bandwidth in the shared band) hold what they were made from."""
    import scipy.linalg as sla
    import scipy.sparse as sp

    rng = np.random.default_rng(3)
    n, nv = 40, 24
    first = sp.diags((np.arange(n) < 8).astype(float))  # rows of their own: the first 8, the last 2
    blocks = [first @ sp.random(n, n, density=0.15, random_state=rng, format="csr") for _ in range(3)]
    blocks[2] = blocks[2] + sp.eye(n)  # another pattern than the other two
    stencil = sp.diags([1.5, -2.0, 0.5], [-1, 0, 2], shape=(n, n))  # the others' rows are the same
    A = sp.hstack([blocks[0] + stencil, blocks[1], blocks[2] + 3 * stencil], format="csr")
    tptr, offs, vals, rptr, rows = kernels.rhs_operator_stencils(A.indptr, A.indices, A.data, n)
    assert sorted(rows.tolist()) == list(range(n)) and len(tptr) == len(rptr) and len(tptr) - 1 <= 8 + 2 + 1
    dense = np.zeros((n, 3 * n))
    for t in range(len(tptr) - 1):
        for i in rows[rptr[t]:rptr[t + 1]]:
            for q in range(tptr[t], tptr[t + 1]):
                dense[i, i + offs[q] + n * np.arange(3)] += vals[q]
    np.testing.assert_array_equal(dense, A.toarray())
    u, bl = 5, 3  # a lateral block of a smaller bandwidth inside the shared band
    K = np.zeros((n, n))
    for lo, hi, b in ((0, nv, u), (nv, n, bl)):
        for d in range(b + 1):
            K[range(lo, hi - d), range(lo + d, hi)] = rng.uniform(0.1, 1.0, hi - lo - d)
    K = K + K.T + 4 * u * np.eye(n)
    ab = np.zeros((u + 1, n))
    for d in range(u + 1):
        ab[u - d, d:] = np.diag(K, d)
    fac = sla.cholesky_banded(ab, lower=False)
    assert kernels.factor_bands(fac.T, nv) == [u, bl]
    assert kernels.factor_bands(fac.T, n) == [u, 0]


def test_the_track_kernels_substitutions_with_other_bands_reproduce_the_reference(monkeypatch):
    """The banded substitutions for bands other than the track model's (9, 6), which the kernel has unrolled:
    the lateral band given as the shared 9 (U's entries beyond 6 are zeros) takes the general path."""
    assert kernels.library() is not None, kernels.status()
    scen = load_scenario(ROOT / "scenarios" / "xu2006.toml", ["simulation.stop_time_s=0.3", "assessment.transient_s=0.0"])
    out = {}
    for impl in ("numpy", "compiled"):
        monkeypatch.setenv(kernels.KERNELS_ENV, impl)
        comps = build_components(scen, "in-process", None)
        ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
        ex.initialize()
        tr = {c.name: c for c in comps}["track"]
        if impl == "compiled":
            assert list(tr._kernel._s.band) == [9, 6]
            tr._kernel._s.band[1] = tr._kernel._s.u_band
        out[impl] = []
        for _ in range(250):
            ex.step()
            out[impl].append(tr._y.copy())
        ex.terminate()
    assert _worst(np.array(out["compiled"]), np.array(out["numpy"])) <= REL_TOL


def test_a_track_step_the_kernel_hands_back_runs_the_reference(monkeypatch):
    """The first step after the static initialisation is the reference's (static correction): the kernel hands
    it back untouched, and the state after it equals the reference's."""
    assert kernels.library() is not None, kernels.status()
    sets = ["simulation.stop_time_s=0.01", "assessment.transient_s=0.0"]
    path = ROOT / "scenarios" / "xu2006.toml"
    ref_comps, ref = _run(path, sets, 3, monkeypatch, "numpy")
    got_comps, got = _run(path, sets, 3, monkeypatch, "compiled")
    tr = got_comps["track"]
    assert tr._kernel is not None and not tr.first
    assert _worst(got["track"], ref["track"]) <= REL_TOL
    assert _worst_state(tr.win.S, ref_comps["track"].win.S, tr.win.nv) <= REL_TOL


def test_numpy_requested_is_stated_and_the_subsystems_run_the_reference(monkeypatch):
    monkeypatch.setenv(kernels.KERNELS_ENV, "numpy")
    assert kernels.library() is None
    assert kernels.status() == f"numpy reference ({kernels.KERNELS_ENV}=numpy)"


@pytest.mark.integration
def test_fmus_built_without_a_compiler_run_the_reference_and_say_so(fmus, tmp_path, monkeypatch, capfd):
    """Built with ``CC`` naming no compiler: the build warns, the FMUs carry no library and record why, their
    modelDescription says so, a run through them states it (summary and stderr) and gives the compiled FMUs'
    results to rounding."""
    from railcosim.orchestrator import build
    from railcosim.orchestrator.runner import run_scenario

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.warns(UserWarning) as caught:
        plain = build.build_fmus(tmp_path / "plain")
    assert any("kernels not compiled" in str(w.message) for w in caught)
    with zipfile.ZipFile(plain["VehicleFmu"]) as z:
        names = z.namelist()
        desc = z.read("modelDescription.xml").decode()
    assert not any(n.endswith(".so") and "/models/csrc/" in n for n in names)
    assert "Vehicle and track steps: numpy reference, slower: built without compiled kernels (no C compiler" in desc
    with zipfile.ZipFile(fmus["VehicleFmu"]) as z:
        assert any(n.endswith(kernels.library_name()) for n in z.namelist())
        assert "Vehicle and track steps: compiled C kernels." in z.read("modelDescription.xml").decode()
    monkeypatch.delenv("CC")
    sets = ["simulation.stop_time_s=0.05", "assessment.transient_s=0.0"]
    scen = ROOT / "scenarios" / "xu2006.toml"
    slow = run_scenario(scen, sets, tmp_path / "slow", mode="fmu", progress=False, fmu_dir=tmp_path / "plain",
                        report=False)
    err = capfd.readouterr().err
    assert "railcosim: note: vehicle and track steps: numpy reference, slower" in err
    assert slow["kernels"]["vehicle"].startswith("numpy reference, slower: built without compiled kernels")
    fast = run_scenario(scen, sets, tmp_path / "fast", mode="fmu", progress=False, fmu_dir=Path(fmus["VehicleFmu"]).parent,
                        report=False)
    assert fast["kernels"] == {"vehicle": "compiled C kernels", "track": "compiled C kernels"}
    a = np.load(tmp_path / "slow" / "results.npz")
    b = np.load(tmp_path / "fast" / "results.npz")
    keys = [k for k in a.files if a[k].dtype.kind == "f" and a[k].ndim >= 1]
    assert keys
    for k in keys:
        scale = max(float(np.abs(a[k]).max()), 1e-30)
        assert float(np.abs(a[k] - b[k]).max()) <= REL_TOL * scale, k
