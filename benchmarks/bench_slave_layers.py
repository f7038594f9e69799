"""Where an FMU's macro step goes, layer by layer, for FMUs built from different code, side by side in one run.

For the paper's case (``scenarios/xu2006.toml``, 1 ms macro steps) through the FMUs, per FMU and macro step,
the time of each layer:

* ``host``: ``fmi2DoStep`` as the host calls it (the binary's function, :mod:`railcosim.orchestrator.fmu_component`);
* ``do_step``: the slave's :meth:`railcosim.fmus.base.SubsystemSlave.do_step` (pythonfmu's C++ and the C wrapper
  ``fmus/status_shim.c`` are ``host`` − ``do_step``);
* ``_advance``: :meth:`~railcosim.fmus.base.SubsystemSlave._advance`;
* ``model``: the model's ``do_step``.

Each FMU folder given (``--fmus LABEL=DIR``; default: FMUs built from the code as it is now) gets its own
execution; the executions advance in turns, in blocks of ``--block`` macro steps, so a drift of the shared
machine's speed falls on all alike. Figures are medians over the blocks, in µs; each timer wrapper adds about
0.3 µs to the layer it wraps and to those outside it (the same in every column). Each FMU holds its own private
copy of the package (:mod:`railcosim.orchestrator.build`), so FMUs built from older code run beside the new ones.

Usage: ``python benchmarks/bench_slave_layers.py [--fmus old=/path/to/fmus] [--fmus new=/path] [--steps N]``.
No assertion: figures only.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "xu2006.toml"
LAYERS = ("host", "do_step", "_advance", "model")


def _slaves() -> set[int]:
    return {id(o) for o in gc.get_objects() if type(o).__name__.endswith("Fmu") and hasattr(o, "_component")}


def _timed(acc: list[float], call):
    clock = time.perf_counter

    def timed(*args):
        t0 = clock()
        out = call(*args)
        acc[0] += clock() - t0
        return out

    return timed


def build(fmu_dir: Path, sets: list[str]):
    """An initialised execution of the paper's case on the FMUs in ``fmu_dir`` (used as they are: not rebuilt),
    and per component its layer accumulators."""
    from railcosim.orchestrator import runner
    from railcosim.orchestrator.master import Execution
    from railcosim.orchestrator.scenario import load_scenario

    scen = load_scenario(SCEN, sets)
    saved = runner.ensure_fmus
    runner.ensure_fmus = lambda d=None: Path(d)  # the FMUs as built, whatever code they were built from
    try:
        before = _slaves()
        comps = runner.build_components(scen, "fmu", fmu_dir)
        ex = Execution(runner.build_system(scen, comps), runner.make_master(scen), scen.step_size_s,
                       t0=scen.start_time_s)
        ex.initialize()
    finally:
        runner.ensure_fmus = saved
    slaves = [o for o in gc.get_objects() if type(o).__name__.endswith("Fmu") and hasattr(o, "_component")
              and id(o) not in before]
    acc = {}
    for comp in comps:
        slave = next(s for s in slaves if s.instance_name == comp.name)
        a = {k: [0.0] for k in LAYERS}
        comp._raw["fmi2DoStep"] = _timed(a["host"], comp._raw["fmi2DoStep"])
        slave.do_step = _timed(a["do_step"], slave.do_step)
        slave._advance = _timed(a["_advance"], slave._advance)
        slave._component.do_step = _timed(a["model"], slave._component.do_step)
        acc[comp.name] = a
    return scen, ex, acc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", action="append", default=[], metavar="LABEL=DIR", help="a folder of built FMUs")
    ap.add_argument("--steps", type=int, default=3000, help="macro steps per execution")
    ap.add_argument("--block", type=int, default=100, help="macro steps per turn")
    args = ap.parse_args()
    sets = [f"simulation.stop_time_s={args.steps * 1e-3 + 0.5:g}", "assessment.transient_s=0.0"]
    with tempfile.TemporaryDirectory() as tmp:
        dirs = dict(f.split("=", 1) for f in args.fmus)
        if not dirs:
            from railcosim.orchestrator.runner import ensure_fmus

            dirs = {"now": str(ensure_fmus(Path(tmp) / "fmus"))}
        runs = {label: build(Path(d), sets) for label, d in dirs.items()}
        blocks: dict[str, dict[str, dict[str, list[float]]]] = {
            label: {c: {k: [] for k in LAYERS} for c in acc} for label, (_, _, acc) in runs.items()}
        walls: dict[str, list[float]] = {label: [] for label in runs}
        load0 = os.getloadavg()
        for _ in range(args.steps // args.block):
            for label, (_, ex, acc) in runs.items():
                for a in acc.values():
                    for v in a.values():
                        v[0] = 0.0
                t0 = time.perf_counter()
                for _ in range(args.block):
                    ex.step()
                walls[label].append(1e6 * (time.perf_counter() - t0) / args.block)
                for c, a in acc.items():
                    for k, v in a.items():
                        blocks[label][c][k].append(1e6 * v[0] / args.block)
        load1 = os.getloadavg()
        print(f"load average before {load0[0]:.2f} {load0[1]:.2f}, after {load1[0]:.2f} {load1[1]:.2f}; "
              f"{args.steps} steps, blocks of {args.block} in turns, medians in µs per macro step")
        labels = list(runs)
        print(f"{'':<10}{'layer':<10}" + "".join(f"{lb:>12}" for lb in labels)
              + ("".join(f"{lb + '/' + labels[0]:>14}" for lb in labels[1:])))
        for c in next(iter(blocks.values())):
            for k in LAYERS:
                med = [float(np.median(blocks[lb][c][k])) for lb in labels]
                ratios = [float(np.median(np.array(blocks[lb][c][k]) / np.array(blocks[labels[0]][c][k])))
                          for lb in labels[1:]]
                print(f"{c:<10}{k:<10}" + "".join(f"{m:12.2f}" for m in med) + "".join(f"{r:14.3f}" for r in ratios))
            own = [float(np.median(np.array(blocks[lb][c]["_advance"]) - np.array(blocks[lb][c]["model"])))
                   for lb in labels]
            fast = [float(np.median(np.array(blocks[lb][c]["do_step"]) - np.array(blocks[lb][c]["_advance"])))
                    for lb in labels]
            print(f"{c:<10}{'adv-model':<10}" + "".join(f"{m:12.2f}" for m in own))
            print(f"{c:<10}{'step-adv':<10}" + "".join(f"{m:12.2f}" for m in fast))
        print(f"{'all':<10}{'wall':<10}" + "".join(f"{float(np.median(walls[lb])):12.2f}" for lb in labels)
              + "".join(f"{float(np.median(np.array(walls[lb]) / np.array(walls[labels[0]]))):14.3f}"
                        for lb in labels[1:]))
        for _, ex, _ in runs.values():
            ex.terminate()
    return 0


if __name__ == "__main__":
    sys.exit(main())
