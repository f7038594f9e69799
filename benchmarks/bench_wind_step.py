"""The wind component's step in process, against the same component of other code, side by side in one run.

``--against WindFmu.fmu``: an FMU built from other code (an earlier commit) holds that code's private copy of
the package (:mod:`railcosim.orchestrator.build`); its :class:`~railcosim.models.subsystems.WindSubsystem` is
stepped beside the one of the code as it is now, with the same inputs (the paper's car body at 160 km/h from
x = 30 m, the paper's wind of scenarios/xu2006.toml), in turns of ``--block`` steps. Every output of every step
is compared (``np.array_equal``: bit for bit, NaN included) and so are, at the end, the whole wind fields the
two computed lazily; any difference is an error. Printed: µs per step of each, the median ratio of the paired
blocks, during the load ramp (the first 2 s) and after it; and the means, which carry the blocks in which the
lazy wind field computes new rows (the medians leave them out).

Variants (``--variant``, default all): ``paper`` (xu2006), ``angle`` (wind from 60°: the Taylor lag, complex
recursion factors), ``interval`` (load_interval_s = 0.02), ``gust`` (the EN 14067-6 gust), ``steady``
(turbulence off).

Without ``--against`` only the code as it is now is timed. Usage:
``python benchmarks/bench_wind_step.py [--against OLD/WindFmu.fmu] [--steps N] [--variant NAME]``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
import time
import zipfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "xu2006.toml"
SPEED = 44.44444444444444
VARIANTS = {
    "paper": [],
    "angle": ["wind.wind_angle_deg=60.0"],
    "interval": ["wind.load_interval_s=0.02"],
    "gust": ["wind.wind_model=en14067-gust", "wind.gust_peak_time_s=3.0"],
    "steady": ["wind.turbulence=false"],
}


def _other_class(fmu: Path, tmp: Path):
    """WindSubsystem of the code ``fmu`` was built from."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp)
    res = tmp / "resources"
    pkg = next(p.name for p in res.iterdir() if p.is_dir() and (p / "models").is_dir())
    sys.path.insert(0, str(res))
    return importlib.import_module(f"{pkg}.models.subsystems").WindSubsystem


def _start(cls, values):
    w = cls(values, name="wind")
    w.setup(0.0)
    w._u[w._in_pos["x_carbody"]] = 30.0
    w._u[w._in_pos["vx_carbody"]] = SPEED
    w.initialize()
    return w


def run(variant: str, classes: dict, steps: int, block: int) -> None:
    from railcosim.orchestrator.scenario import load_scenario

    scen = load_scenario(SCEN, [f"simulation.stop_time_s={steps * 1e-3 + 0.001:g}"] + VARIANTS[variant])
    values = scen.components["wind"].values
    comps = {label: _start(cls, values) for label, cls in classes.items()}
    first = next(iter(comps.values()))
    ix, iv, it = (first._in_pos[n] for n in ("x_carbody", "vx_carbody", "carbody_time_s"))
    for w in comps.values():
        assert np.array_equal(w._y, first._y, equal_nan=True), "initial outputs differ"
    times: dict[str, list[float]] = {label: [] for label in comps}
    ramp_blocks = int(2.0 / 1e-3) // block
    h = 1e-3
    ts = [k * h for k in range(steps + 1)]  # one time sequence for both
    ys = {label: np.empty((block, first._y.size)) for label in comps}
    for b0 in range(0, steps - block + 1, block):
        for label, w in comps.items():
            u, y, rec = w._u, w._y, ys[label]
            t0 = time.perf_counter()
            for j in range(block):
                t = ts[b0 + j]
                u[ix] = 30.0 + SPEED * t
                u[it] = t
                w.do_step(t, h)
                rec[j] = y
            times[label].append(1e6 * (time.perf_counter() - t0) / block)
        ref = ys[next(iter(comps))]
        for label, rec in ys.items():
            if not np.array_equal(rec, ref, equal_nan=True):
                bad = np.argwhere(rec != ref)[0]
                raise AssertionError(f"{variant}: {label} differs at step {b0 + bad[0]}, output {bad[1]}: "
                                     f"{rec[tuple(bad)]!r} vs {ref[tuple(bad)]!r}")
    fields = [w.field for w in comps.values() if w.field is not None]
    for f in fields[1:]:  # every row the steps computed, then the rest (computed on reading)
        assert f._front == fields[0]._front and np.array_equal(f._b, fields[0]._b), f"{variant}: B rows differ"
        assert np.array_equal(f._uw, fields[0]._uw), f"{variant}: sampled rows differ"
        assert np.array_equal(f.u_m_s, fields[0].u_m_s) and np.array_equal(f.w_m_s, fields[0].w_m_s), \
            f"{variant}: whole fields differ"
    labels = list(comps)
    for part, sl in (("ramp", slice(0, ramp_blocks)), ("after", slice(ramp_blocks, None))):
        med = [float(np.median(times[lb][sl])) for lb in labels]
        mean = [float(np.mean(times[lb][sl])) for lb in labels]
        text = "  ".join(f"{lb} {m:6.2f} (mean {a:6.2f}) µs" for lb, m, a in zip(labels, med, mean))
        if len(labels) > 1:
            r = np.median(np.array(times[labels[1]][sl]) / np.array(times[labels[0]][sl]))
            text += f"  {labels[1]}/{labels[0]} {r:.3f} (means {mean[1] / mean[0]:.3f})"
        print(f"{variant:<9} {part:<6} {text}", flush=True)
    if len(labels) > 1:
        print(f"{variant:<9} outputs of {steps} steps and the fields: bit-identical", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", type=Path, help="a WindFmu.fmu built from other code")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--block", type=int, default=100)
    ap.add_argument("--variant", choices=list(VARIANTS), action="append")
    args = ap.parse_args()
    from railcosim.models.subsystems import WindSubsystem

    print(f"load average {os.getloadavg()[0]:.2f}; {args.steps} steps of 1 ms, blocks of {args.block} in turns, "
          "medians")
    with tempfile.TemporaryDirectory() as tmp:
        classes = {"other": _other_class(args.against, Path(tmp))} if args.against else {}
        classes["now"] = WindSubsystem
        for variant in args.variant or list(VARIANTS):
            run(variant, classes, args.steps, args.block)
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
