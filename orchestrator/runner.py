"""Run a scenario: build the components (FMUs or in-process), wire the system, step it, record, assess.

One composer, no physics in it: :func:`run_scenario` takes a scenario file, the ``--set`` overrides and
an output directory, and writes

* ``results.npz`` (self-describing: channel arrays, units, descriptions, metadata; ``results.csv`` on
  request), flushed atomically every ``record.flush_every_steps`` macro steps, on failure and on
  SIGINT/SIGTERM, so a killed run keeps its history up to the last flush;
* ``coupling.npz``: iterations and relative interface residual of every macro step;
* ``summary.json`` (written last, atomically): timing, coupling statistics, maxima of the recorded
  channels and the safety and comfort indices;
* ``scenario.toml``: the scenario as run (overrides included), and ``report.md`` with its figures.

A failure of the coupling (non-convergence, non-finite values) or of a component, or a vehicle leaving
the physical bounds of ``[bounds]`` (:class:`BoundsMonitor`), stops the run with a :class:`RunFailed`
message giving the time, the component, the residual history and where the partial results are; the
message and the traceback are kept in ``error.json``. SIGINT or SIGTERM stops it after the current macro
step with :class:`RunInterrupted` (status ``interrupted`` in ``summary.json``; the CLI exits 128 + the
signal number: 130, 143). A component that ends the simulation (FMI: ``fmi2Discard`` with terminateSimulation)
ends the run there as a finished run: status ``terminated``, ``summary["terminated"]`` says who, when and why,
the results up to there are kept and assessed (``docs/reference/fmi-stop-semantics.md``). FMU warnings are
listed in ``summary["warnings"]``.
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import tempfile
import threading
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from railcosim.models.conventions import SIDES
from railcosim.models.errors import InputError
from railcosim.orchestrator import fast_sweep
from railcosim.orchestrator.results import Recorder, atomic_write_text, to_json
from railcosim.orchestrator.roles import (
    VEHICLE,
    WHEEL_FORCE,
    WIND,
    read_static_loads,
    role_value,
    scenario_roles,
    static_wheel_load,
    vehicle_model_values,
)
from railcosim.orchestrator.scenario import Scenario, load_scenario

FMU_OF_TYPE = {"vehicle": "VehicleFmu", "track": "TrackFmu", "rigid-track": "RigidTrackFmu", "wind": "WindFmu",
               "coupler": "CouplerFmu"}
ERROR_FILE = "error.json"


class RunFailed(RuntimeError):
    """A run stopped before its end; the message says when, where, why and where the partial results are.

    ``traceback`` holds the traceback of the exception behind it (empty if none), ``error_file`` the
    ``error.json`` written."""

    def __init__(self, message: str, traceback_text: str = "", error_file: Path | None = None):
        super().__init__(message)
        self.traceback = traceback_text
        self.error_file = error_file


class RunInterrupted(RuntimeError):
    """A run stopped by SIGINT or SIGTERM after its current macro step; ``signum`` is the signal."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = int(signum)


class OutOfBounds(RuntimeError):
    """The vehicle left the physical bounds of the scenario's ``[bounds]``."""


