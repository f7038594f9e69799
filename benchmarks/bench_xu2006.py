"""The paper's case through the FMUs and in process, and the accelerations, side by side in one run.

Prints, for an excerpt of the paper's case (default 2.0 s of the 23 s; ``--duration 23`` for all of it):
wall time, real-time factor (simulated / wall), macro steps, mean and max sweeps per macro step, for

* the predictive coupling on the moving-window track (the default) through the FMUs and in process, each
  ``--pairs`` times (default 2) in the order fmu, in-process, in-process, fmu, and their wall-time ratio (of
  the sums), against the paper's iterated scheme on the full 2001-station track (the scheme before the
  predictive coupling: end-of-step inputs, iterated Gauss–Seidel with rollback, IQN-ILS) in the same run;
* per macro step, through the FMUs (with the master's compiled sweep, ``orchestrator/fast_sweep.py``, and with
  its Python sweep, ``RAILCOSIM_MASTER_SWEEP=python``; with the FMUs' direct path off; with the numpy reference
  instead of the compiled kernels, ``RAILCOSIM_KERNELS=numpy``) and in process, advanced in turns;
* where the time of a predictive macro step goes (track, vehicle, wind, set/get calls, master), through the
  FMUs and in process (the timers wrap the components' methods, which keeps the master to its Python sweep);
* with ``--all``: each acceleration (none, aitken, iqn-ils, iqn-imvj) and both sweep orders of the iterated
  scheme, in process.

Usage: ``python benchmarks/bench_xu2006.py [--duration S] [--pairs N] [--no-iterated] [--all] [--write-docs]``.
No assertion: figures only. ``--write-docs`` writes what it printed, with the commit, the machine and its
load, to ``docs/studies/xu2006-speed.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from step_timer import StepTimer  # noqa: E402  (benchmarks/, the script's own folder)

from railcosim.orchestrator.runner import ensure_fmus, run_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "xu2006.toml"


def one(label: str, sets: list[str], mode: str, out: Path, fmu_dir: Path, folder: str | None = None) -> dict:
    t0 = time.perf_counter()
    try:
        s = run_scenario(SCEN, sets, out / (folder or label), mode=mode, progress=False, fmu_dir=fmu_dir,
                         report=False)
    except Exception as exc:  # a diverging acceleration is a result too
        say(f"{label:<34} failed: {str(exc).splitlines()[0][:110]}")
        return {}
    wall = time.perf_counter() - t0
    c = s["coupling"]
    say(f"{label:<34} {wall:8.1f} s  RTF {s['simulated_time_s'] / wall:6.3f}  steps {s['macro_steps']:6d}  "
          f"sweeps/step mean {c['iterations_mean']:5.2f} max {c['iterations_max']:3d}")
    return {"wall": wall, **s}


LINES: list[str] = []


def say(text: str = "") -> None:
    """Print, and keep the line for ``--write-docs``."""
    print(text, flush=True)
    LINES.append(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write-docs", action="store_true", help="write the figures to docs/studies/xu2006-speed.md")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time per run, s (23 for the full case)")
    ap.add_argument("--no-iterated", action="store_true", help="leave out the (slow) iterated scheme")
    ap.add_argument("--all", action="store_true", help="also the accelerations and sweep orders of the iterated scheme")
    ap.add_argument("--pairs", type=int, default=2,
                    help="runs of each mode of the predictive coupling, in the order fmu, in-process, in-process, fmu, …")
    args = ap.parse_args()
    from study_docs import machine_note, write_study

    from railcosim.models import kernels

    say(f"kernels: {kernels.status()}; {machine_note()}")
    base = [f"simulation.stop_time_s={args.duration}"]
    if args.duration < 4.25:
        base.append("assessment.transient_s=0.0")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        fmu_dir = ensure_fmus(out / "fmus")
        say(f"paper's case, {args.duration} s simulated, macro step 1 ms (defaults of xu2006.toml)")
        say(f"-- predictive coupling, {_window()} moving window (the default)")
        # in the order fmu, in-process, in-process, fmu (--pairs 2): a drift of the host's speed over the runs
        # (its slow phases last minutes) falls on both modes alike
        walls: dict[str, list[float]] = {"fmu": [], "in-process": []}
        for k in range(args.pairs):
            for mode in (("fmu", "in-process") if k % 2 == 0 else ("in-process", "fmu")):
                r = one(f"{mode}, predictive" + (f" ({k + 1})" if args.pairs > 1 else ""), base, mode, out, fmu_dir,
                        f"{mode}-{k}")
                if r:
                    walls[mode].append(r["wall"])
        if walls["fmu"] and len(walls["fmu"]) == len(walls["in-process"]):
            ratios = [f / i for f, i in zip(walls["fmu"], walls["in-process"])]
            say(f"wall-time ratio fmu / in-process: {sum(walls['fmu']) / sum(walls['in-process']):.3f} (sums of "
                  f"{args.pairs} runs each; per pair {', '.join(f'{r:.3f}' for r in ratios)})")
        c = {}
        if not args.no_iterated:
            say("-- the paper's iterated scheme on the full track (iqn-ils, tolerance 1e-4)")
            c = one("fmu, iterated, full track", base + ITERATED, "fmu", out, fmu_dir)
        if walls["fmu"] and c:
            mean = sum(walls["fmu"]) / len(walls["fmu"])
            say(f"wall-time ratio iterated full track / predictive (fmu, mean of its runs): {c['wall'] / mean:.2f}")
        say("-- per macro step, advanced in turns (blocks of 100 steps, medians; set-up excluded)")
        turns(base, out / "fmus")
        say("-- where a predictive macro step goes (ms per step; blocks of 100 steps in turns)")
        breakdown(base, out / "fmus")
        if args.write_docs:
            write_study("xu2006-speed.md", "The paper's case: speed through the FMUs and in process",
                        f"python benchmarks/bench_xu2006.py {' '.join(sys.argv[1:])}", LINES, DOC_NOTE)
        if not args.all:
            return 0
        say("-- accelerations of the iterated scheme (in process)")
        for acc in ("none", "aitken", "iqn-imvj"):
            one(f"in-process, iterated, {acc}", base + ITERATED + [f"algorithm.acceleration={acc}"], "in-process",
                out, fmu_dir)
        say("-- sweep order of the iterated scheme (in process, iqn-ils)")
        one("iterated, order wind, vehicle, track", base + ITERATED + ['algorithm.order=["wind","vehicle","track"]'],
            "in-process", out, fmu_dir)
    return 0


DOC_NOTE = """\
What the figures are: wall times of whole runs (set-up included: FMU instantiation, static equilibrium, wind
field) and per macro step (blocks of 100 steps advanced in turns, medians, set-up excluded); ratios of runs and
blocks measured side by side in this run; the per-step CPU time (this process's, for the same blocks) is less
sensitive than the wall time to other jobs on a shared machine. "numpy reference" is the same FMUs with `RAILCOSIM_KERNELS=numpy`:
the vehicle's and the track's steps in numpy instead of the compiled kernels (`models/kernels.py`), everything
else the same. The machine is shared: the load average above says how much else ran."""


def _window() -> str:
    from railcosim.models.subsystems import TrackSubsystem

    d = {s.name: s.default for s in TrackSubsystem.SETTINGS}
    return f"{d['window_length_m']:g} m ({d['window_lead_m']:g} m lead)"


ITERATED = ["vehicle.coupling=iterated", "track.coupling=iterated", "track.window_length_m=0"]


def turns(sets: list[str], fmu_dir: Path, steps: int = 6000, block: int = 100) -> None:
    """Milliseconds per macro step through the FMUs (with the master's compiled sweep and with its Python sweep;
    with the FMUs' direct path turned off: every set and get through pythonfmu's wrapper; with the numpy
    reference) and in process, the executions advancing in turns."""
    import numpy as np

    from railcosim.fmus.base import DIRECT_ENV
    from railcosim.orchestrator.fast_sweep import SWEEP_ENV
    from railcosim.orchestrator.master import Execution
    from railcosim.orchestrator.runner import build_components, build_system, make_master
    from railcosim.orchestrator.scenario import load_scenario

    scen = load_scenario(SCEN, sets)
    runs = {}
    from railcosim.models.kernels import KERNELS_ENV

    for label, mode, direct, impl, sweep in (
            ("fmu", "fmu", "1", "compiled", "compiled"), ("fmu, Python sweep", "fmu", "1", "compiled", "python"),
            ("fmu, direct path off, Python sweep", "fmu", "0", "compiled", "python"),
            ("fmu, numpy reference", "fmu", "1", "numpy", "compiled"),
            ("in-process", "in-process", "1", "compiled", "compiled")):
        saved = {k: os.environ.get(k) for k in (DIRECT_ENV, KERNELS_ENV, SWEEP_ENV)}
        os.environ[DIRECT_ENV] = direct  # read when an FMU is instantiated (in initialize)
        os.environ[KERNELS_ENV] = impl  # read when a vehicle or track is set up (in initialize)
        os.environ[SWEEP_ENV] = sweep  # read when the master is set up (in initialize)
        try:
            comps = build_components(scen, mode, fmu_dir)
            ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
            ex.initialize()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k)
                else:
                    os.environ[k] = v
        runs[label] = (ex, [])
    cpu: dict[int, list[float]] = {}  # the blocks' CPU time of this process (less sensitive to other jobs)
    for _ in range(min(steps, scen.n_steps) // block):
        for ex, blocks in runs.values():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(block):
                ex.step()
            blocks.append(1e3 * (time.perf_counter() - t0) / block)
            cpu.setdefault(id(ex), []).append(1e3 * (time.process_time() - c0) / block)
    med = {m: float(np.median(b)) for m, (_, b) in runs.items()}
    med_cpu = {m: float(np.median(cpu[id(ex)])) for m, (ex, _) in runs.items()}
    ref = np.array(runs["in-process"][1])
    for label in ("fmu", "fmu, Python sweep", "fmu, direct path off, Python sweep", "fmu, numpy reference"):
        ratio = float(np.median(np.array(runs[label][1]) / ref))
        say(f"{label:<22} {med[label]:.3f} ms per step, ratio to in-process (paired blocks) {ratio:.3f}, "
            f"real-time factor {1.0 / med[label]:.2f} (CPU time {med_cpu[label]:.3f} ms, RTF {1.0 / med_cpu[label]:.2f})")
    say(f"{'in-process':<22} {med['in-process']:.3f} ms per step (CPU time {med_cpu['in-process']:.3f} ms, "
        f"RTF {1.0 / med_cpu['in-process']:.2f})")
    speedup = float(np.median(np.array(runs["fmu, numpy reference"][1]) / np.array(runs["fmu"][1])))
    say(f"through the FMUs, numpy reference / compiled kernels per step (paired blocks): {speedup:.2f}")
    for ex, _ in runs.values():
        ex.terminate()


def breakdown(sets: list[str], fmu_dir: Path, steps: int = 2000, block: int = 100) -> None:
    """Time per macro step of each component's do_step, of the set and get calls (through the FMUs: the FMI
    calls fmi2SetReal and fmi2GetReal; in process: the array copies) and of the rest (the master's exchange),
    through the FMUs and in process, the two advancing in turns in blocks. The timers wrap the components'
    methods: through the FMUs that keeps the master to its Python sweep (the compiled one makes the FMI calls
    itself, so it has no per-call times)."""
    from railcosim.orchestrator.master import Execution
    from railcosim.orchestrator.runner import build_components, build_system, make_master
    from railcosim.orchestrator.scenario import load_scenario

    scen = load_scenario(SCEN, sets)
    runs = {}
    for mode in ("fmu", "in-process"):
        comps = build_components(scen, mode, fmu_dir)
        timers = {c.name: StepTimer(c) for c in comps}
        calls = [StepTimer(c, method=m) for c in comps for m in ("set_input_values", "get_output_values")]
        ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
        ex.initialize()
        for tm in (*timers.values(), *calls):
            tm.seconds = 0.0
        runs[mode] = (ex, timers, calls, [0.0])
    n = min(steps, scen.n_steps) // block * block
    for _ in range(n // block):
        for ex, _, _, wall in runs.values():
            t0 = time.perf_counter()
            for _ in range(block):
                ex.step()
            wall[0] += time.perf_counter() - t0
    for mode, (ex, timers, calls, wall) in runs.items():
        spent = {k: tm.seconds for k, tm in timers.items()}
        io = sum(tm.seconds for tm in calls)
        parts = "  ".join(f"{k} {1e3 * v / n:.3f}" for k, v in spent.items())
        rest = wall[0] - sum(spent.values()) - io
        say(f"{mode:<11} total {1e3 * wall[0] / n:.3f}  {parts}  set/get {1e3 * io / n:.3f}  "
              f"master {1e3 * rest / n:.3f}")
        ex.terminate()


if __name__ == "__main__":
    sys.exit(main())