class _StopSignals:
    """While active, SIGINT and SIGTERM only set :attr:`signum`; the run loop stops after its macro step.

    Raising from a signal handler would land inside whichever component is stepping (an FMU turns it
    into its own failure); a flag is checked between steps instead. A second signal gets the default
    behaviour back (SIGINT: KeyboardInterrupt at once; SIGTERM: the process ends). Only in the main
    thread (elsewhere Python delivers no signals); elsewhere a KeyboardInterrupt still stops the run.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum, frame) -> None:
        self.signum = signum
        for sig, old in self._old.items():  # a second signal acts at once
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        if signum == signal.SIGINT:
            signal.signal(signal.SIGINT, signal.default_int_handler)

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.getsignal(sig)
                signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old.clear()


class BoundsMonitor:
    """Observer that stops a run whose vehicle leaves the physical bounds of ``[bounds]``.

    Read after every macro step from each vehicle's outputs (the recorded ``ws{k}_Y``, ``ws{k}_{side}_Fy`` and
    ``lift_off``):

    * a wheel-set's vertical displacement from static equilibrium beyond
      ``max_wheelset_displacement_m`` (m);
    * every wheel of the vehicle out of contact (``lift_off`` = 2 × wheel-sets) for longer than
      ``max_all_wheels_off_s`` (s);
    * every wheel on one side out of contact (their vertical forces zero: the vehicle overturns on the other
      side's wheels) for longer than ``max_side_wheels_off_s`` (s).

    With ``allow_out_of_bounds`` the first violation of each kind is noted in :attr:`notes` (the
    summary's ``bounds_exceeded``) and the run goes on; otherwise :class:`OutOfBounds` is raised.
    The defaults and their reasons are in :data:`railcosim.orchestrator.scenario.BOUNDS_SETTINGS`.
    """

    def __init__(self, bounds: Mapping[str, Any], components: Sequence, latest=None, roles: Mapping | None = None):
        """``latest(name)``, if given, returns ``(names, values)`` of the outputs of component ``name`` as the
        master last read them (:meth:`.master.Execution.last_outputs`, with :attr:`watched` among its
        ``observe``): the monitor takes them from there instead of reading them again. ``roles``, if given,
        ``{component name: ComponentRoles}`` (:mod:`railcosim.orchestrator.roles`): a component's ports by their
        contract names (an FMU's role map); without it, the ports of those names."""
        self.latest = latest
        self._pos_cache: dict[str, np.ndarray | bool] = {}
        self.max_y = float(bounds["max_wheelset_displacement_m"])
        self.max_off = float(bounds["max_all_wheels_off_s"])
        self.max_side = float(bounds["max_side_wheels_off_s"])
        self.allow = bool(bounds["allow_out_of_bounds"])
        self.notes: dict[str, str] = {}
        self._watch = []
        for comp in components:
            try:
                outs = list(comp.output_names())
            except Exception:  # noqa: BLE001 - a component without a port list is not watched
                continue
            r = (roles or {}).get(comp.name)
            out_set = frozenset(outs)

            def own(contract: str, r=r, out_set=out_set) -> str | None:  # the component's output of a contract name
                name = r.port(contract) if r is not None else contract
                return name if name in out_set else None

            ks = [k for k in range(1, 100) if own(f"ws{k}_Y")]
            if ks and own("lift_off"):
                sides = [[own(f"ws{k}_{side}_Fy") for k in ks] for side in SIDES]
                sides = sides if all(n for ns in sides for n in ns) else []
                names = [own(f"ws{k}_Y") for k in ks] + [n for ns in sides for n in ns] + [own("lift_off")]
                handle = comp.output_index(names) if hasattr(comp, "output_index") else None
                self._watch.append((comp, names, len(ks), bool(sides), handle))
        self._off_since: dict[str, float | None] = {c.name: None for c, *_ in self._watch}
        self._side_since: dict[tuple[str, str], float | None] = {(c.name, s): None for c, *_ in self._watch
                                                                 for s in SIDES}

    @property
    def watched(self) -> dict[str, list[str]]:
        """``{component name: output ports}`` the monitor reads after every step."""
        return {comp.name: names for comp, names, *_ in self._watch}

    def _from_latest(self, name: str, names: list[str]) -> np.ndarray | None:
        if self.latest is None:
            return None
        rec_names, values = self.latest(name)
        pos = self._pos_cache.get(name)
        if pos is None:  # positions resolved once; False: the master does not read all of them (not Real)
            where = {k: i for i, k in enumerate(rec_names)}
            pos = self._pos_cache[name] = (np.array([where[k] for k in names], dtype=np.intp)
                                           if all(k in where for k in names) else False)
        return None if pos is False else values[pos]

    def _violate(self, kind: str, message: str) -> None:
        if not self.allow:
            raise OutOfBounds(message + " (set bounds.allow_out_of_bounds = true to let the run go on)")
        self.notes.setdefault(kind, message)

    def _too_long(self, since: float, t: float, limit: float) -> bool:
        return t - since > limit + 1e-9 * max(limit, 1e-3)  # not on float noise

    def __call__(self, n: int, t: float, stats) -> None:
        for comp, names, n_ws, has_sides, handle in self._watch:
            vals = self._from_latest(comp.name, names)
            if vals is None:
                vals = np.asarray(comp.get_outputs(names) if handle is None else comp.get_output_values(handle), float)
            vals = vals.tolist()  # a dozen numbers: plain floats are cheaper to test than numpy reductions
            ys, off = vals[:n_ws], vals[-1]
            if max(ys) > self.max_y or min(ys) < -self.max_y:
                k = max(range(n_ws), key=lambda i: abs(ys[i]))
                where = "above" if ys[k] < 0 else "below"  # y positive downward
                self._violate("wheelset_displacement",
                              f"{comp.name}.{names[k]} = {ys[k]:.4g} m at t = {t:.6f} s: wheel-set {k + 1} is "
                              f"{abs(ys[k]):.4g} m {where} its static position, beyond "
                              f"bounds.max_wheelset_displacement_m = {self.max_y:g} m")
            n_wheels = 2 * n_ws
            if off >= n_wheels:
                since = self._off_since[comp.name]
                if since is None:
                    self._off_since[comp.name] = since = t
                if self._too_long(since, t, self.max_off):
                    self._violate("all_wheels_off",
                                  f"{comp.name}: all {n_wheels} wheels out of contact from t = {since:.6f} s to "
                                  f"t = {t:.6f} s, longer than bounds.max_all_wheels_off_s = {self.max_off:g} s")
            else:
                self._off_since[comp.name] = None
            if not has_sides:
                continue
            for j, side in enumerate(SIDES):
                key = (comp.name, side)
                if max(vals[n_ws * (1 + j):n_ws * (2 + j)]) <= 0.0:
                    since = self._side_since[key]
                    if since is None:
                        self._side_since[key] = since = t
                    if self._too_long(since, t, self.max_side):
                        other = SIDES[1 - j]
                        self._violate("side_wheels_off",
                                      f"{comp.name}: all {n_ws} {side} wheels out of contact from t = {since:.6f} s "
                                      f"to t = {t:.6f} s: the vehicle stands on its {other} wheels alone "
                                      f"(overturning), longer than bounds.max_side_wheels_off_s = {self.max_side:g} s")
                else:
                    self._side_since[key] = None


def _limit_blas() -> None:
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # threadpoolctl is a dependency; a missing BLAS info is not fatal
        pass


_FMU_CACHE: dict[str, Path] = {}


def ensure_fmus(fmu_dir: str | Path | None = None) -> Path:
    """Return a directory holding the built FMUs, building them (once per process) if needed.

    In a given ``fmu_dir`` an FMU that is missing, or was built from other code than the code as it is now
    (:func:`railcosim.orchestrator.build.is_current`), is built again: a kept folder never serves stale FMUs."""
    from railcosim.orchestrator.build import build_fmus, is_current

    if fmu_dir is not None:
        d = Path(fmu_dir)
        stale = [n for n in FMU_OF_TYPE.values() if not is_current(d / f"{n}.fmu", n)]
        if stale:
            build_fmus(d, stale)
        return d
    key = "default"
    if key not in _FMU_CACHE:
        import atexit
        import shutil

        d = Path(tempfile.mkdtemp(prefix="railcosim_fmus_"))
        atexit.register(shutil.rmtree, d, True)  # built once per process, removed when it ends
        _FMU_CACHE[key] = d
        build_fmus(d)
    return _FMU_CACHE[key]


def build_components(scen: Scenario, mode: str, fmu_dir: str | Path | None = None) -> list:
    """The scenario's components in sweep order: built-ins in process or as our FMUs; FMU files as FMUs."""
    from railcosim.fmus.base import STRUCTURAL
    from railcosim.models.subsystems import SUBSYSTEMS
    from railcosim.orchestrator.build import is_current
    from railcosim.orchestrator.fmu_component import FmuComponent

    comps = []
    built = None
    for name in scen.algorithm["order"]:
        spec = scen.components[name]
        if spec.kind == "fmu":
            comps.append(_fmu_component(spec))
        elif mode == "in-process":
            comps.append(SUBSYSTEMS[spec.kind](spec.values, name=name))
        else:
            if built is None:
                built = ensure_fmus(fmu_dir)
            where = built
            n_axles = int(spec.values.get("n_axles", 4))
            if n_axles != 4:  # the port table is fixed at build time
                where = built / f"axles{n_axles}"
                if not is_current(where / f"{FMU_OF_TYPE[spec.kind]}.fmu", FMU_OF_TYPE[spec.kind], n_axles):
                    from railcosim.orchestrator.build import build_fmus

                    build_fmus(where, [FMU_OF_TYPE[spec.kind]], n_axles=n_axles)
            params = {k: v for k, v in spec.values.items() if k not in STRUCTURAL}
            comps.append(FmuComponent(name, where / f"{FMU_OF_TYPE[spec.kind]}.fmu", params, spec.start))
    return comps


def _fmu_component(spec):
    """The FMU file of a scenario component; ports its role map renames coupled as their contract names are
    (:func:`.roles.with_contract_flags`)."""
    from railcosim.orchestrator.fmu_component import FmuComponent
    from railcosim.orchestrator.roles import roles_of, with_contract_flags

    comp = FmuComponent(spec.name, spec.fmu_path, spec.values, spec.start)
    if spec.role_map:
        declared = [n for n, v in comp.vars.items() if getattr(v, "nominal", None) not in (None, "")]
        comp.ports = with_contract_flags(comp, roles_of(spec), declared)
    return comp


def _vehicle_start_values(values: Mapping[str, Any]) -> dict[str, float]:
    """Vehicle outputs known before the vehicle is initialized (:func:`railcosim.models.start_values.vehicle_start_outputs`)."""
    from railcosim.models.start_values import vehicle_start_outputs

    return vehicle_start_outputs(values)


def build_system(scen: Scenario, components: Sequence):
    from railcosim.orchestrator.master import System

    # numbers reach the master; a string (an FMU's String input) is set by the FMU component itself
    starts = {f"{n}.{k}": float(v) for n, c in scen.components.items() for k, v in c.start.items()
              if not isinstance(v, str)}
    # A component swept before the vehicle (the wind) is initialized before the vehicle's position and
    # speed exist: give it their start values, known from the vehicle's settings.
    # The same holds for a track initialized before the vehicle (initialization_order): it starts from
    # the static wheel loads at the initial axle positions.
    # Known for every component with the vehicle role whose parameters are railcosim's vehicle model's (built in,
    # or an FMU declaring them: VehicleFmu), by the component's own port names.
    roles = scenario_roles(scen)
    known: dict[str, dict[str, float]] = {}
    for n, c in scen.components.items():
        values = vehicle_model_values(c) if roles[n].has(VEHICLE) else None
        if values is None:
            continue
        try:
            contract = _vehicle_start_values(values)
        except Exception:  # noqa: BLE001 - values the FMU itself would refuse: not known before it starts
            continue
        known[n] = {roles[n].port(k): v for k, v in contract.items() if roles[n].port(k)}
    unloaded = []
    for sc, sp, dc, dp in scen.connections:
        if sc in known and sp in known[sc] and f"{dc}.{dp}" not in starts:
            starts[f"{dc}.{dp}"] = known[sc][sp]
        elif f"{dc}.{dp}" not in starts and sc not in known and _is_vertical_wheel_force(roles[sc].contract_of.get(sp)):
            unloaded.append(f"{dc}.{dp}")
    if unloaded:
        import sys

        print(f"railcosim: note: {len(unloaded)} wheel-load inputs ({unloaded[0]}, ...) start at 0 N: their source is "
              "an FMU whose static wheel loads are not known before it is initialised; a track initialised first "
              "then starts unloaded (give components.<track>.start values, or initialise the vehicle first)",
              file=sys.stderr)
    conns = [(f"{sc}.{sp}", f"{dc}.{dp}") for sc, sp, dc, dp in scen.connections]
    return System(components, conns, starts, origin=str(scen.path))


def _is_vertical_wheel_force(contract: str | None) -> bool:
    m = WHEEL_FORCE.match(contract or "")
    return bool(m) and m.group(3) == "y"


def check_system(scen: Scenario) -> None:
    """The checks ``run`` makes after loading, short of building FMUs and stepping: the components
    (built-ins in process, FMU files from their model descriptions), the assembled system, the start
    values and the master algorithm. ``validate`` calls it.

    Raises
    ------
    InputError
        What the assembly rejects.
    """
    from railcosim.models.subsystems import SUBSYSTEMS

    comps = []
    for name in scen.algorithm["order"]:
        spec = scen.components[name]
        if spec.kind == "fmu":
            comps.append(_fmu_component(spec))
        else:
            comps.append(SUBSYSTEMS[spec.kind](spec.values, name=name))
    build_system(scen, comps)
    make_master(scen)


def make_master(scen: Scenario):
    master = _make_master(scen)
    master.initialization_order = scen.algorithm.get("initialization_order")
    return master


def _make_master(scen: Scenario):
    from railcosim.orchestrator.master import make_algorithm

    alg = scen.algorithm
    if alg["name"] == "gauss-seidel-iterative":
        opts: dict[str, Any] = {}
        if alg["acceleration"] == "aitken" and "aitken_initial_relaxation" in alg:
            opts["omega0"] = alg["aitken_initial_relaxation"]
        if alg["acceleration"] == "iqn-ils" and "iqn_reuse" in alg:
            opts["reuse"] = alg["iqn_reuse"]
        return make_algorithm(alg["name"], tolerance=alg["tolerance"], max_iterations=alg["max_iterations"],
                              acceleration=alg["acceleration"], acceleration_options=opts,
                              extrapolate=alg["extrapolate"], residual=alg["residual"])
    return make_algorithm(alg["name"], extrapolate=alg["extrapolate"])


def _channel_names(scen: Scenario) -> tuple[list[tuple[str, str]], list[str]]:
    chans = scen.recorded_channels()
    ports = [p for _, p in chans]
    dup = {p for p in ports if ports.count(p) > 1}
    names = [f"{c}.{p}" if p in dup else p for c, p in chans]
    return chans, names


def _static_wheel_load(scen: Scenario) -> float | None:
    """Mean static wheel load [N] under gravity of the scenario's first vehicle that carries railcosim's vehicle
    model, from its parameters (a run's summary takes P0 from the vehicle's ports instead: _summary)."""
    from railcosim.models.vehicle import VehicleModel

    for name, r in scenario_roles(scen).items():
        values = vehicle_model_values(scen.components[name]) if r.has(VEHICLE) else None
        if values is not None:
            return float(np.mean(VehicleModel.from_values(values).static_wheel_loads()))
    return None


def _role_number(scen: Scenario, roles: Mapping, names: Sequence[str], contract: str) -> float | None:
    """The first of the named components' value of a contract parameter (orchestrator.roles), as a number."""
    for n in names:
        v = role_value(scen.components[n], contract, roles[n])
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    return None


def run_scenario(scenario: str | Path, sets: Sequence[str] | Mapping[str, Any] = (), out_dir: str | Path = "out/run",
                 *, mode: str = "fmu", csv: bool = False, progress: bool = True, fmu_dir: str | Path | None = None,
                 report: bool = True, overwrite: bool = False, require_assessment: bool = False) -> dict[str, Any]:
    """Run one scenario end to end; return the summary (also written to ``out_dir/summary.json``).

    Parameters
    ----------
    scenario, sets
        The scenario file and its ``--set`` overrides.
    out_dir
        Output folder; one holding another run's results is refused unless ``overwrite``, which
        clears it first (:func:`railcosim.orchestrator.results.prepare_output_dir`).
    mode, csv, progress, fmu_dir, report
        As the CLI's ``run`` options.

    Raises
    ------
    InputError
        Bad scenario, overrides, mode or output folder (before anything runs).
    RunFailed
        The run stopped early (coupling, component, physical bounds); partial results are kept.
    RunInterrupted
        SIGINT or SIGTERM; partial results are kept.
    """
    _limit_blas()
    if mode not in ("fmu", "in-process"):
        raise InputError(f"--mode: expected fmu or in-process, got {mode!r}")
    scen = load_scenario(scenario, list(sets) if not isinstance(sets, Mapping) else dict(sets))
    if require_assessment:
        from railcosim.orchestrator.validate import assessment_problems

        found = assessment_problems(scen)
        if found:
            raise InputError(found)
    from railcosim.orchestrator.locks import claim_output

    # the folder is locked for the whole run; --overwrite clears it only once the components are built and
    # initialised (claim.commit below): a refused run leaves the earlier results as they were
    with claim_output(out_dir, "run", overwrite=overwrite) as claim:
        return _run_claimed(scen, claim, mode=mode, csv=csv, progress=progress, fmu_dir=fmu_dir, report=report)


def _run_claimed(scen: Scenario, claim, *, mode: str, csv: bool, progress: bool, fmu_dir, report: bool
                 ) -> dict[str, Any]:
    """:func:`run_scenario` in its claimed output folder."""
    from railcosim.orchestrator.master import CouplingError, Execution, port_type
    from railcosim.orchestrator.master import Recorder as StatsRecorder
    from railcosim.orchestrator.scenario import dump_scenario

    out = claim.path
    chans, names = _channel_names(scen)
    comps = build_components(scen, mode, fmu_dir)
    system = build_system(scen, comps)
    comp_of = {c.name: c for c in comps}
    text = [port_type(comp_of[c], p) == "String" for c, p in chans]  # String outputs: string channels
    by_comp: dict[str, list[str]] = {}
    by_comp_text: dict[str, list[str]] = {}
    for (c, p), is_text in zip(chans, text):
        (by_comp_text if is_text else by_comp).setdefault(c, []).append(p)
    units = [scen.components[c].units.get(p, "") for (c, p), t in zip(chans, text) if not t]
    meta = {"scenario": str(scen.path), "mode": mode, "step_size_s": scen.step_size_s, "record_every": scen.record["every"]}
    rec = Recorder([n for n, t in zip(names, text) if not t], units, meta=meta, path=out / "results.npz",
                   string_channels=[n for n, t in zip(names, text) if t])
    stats = StatsRecorder()
    every = int(scen.record["every"])
    flush_every = int(scen.record["flush_every_steps"])
    flush_interval = float(scen.record["flush_interval_s"])
    last_flush = [-math.inf]
    order = list(by_comp)
    # the recorded outputs are read by the master with each component's connected ones (one FMI call per
    # component and step, Execution's observe); the recorder takes them from there
    gather: dict[str, tuple[bool, Any]] = {}

    def record(n: int, t: float, st) -> None:
        if n % every == 0:
            if not gather:  # positions in the master's reads, resolved at the first record
                for c in order:
                    read = {p: j for j, p in enumerate(ex.last_outputs(c)[0])}
                    # a component with a channel the master does not read (not Real) is read here, as before
                    gather[c] = ((True, np.array([read[p] for p in by_comp[c]], dtype=np.intp))
                                 if all(p in read for p in by_comp[c]) else (False, comp_of[c].output_index(by_comp[c])))
            parts = [ex.last_outputs(c)[1][g] if from_master else comp_of[c].get_output_values(g)
                     for c, (from_master, g) in gather.items()]
            vals = np.concatenate(parts) if order else ()
            rec.record(t, vals, [v for c, ps in by_comp_text.items() for v in comp_of[c].get_strings(ps)])
        if n and n % flush_every == 0 and time.perf_counter() - last_flush[0] >= flush_interval:
            rec.flush()
            _write_coupling(out, stats)
            last_flush[0] = time.perf_counter()

    roles = scenario_roles(scen)
    bounds = BoundsMonitor(scen.bounds, comps, roles=roles)
    static_loads: dict[str, Any] = {}  # each vehicle's static wheel loads, read once it is initialised
    # what the recorder and the bounds monitor read, read by the master with the connected outputs
    observe = {c: list(dict.fromkeys(by_comp.get(c, []) + bounds.watched.get(c, [])))
               for c in dict.fromkeys([*by_comp, *bounds.watched])}
    master = make_master(scen)
    ex = Execution(system, master, scen.step_size_s, t0=scen.start_time_s, observers=[stats, record, bounds],
                   observe=observe)
    bounds.latest = ex.last_outputs
    n_steps = scen.n_steps
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", desc=f"{scen.path.name} [{mode}]", mininterval=1.0, leave=False)
    t_wall = time.perf_counter()
    failure: str | None = None
    tb = ""
    status = "failed"
    input_error: InputError | None = None
    init_failure: BaseException | None = None
    stop = _StopSignals()
    with stop:  # a signal while the components start is a flag as well (raised inside an FMU, it would be its failure)
        from railcosim.orchestrator.validate import initialize

        try:  # the components' own checks (an FMU's refusal of its parameters included): bad input found here
            initialize(ex, scen)  # leaves the folder as it was
        except InputError:
            _free(ex, comps)
            if bar is not None:
                bar.close()
            raise
        except Exception as exc:  # noqa: BLE001 - a component failed to start: reported as the run's failure below
            init_failure = exc
    if stop.signum is not None:  # interrupted before the first step: the folder left as it was
        _free(ex, comps)
        if bar is not None:
            bar.close()
        raise RunInterrupted(f"interrupted by {signal.Signals(stop.signum).name} while the components started; "
                             f"{out} left as it was", stop.signum)
    claim.commit()  # --overwrite: the earlier results go now, every check having passed
    atomic_write_text(out / "scenario.toml", dump_scenario(scen))
    atomic_write_text(out / "summary.json", to_json({"scenario": str(scen.path), "mode": mode,
                                                     "status": "running"}, indent=2))
    with stop:
        try:
            if init_failure is not None:
                raise init_failure
            static_loads.update({c.name: read_static_loads(c, roles[c.name]) for c in comps
                                 if roles[c.name].has(VEHICLE)})
            # everything alive now (modules, models, tables) lives as long as the run: left out of the cyclic
            # garbage collector's scans, whose full passes over it otherwise cost 7-10 % of the paper's case
            # (benchmarks/bench_xu2006.py); given back to it when the run ends
            gc.freeze()
            for k in range(n_steps):
                if stop.signum is not None:
                    break
                if ex.step() is None:  # a component ended the simulation (FMI terminateSimulation): finished
                    break
                if bar is not None and k % 100 == 99:
                    bar.update(100)
            if stop.signum is not None:
                status = "interrupted"
                failure = (f"interrupted by {signal.Signals(stop.signum).name} at t = {ex.time:.6f} s "
                           f"(macro step {ex.n})")
        except KeyboardInterrupt:
            stop.signum = stop.signum or signal.SIGINT
            status = "interrupted"
            failure = f"interrupted by SIGINT at t = {ex.time:.6f} s (macro step {ex.n})"
        except CouplingError as exc:
            hist = ", ".join(f"{r:.3g}" for r in exc.residual_history[-10:])
            failure = (f"coupling failed at t = {exc.time:.6f} s (macro step {exc.step}): {exc}; "
                       f"component: {exc.component or '-'}; signal: {exc.signal or '-'}; residual history: [{hist}]")
            tb = traceback.format_exc()
        except OutOfBounds as exc:
            failure = f"left the physical bounds at macro step {ex.n}: {exc}"
        except InputError as exc:  # found only when a component starts: bad input all the same (exit 2)
            input_error = exc
            failure = "bad input: " + "; ".join(exc.problems)
        except Exception as exc:  # a component or FMU failed: keep what was computed
            from railcosim.orchestrator.validate import input_error_of

            input_error = input_error_of(exc, scen)  # an FMU's model refusing its input: bad input, as in process
            if input_error is not None:
                failure = "bad input: " + "; ".join(input_error.problems)
            else:
                failure = f"run failed at t = {ex.time:.6f} s (macro step {ex.n + 1}): {type(exc).__name__}: {exc}"
                tb = traceback.format_exc()
        finally:
            gc.unfreeze()
            if bar is not None:
                bar.close()
            wall = time.perf_counter() - t_wall
            try:  # a flush that fails (the disk full) is the run's failure, not a summary left at "running"
                rec.flush()
                _write_coupling(out, stats)
            except Exception as exc:  # noqa: BLE001 - reported as the run's failure below
                wrote = (f"writing the results failed at t = {ex.time:.6f} s (macro step {ex.n}): "
                         f"{type(exc).__name__}: {exc}")
                failure = f"{failure}; then {wrote}" if failure else wrote
                tb = tb or traceback.format_exc()
            terminate_error = None
            try:
                ex.terminate()
            except Exception as exc:  # noqa: BLE001 - reported in the summary, the results are kept
                terminate_error = f"{type(exc).__name__}: {exc}"
    sim_time = ex.n * scen.step_size_s
    try:
        summary = _summary(scen, rec, stats, sim_time, wall, mode, ex.n, static_loads)
    except Exception as exc:  # noqa: BLE001 - the summary of what was computed failed: the run's failure
        summary = {"scenario": str(scen.path), "mode": mode, "macro_steps": ex.n, "simulated_time_s": sim_time}
        wrote = f"the summary failed: {type(exc).__name__}: {exc}"
        failure = f"{failure}; then {wrote}" if failure else wrote
        tb = tb or traceback.format_exc()
    summary["kernels"] = _kernel_notes(comps)
    summary.setdefault("coupling", {})["sweep"] = fast_sweep.describe(master)  # the master's sweep: compiled or Python, and why
    if bounds.notes:
        summary["bounds_exceeded"] = bounds.notes
    if terminate_error:
        summary["terminate_error"] = terminate_error
    warned = [w for c in comps for w in getattr(c, "warnings", ())]
    if warned:  # FMU warnings (fmi2Warning), logged to stderr as they came
        summary["warnings"] = warned
        summary["warnings_not_kept"] = sum(getattr(c, "warnings_not_kept", 0) for c in comps)
    if failure:
        summary["status"] = status
        summary["error"] = failure
        _write_failed_summary(out, summary)
        where = f"partial results ({ex.n} of {n_steps} steps) in {out / 'results.npz'}"
        if status == "interrupted":
            raise RunInterrupted(f"{failure}; {where}", stop.signum or signal.SIGINT)
        if input_error is not None:
            raise input_error
        err_file = atomic_write_text(out / ERROR_FILE, to_json(
            {"error": failure, "traceback": tb, "time_s": ex.time, "macro_step": ex.n}, indent=2))
        raise RunFailed(f"{failure}\n{where}", tb, err_file)
    summary["status"] = "ok" if ex.termination is None else "terminated"
    if ex.termination is not None:  # ended by a component at ex.time: the results up to there, assessed
        summary["terminated"] = ex.termination.as_dict()
    atomic_write_text(out / "summary.json", to_json(summary, indent=2))
    if csv or scen.record.get("csv"):
        rec.to_results().to_csv(out / "results.csv")
    if report:
        report_directory(out)
    return summary


def _write_failed_summary(out: Path, summary: dict) -> None:
    """The failed run's summary; on a disk too full for it, at least its status and error in place of the
    "running" one (a few hundred bytes, written over the file that is there: no temporary file needed)."""
    try:
        atomic_write_text(out / "summary.json", to_json(summary, indent=2))
        return
    except OSError:
        pass
    short = to_json({k: summary[k] for k in ("scenario", "mode", "status", "error") if k in summary}, indent=2)
    try:
        with open(out / "summary.json", "r+", encoding="utf-8") as f:
            f.write(short)
            f.truncate()
    except OSError:
        pass  # the message reaches stderr all the same


def _free(ex, comps) -> None:
    """Terminate and free the components of a run refused at its start (FMU instances, extracted files)."""
    try:
        ex.terminate()
    except Exception:  # noqa: BLE001 - a component that failed to start may refuse fmi2Terminate
        for c in comps:
            try:
                c.terminate()
            except Exception:  # noqa: BLE001
                pass


def _write_coupling(out: Path, stats) -> None:
    tmp = out / ".coupling.tmp.npz"
    np.savez(tmp, step=np.asarray(stats.steps), time_s=np.asarray(stats.times),
             iterations=np.asarray(stats.iterations), residual=np.asarray(stats.residuals, dtype=float))
    os.replace(tmp, out / "coupling.npz")


def _kernel_notes(comps) -> dict[str, str]:
    """What steps each built-in vehicle and track, in process or as a railcosim FMU: the compiled kernels or
    the numpy reference and why (:func:`railcosim.models.kernels.status`); a fallback that was not asked for
    (``RAILCOSIM_KERNELS=numpy``) is also printed, once per run."""
    import sys

    from railcosim.models import kernels
    from railcosim.orchestrator.build import kernels_note

    notes = {}
    for c in comps:
        if getattr(c, "_make_kernel", None) is not None:  # a built-in vehicle or elastic track, in process
            notes[c.name] = kernels.status()
        elif getattr(c, "path", None) and str(c.path).endswith(".fmu"):
            note = kernels_note(c.path)
            if note:
                notes[c.name] = note if kernels.wanted() else f"numpy reference ({kernels.KERNELS_ENV}=numpy)"
    slow = sorted({n for n in notes.values() if n.startswith("numpy reference, slower")})
    for n in slow:
        print(f"railcosim: note: vehicle and track steps: {n}", file=sys.stderr)
    return notes


def _summary(scen: Scenario, rec: Recorder, stats, sim_time: float, wall: float, mode: str, n_done: int,
             static_loads: Mapping[str, Any] | None = None) -> dict:
    """The run's summary: timing, coupling, maxima and, for every component with the vehicle role
    (orchestrator.roles), its assessment with its static wheel load (``static_loads``: per vehicle what
    :func:`.roles.read_static_loads` read at the start; ``[assessment] static_wheel_load_N`` overrides it)."""
    its = [k for n, k in zip(stats.steps, stats.iterations) if n > 0]
    res = [r for n, r in zip(stats.steps, stats.residuals) if n > 0 and math.isfinite(r)]
    results = rec.to_results()
    roles = scenario_roles(scen)
    vehicles = [n for n, r in roles.items() if r.has(VEHICLE)]
    winds = [n for n, r in roles.items() if r.has(WIND)]
    maxima = {}
    for name, arr in results.channels.items():
        if arr.size:
            maxima[name] = {"max": float(np.max(arr)), "min": float(np.min(arr)), "abs_max": float(np.max(np.abs(arr))),
                            "unit": results.units.get(name, "")}
    summary: dict[str, Any] = {
        "scenario": str(scen.path),
        "title": scen.meta.get("title", ""),
        "mode": mode,
        "simulated_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": (sim_time / wall) if wall > 0 else math.nan,
        "real_time_factor_definition": "simulated time / wall time (> 1: faster than real time)",
        "macro_steps": n_done,
        "step_size_s": scen.step_size_s,
        "coupling": {
            "algorithm": scen.algorithm["name"],
            "acceleration": scen.algorithm["acceleration"] if scen.algorithm["name"] == "gauss-seidel-iterative" else "none",
            "tolerance": scen.algorithm["tolerance"],
            "iterations_mean": float(np.mean(its)) if its else math.nan,
            "iterations_max": int(max(its)) if its else 0,
            "residual_max": float(max(res)) if res else math.nan,
        },
        "wind_mean_speed_m_s": _role_number(scen, roles, winds, "mean_speed_m_s"),
        "vehicle_speed_m_s": _role_number(scen, roles, vehicles, "speed_m_s"),
        "roles": {n: list(r.roles) for n, r in roles.items()},
        "maxima": maxima,
    }
    chans, names = _channel_names(scen)
    views = {v: _vehicle_view(results, chans, names, v, roles[v]) for v in vehicles}
    lift = views[vehicles[0]].channels.get("lift_off") if len(vehicles) == 1 else results.channels.get("lift_off")
    if lift is not None and lift.size:
        off = np.flatnonzero(lift > 0)
        summary["lift_off_samples"] = int(off.size)
        summary["lift_off_first_time_s"] = float(results.time_s[off[0]]) if off.size else None
    static_loads = static_loads or {}
    if len(vehicles) > 1:
        if len(results.time_s) > 10:
            summary.update(_vehicles_summary(scen, views, roles, static_loads))
        return summary
    if vehicles:
        v = vehicles[0]
        renamed = {c: n for (comp, p), n in zip(chans, names) if comp == v
                   for c in [roles[v].contract_of.get(p)] if c is not None and c != n}
        if renamed:  # the report draws the vehicle's channels by their contract names
            summary["vehicle_channels"] = renamed
        if len(results.time_s) > 10:
            summary.update(_assess_vehicle(scen, v, views[v], static_loads.get(v), summary["vehicle_speed_m_s"]))
    return summary


def _vehicle_view(results, chans: Sequence[tuple[str, str]], names: Sequence[str], vehicle: str, roles):
    """The recorded channels of one vehicle under their contract names (:class:`.results.Results`); its other
    ports under their own names, unless a contract name the role map gives another port."""
    from railcosim.orchestrator.results import Results

    contract = roles.contract_of
    own: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for (c, p), n in zip(chans, names):
        if c != vehicle or n not in results.channels:
            continue
        key = contract.get(p, None if p in roles.ports else p)
        if key is not None:
            own[key] = results.channels[n]
            units[key] = results.units.get(n, "")
    return Results(results.time_s, own, units)


def _assess_vehicle(scen: Scenario, name: str, view, read, speed_m_s: float | None) -> dict[str, Any]:
    """One vehicle's static wheel load (its source stated) and assessment, or ``assessment_error``."""
    from railcosim.models.assessment import assess

    entries, p0, problem = static_wheel_load(read, scen.static_wheel_load_N, f"components.{name}")
    out = dict(entries)
    if problem:
        out["assessment_error"] = problem
        return out
    try:
        out.update(assess(view, p0, dict(scen.assessment), speed_m_s=speed_m_s))
    except InputError as exc:
        out["assessment_error"] = "; ".join(exc.problems)
    return out


TRAIN_INDICES = ("Q_over_P_max", "dP_over_P0_max", "Q_over_P_en14363", "dP_over_P0_en14363", "dQ_over_Q0_max",
                 "sperling_lateral", "sperling_vertical", "carbody_lateral_accel_max_m_s2",
                 "carbody_vertical_accel_max_m_s2")
"""The indices a run of several vehicles reports for the train: the largest over its vehicles, and which."""


def _vehicles_summary(scen: Scenario, views: Mapping[str, Any], roles: Mapping,
                      static_loads: Mapping[str, Any]) -> dict[str, Any]:
    """Several vehicles: each assessed on its own channels (``summary["vehicles"][name]``); the train's
    indices are the largest over the vehicles, the vehicle named in ``worst_vehicle``; the train is safe
    (comfortable) when every vehicle is."""
    per: dict[str, Any] = {}
    for v, view in views.items():
        speed = _role_number(scen, roles, [v], "speed_m_s")
        entry: dict[str, Any] = {"vehicle_speed_m_s": speed, "x0_carbody_m": _role_number(scen, roles, [v], "x0_carbody_m")}
        entry.update(_assess_vehicle(scen, v, view, static_loads.get(v), speed))
        lift = view.channels.get("lift_off")
        if lift is not None and lift.size:
            entry["lift_off_samples"] = int(np.count_nonzero(lift > 0))
        per[v] = entry
    out: dict[str, Any] = {"vehicles": per, "worst_vehicle": {}}
    for key in TRAIN_INDICES:
        vals = {v: e[key] for v, e in per.items() if isinstance(e.get(key), (int, float))}
        if vals:
            worst = max(vals, key=vals.get)
            out[key] = vals[worst]
            out["worst_vehicle"][key] = worst
    for flag in ("safe", "comfortable"):
        got = [e.get(flag) for e in per.values()]
        out[flag] = None if any(g is None for g in got) else all(got)
    return out


def report_directory(d: Path) -> Path:
    """Write the report of a run directory (or of a demo/sweep directory holding several runs)."""
    from railcosim.orchestrator.report import write_report

    d = Path(d)
    if not d.is_dir():
        raise InputError(f"{d}: not a directory")
    if (d / "sweep.json").is_file():
        return _sweep_report(d)
    runs: dict[str, Path] = {}
    if (d / "results.npz").is_file():
        summ = json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else {}
        label = "no_wind" if (summ.get("wind_mean_speed_m_s") in (0, 0.0)) else "wind"
        runs[label] = d
    for label in ("wind", "no_wind", "rigid_track"):
        if (d / label / "results.npz").is_file():
            runs[label] = d / label
    if not runs:
        raise InputError(f"{d}: no results.npz here or in wind/, no_wind/, rigid_track/")
    text = (d / "scenario.toml").read_text() if (d / "scenario.toml").is_file() else None
    return write_report(d, runs, scenario_text=text)


def _sweep_report(d: Path) -> Path:
    """``report.md`` of a sweep directory: the table of cases, the critical wind speeds and Fig. 14's analogue."""
    data = json.loads((d / "sweep.json").read_text())
    swept = list(data.get("swept", {}))
    cols = swept + ["Q_over_P_max", "dP_over_P0_max", "sperling_lateral", "sperling_vertical",
                    "carbody_lateral_accel_max_m_s2", "carbody_vertical_accel_max_m_s2", "safe", "status"]
    lines = ["# railcosim sweep report", "", f"Scenario: `{data.get('scenario', '')}`", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]

    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else ("–" if v is None else str(v))

    for row in sorted(data.get("cases", []), key=lambda r: [r.get(k) or 0 for k in swept]):
        lines.append("| " + " | ".join(fmt(row.get(c)) for c in cols) + " |")
    lines += ["", "Q/P: derailment factor (limit 1.0); dP/P0: load reduction (limit 0.6, Eq. 29–30); Sperling W "
              "(limit 3.0); accelerations in m/s²; speeds in m/s.", "", "## Critical wind speed", ""]
    for c in data.get("critical", []):
        v = c.get("critical_wind_speed_m_s")
        lines.append(f"- vehicle speed {fmt(c.get('vehicle_speed_m_s'))} m/s: "
                     + (f"{v:.2f} m/s, governed by {c.get('governing')}" if v is not None else
                        "no case reaches a limit"))
    if (d / "safety_vs_wind.png").is_file():
        lines += ["", "![safety factors vs wind speed](safety_vs_wind.png)"]
    path = d / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def run_case(scenario_path: str | Path, overrides: Mapping[str, Any] | Sequence[str], out_dir: str | Path,
             mode: str = "fmu", fmu_dir: str | Path | None = None) -> dict[str, Any]:
    """One sweep case: the scenario with ``overrides``, through the FMUs (those in ``fmu_dir``, the sweep's
    ``OUT/fmus`` built before its workers start; None: built once per worker process) or in process. The sweep
    writes the case's ``summary.json`` itself; the run's own files go to ``out_dir/run``.
    """
    sets = dict(overrides) if isinstance(overrides, Mapping) else list(overrides)
    return run_scenario(scenario_path, sets, Path(out_dir) / "run", mode=mode, progress=False, report=False,
                        overwrite=True, fmu_dir=fmu_dir)


def run_demo(out: Path, mode: str = "fmu", duration: float | None = None, overwrite: bool = False) -> Path:
    """The paper's case with wind, without wind and on the rigid track, then the report.

    ``duration`` shortens each run to that many seconds of the scenario's 23 s (None: the full case).
    An earlier demo in ``out`` is replaced; other results are refused unless ``overwrite``."""
    from railcosim.orchestrator.locks import claim_output
    from railcosim.orchestrator.shipped import scenarios_dir

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration: expected a number of simulated seconds > 0, got {duration:g}")
    if duration:  # a demo is its report's numbers: a duration leaving no assessment window is refused up front
        from railcosim.orchestrator.validate import assessment_problems

        scen_dir = scenarios_dir()
        found = assessment_problems(load_scenario(scen_dir / "xu2006.toml", [f"simulation.stop_time_s={duration}"]))
        if found:
            raise InputError([f"--duration {duration:g}: " + p.split(": simulation.stop_time_s: ", 1)[-1].split(
                "; expected")[0] + f"; expected --duration > {_demo_window_s(scen_dir):g} s" for p in found])
    with claim_output(out, "demo", overwrite=overwrite) as claim:
        return _run_demo(claim, mode, duration)


def _demo_window_s(scen_dir: Path) -> float:
    """The shortest demo run [s] that leaves an assessment window: the paper case's transient_s + end_cut_s."""
    from railcosim.models.assessment import AssessmentSettings

    scen = load_scenario(scen_dir / "xu2006.toml")
    s = AssessmentSettings.from_mapping(scen.assessment)
    return scen.start_time_s + s.transient_s + s.end_cut_s


def _run_demo(claim, mode: str, duration: float | None) -> Path:
    from railcosim.orchestrator.shipped import scenarios_dir

    scen_dir = scenarios_dir()
    sets = [f"simulation.stop_time_s={duration}"] if duration else []
    out = claim.commit()
    if duration:
        print(f"demo: shortened to {duration:g} s of the 23 s case for a first look "
              "(the full case: railcosim demo --full, or make demo-full)", flush=True)
    fmu_dir = None if mode == "in-process" else ensure_fmus(out / "fmus")
    cases = {
        "wind": (scen_dir / "xu2006.toml", []),
        "no_wind": (scen_dir / "xu2006.toml", ["wind.mean_speed_m_s=0.0"]),
        "rigid_track": (scen_dir / "xu2006-rigid.toml", []),
    }
    for label, (path, extra) in cases.items():
        print(f"demo: {label}: {path.name} {' '.join(sets + extra)}", flush=True)
        run_scenario(path, sets + extra, out / label, mode=mode, fmu_dir=fmu_dir, report=False)
    (out / "scenario.toml").write_text((out / "wind" / "scenario.toml").read_text())
    return report_directory(out)
