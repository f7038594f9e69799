"""The compiled kernels of the vehicle's and the track's step against the numpy reference, and the compilation
routes, side by side in one run.

Prints

* the cost of the route taken (C through ctypes, :mod:`railcosim.models.kernels`): compiling the library with
  ``$CC``, loading it, and one ctypes call that does nothing (the kernel handing a step back);
* per macro step in process, the vehicle's and the track's ``do_step`` with the compiled kernels and with the
  numpy reference (``RAILCOSIM_KERNELS=numpy``), the two executions advancing in turns in blocks (medians of
  the blocks, CPU time of the step itself), on the paper's case with the 27- and the 31-DOF vehicle;
* with ``--track-against REV``, one call of ``railcosim_track_step`` of this tree against that of git revision REV,
  in two executions of the paper's case advancing in turns (as above);
* with ``--other-python PY`` (an interpreter with numba and Cython installed, not the project's), what the
  other routes cost for a kernel of the same kind (the vehicle's 43 x 43 LU with partial pivoting and a solve):
  numba's import and first-call compilation in a fresh process (an FMU is extracted afresh for each instance, so
  its cache would not survive) and its call time; Cython's build of the same function (cythonize and the C
  compile, which needs the Python headers) and its call time.

Usage: ``python benchmarks/bench_kernels.py [--steps N] [--track-against REV] [--other-python PY]
[--write-docs]``; ``--write-docs`` writes the figures to ``docs/studies/kernels.md``. No assertion: figures only.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from step_timer import StepTimer  # noqa: E402  (benchmarks/, the script's own folder)
from study_docs import machine_note, write_study  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "xu2006.toml"
LINES: list[str] = []


def say(text: str = "") -> None:
    print(text, flush=True)
    LINES.append(text)


def compile_cost() -> None:
    import resource

    import numpy as np

    from railcosim.models import kernels

    def children_cpu() -> float:
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return ru.ru_utime + ru.ru_stime

    walls, cpus = [], []
    for _ in range(3):
        with tempfile.TemporaryDirectory() as d:
            t0, c0 = time.perf_counter(), children_cpu()
            so, why = kernels.compile_library(Path(d))
            walls.append(time.perf_counter() - t0)
            cpus.append(children_cpu() - c0)
            if so is None:
                say(f"compiling the kernels: failed ({why})")
                return
            size = so.stat().st_size
            t0 = time.perf_counter()
            lib = ctypes.CDLL(str(so))
            load = time.perf_counter() - t0
    fn = lib.railcosim_track_step
    fn.argtypes, fn.restype = [ctypes.c_void_p], ctypes.c_int
    s = kernels.TrkStep()
    s.k = 1
    ctl = np.array([0.0, 1.0])  # "first": handed back at once
    u = np.zeros(2)
    ix = np.zeros(1, dtype=np.intp)
    s.ctl, s.u, s.i_x, s.i_vx = ctl.ctypes.data, u.ctypes.data, ix.ctypes.data, ix.ctypes.data
    arg = ctypes.addressof(s)
    n = 200_000
    t0 = time.perf_counter()
    for _ in range(n):
        fn(arg)
    call = (time.perf_counter() - t0) / n
    cc = os.environ.get("CC", "cc")
    say(f"C through ctypes: compiling both kernels with {cc} {' '.join(kernels.CFLAGS)}: {min(walls):.2f} s wall, "
        f"{min(cpus):.2f} s CPU (best of 3), library {size / 1024:.0f} KiB, loading {1e3 * load:.2f} ms, one call handed back "
        f"{1e6 * call:.2f} us; the host needs nothing beyond numpy and scipy")


def per_step(steps: int, block: int, yaw: bool) -> None:
    import numpy as np

    from railcosim.models.kernels import KERNELS_ENV
    from railcosim.orchestrator.master import Execution
    from railcosim.orchestrator.runner import build_components, build_system, make_master
    from railcosim.orchestrator.scenario import load_scenario

    sets = [f"simulation.stop_time_s={(steps + 400) * 1e-3}", "assessment.transient_s=0.0",
            f"vehicle.wheelset_yaw={str(yaw).lower()}"]
    scen = load_scenario(SCEN, sets)
    runs = {}
    for impl in ("numpy", "compiled"):
        os.environ[KERNELS_ENV] = impl
        comps = build_components(scen, "in-process", None)
        ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
        ex.initialize()
        for _ in range(300):
            ex.step()
        timers = {c.name: StepTimer(c, time.process_time) for c in comps if c.name in ("vehicle", "track")}
        if impl == "compiled":  # the kernel call itself, inside do_step
            by = {c.name: c for c in comps}
            for k, kern in (("vehicle", next(iter(by["vehicle"]._kernels.values()))), ("track", by["track"]._kernel)):
                timers[f"{k} kernel"] = StepTimer(kern, time.process_time, "step")
        runs[impl] = (ex, timers, {k: [] for k in timers})
    os.environ.pop(KERNELS_ENV)
    for _ in range(steps // block):
        for ex, timers, blocks in runs.values():
            for tm in timers.values():
                tm.seconds = 0.0
            for _ in range(block):
                ex.step()
            for k, tm in timers.items():
                blocks[k].append(1e6 * tm.seconds / block)
    dof = 31 if yaw else 27
    for k in ("vehicle", "track"):
        ref = np.array(runs["numpy"][2][k])
        got = np.array(runs["compiled"][2][k])
        kern = np.median(runs["compiled"][2][f"{k} kernel"])
        say(f"{dof} DOF  {k:<8} numpy {np.median(ref):7.1f} us  compiled {np.median(got):6.1f} us  "
            f"ratio {np.median(ref / got):5.1f} (paired blocks of {block} steps, CPU time of do_step; "
            f"of which the kernel's call {kern:.1f} us)")
    for ex, _, _ in runs.values():
        ex.terminate()


def track_against(rev: str, steps: int, block: int) -> None:
    """``railcosim_track_step`` of this tree against that of git revision ``rev`` (its track_step.c and its
    kernels.py's TrackKernel, bound to the same kind of window): two executions of the paper's case, one with
    each, advancing in turns in blocks (as :func:`per_step`), the CPU time of the kernel's call in its run."""
    import ctypes
    import importlib.util

    import numpy as np

    from railcosim.models import kernels
    from railcosim.orchestrator.master import Execution
    from railcosim.orchestrator.runner import build_components, build_system, make_master
    from railcosim.orchestrator.scenario import load_scenario

    with tempfile.TemporaryDirectory() as d:
        old = {}
        for rel in ("models/kernels.py", "models/csrc/track_step.c"):
            proc = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{rel}"], capture_output=True, text=True)
            if proc.returncode != 0:
                say(f"track kernel against {rev}: not measured ({proc.stderr.strip()[:200]})")
                return
            old[rel] = Path(d) / Path(rel).name
            old[rel].write_text(proc.stdout)
        spec = importlib.util.spec_from_file_location("kernels_then", old["models/kernels.py"])
        then = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(then)
        so = Path(d) / "then.so"
        subprocess.run([os.environ.get("CC", "cc"), *then.CFLAGS, "-o", str(so), str(old["models/csrc/track_step.c"]),
                        "-lm"], check=True)
        lib = ctypes.CDLL(str(so))
    lib.railcosim_track_step.argtypes, lib.railcosim_track_step.restype = [ctypes.c_void_p], ctypes.c_int
    scen = load_scenario(SCEN, [f"simulation.stop_time_s={(steps + 400) * 1e-3}", "assessment.transient_s=0.0"])
    init = kernels.TrackKernel.__init__
    runs = {}
    for which in (rev, "this tree"):
        bound: dict = {}

        def record(self, lib_, _bound=bound, **kw):
            _bound.update(kw)
            init(self, lib_, **kw)

        kernels.TrackKernel.__init__ = record
        try:
            comps = build_components(scen, "in-process", None)
            ex = Execution(build_system(scen, comps), make_master(scen), scen.step_size_s, t0=scen.start_time_s)
            ex.initialize()
        finally:
            kernels.TrackKernel.__init__ = init
        track = {c.name: c for c in comps}["track"]
        if which == rev:
            track._kernel = then.TrackKernel(lib, **bound)
        for _ in range(300):
            ex.step()
        runs[which] = (ex, StepTimer(track._kernel, time.process_time, "step"), [])
    for _ in range(steps // block):
        for ex, tm, blocks in runs.values():
            tm.seconds = 0.0
            for _ in range(block):
                ex.step()
            blocks.append(1e6 * tm.seconds / block)
    (t_then, t_now) = (np.array(r[2]) for r in runs.values())
    say(f"railcosim_track_step, one call: {rev} {np.median(t_then):.1f} us, this tree {np.median(t_now):.1f} us, ratio "
        f"{np.median(t_then / t_now):.2f} (paired blocks of {block} steps, CPU time of the call)")
    for ex, _, _ in runs.values():
        ex.terminate()


OTHER = textwrap.dedent(r'''
    import json, os, subprocess, sys, tempfile, time
    import numpy as np
    N = 43
    rng = np.random.default_rng(1)
    a = rng.standard_normal((N, N)) + N * np.eye(N)
    b = rng.standard_normal(N)
    SRC = """
    def lu_solve(a, b, x):
        n = a.shape[0]
        piv = np.empty(n, dtype=np.int64)
        for j in range(n):
            p = j
            big = abs(a[j, j])
            for i in range(j + 1, n):
                if abs(a[i, j]) > big:
                    big = abs(a[i, j]); p = i
            piv[j] = p
            if p != j:
                for c in range(n):
                    t = a[j, c]; a[j, c] = a[p, c]; a[p, c] = t
            inv = 1.0 / a[j, j]
            for i in range(j + 1, n):
                l = a[i, j] * inv
                a[i, j] = l
                for c in range(j + 1, n):
                    a[i, c] -= l * a[j, c]
        for i in range(n):
            x[i] = b[i]
        for j in range(n):
            if piv[j] != j:
                t = x[j]; x[j] = x[piv[j]]; x[piv[j]] = t
        for i in range(1, n):
            for c in range(i):
                x[i] -= a[i, c] * x[c]
        for i in range(n - 1, -1, -1):
            for c in range(i + 1, n):
                x[i] -= a[i, c] * x[c]
            x[i] /= a[i, i]
    """
    out = {}
    if sys.argv[1] == "numba":
        t0, c0 = time.perf_counter(), time.process_time()
        import numba
        out["import_s"], out["import_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        ns = {"np": np}
        exec(SRC, ns)
        f = numba.njit(cache=False)(ns["lu_solve"])
        x = np.empty(N)
        t0, c0 = time.perf_counter(), time.process_time(); f(a.copy(), b, x)
        out["first_call_s"], out["first_call_cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
        A = a.copy(); t0 = time.perf_counter()
        for _ in range(2000):
            A[...] = a; f(A, b, x)
        out["call_us"] = (time.perf_counter() - t0) / 2000 * 1e6
        out["version"] = numba.__version__
    else:
        import Cython
        d = tempfile.mkdtemp()
        pyx = "# cython: boundscheck=False, wraparound=False\nimport numpy as np\n" + SRC.replace(
            "def lu_solve(a, b, x):", "def lu_solve(double[:, ::1] a, double[::1] b, double[::1] x):\n"
            "    cdef Py_ssize_t n, i, j, c, p\n    cdef double big, t, inv, l")
        open(os.path.join(d, "k.pyx"), "w").write(pyx)
        import resource
        ru = resource.getrusage(resource.RUSAGE_CHILDREN); c0 = ru.ru_utime + ru.ru_stime
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "cython", "-3", "k.pyx"], cwd=d, capture_output=True, text=True)
        import sysconfig
        inc = sysconfig.get_paths()["include"]
        ext = sysconfig.get_config_var("EXT_SUFFIX")
        r2 = subprocess.run([os.environ.get("CC", "cc"), "-O3", "-shared", "-fPIC", "-I", inc, "-I", np.get_include(),
                             "-o", os.path.join(d, "k" + ext), os.path.join(d, "k.c")], capture_output=True, text=True)
        out["build_s"] = time.perf_counter() - t0
        ru = resource.getrusage(resource.RUSAGE_CHILDREN); out["build_cpu_s"] = ru.ru_utime + ru.ru_stime - c0
        out["ok"] = r.returncode == 0 and r2.returncode == 0
        out["error"] = (r.stderr + r2.stderr)[-300:]
        if out["ok"]:
            sys.path.insert(0, d)
            import k
            x = np.empty(N)
            A = a.copy(); t0 = time.perf_counter()
            for _ in range(2000):
                A[...] = a; k.lu_solve(A, b, x)
            out["call_us"] = (time.perf_counter() - t0) / 2000 * 1e6
        out["version"] = Cython.__version__
    print(json.dumps(out))
''')


def other_routes(python: str) -> None:
    import json

    for route in ("numba", "cython"):
        proc = subprocess.run([python, "-c", OTHER, route], capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            say(f"{route}: not measured ({proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else 'failed'})")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        if route == "numba":
            say(f"numba {r['version']}: import {r['import_s']:.2f} s ({r['import_cpu_s']:.2f} s CPU), first call (JIT "
                f"of the 43 x 43 LU and solve) {r['first_call_s']:.2f} s ({r['first_call_cpu_s']:.2f} s CPU) in a fresh "
                f"process, then {r['call_us']:.1f} us a call; the host needs "
                "numba and llvmlite")
        else:
            say(f"Cython {r['version']}: cythonize + compile of the same function {r['build_s']:.2f} s "
                f"({r['build_cpu_s']:.2f} s CPU)"
                + (f", then {r['call_us']:.1f} us a call" if r.get("ok") else f" (failed: {r['error']})")
                + "; the build needs Cython and the Python headers, the module is tied to one Python ABI")


DOC_NOTE = """\
The route taken: C through ctypes, for what the figures below show side by side: the kernels compile once per
build of the FMUs (in process once per source digest, into the cache folder), load in about a millisecond and
cost well under a microsecond a call; the FMU's host needs nothing beyond numpy and scipy (the host requirement is
unchanged) and no Python headers. numba would add numba and llvmlite to every FMU host and compile its kernels in
every FMU instance, at the first step (an FMU is extracted afresh for each instance: numba's on-disk cache does
not survive); Cython needs Cython and the Python headers to build and ties the library to one Python ABI. The
compile times are those of a shared machine (its load is above). The per-step figures compare the compiled kernels
with the numpy reference they reproduce to 1e-10 (tests/test_kernels.py)."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500, help="macro steps timed per configuration")
    ap.add_argument("--block", type=int, default=100, help="steps per block (blocks advance in turns)")
    ap.add_argument("--other-python", help="an interpreter with numba and Cython, to measure those routes")
    ap.add_argument("--track-against", metavar="REV", help="time the track kernel against that of git revision REV")
    ap.add_argument("--write-docs", action="store_true", help="write the figures to docs/studies/kernels.md")
    args = ap.parse_args()
    say(f"machine: {machine_note()}")
    say("-- the route taken")
    compile_cost()
    if args.other_python:
        say("-- the other routes (a kernel of the same kind)")
        other_routes(args.other_python)
    say("-- per macro step in process, the paper's case (after 300 steps)")
    for yaw in (False, True):
        per_step(args.steps, args.block, yaw)
    if args.track_against:
        say(f"-- the track kernel against revision {args.track_against}, side by side")
        track_against(args.track_against, args.steps, args.block)
    if args.write_docs:
        write_study("kernels.md", "Compiled kernels of the vehicle's and the track's step",
                    f"python benchmarks/bench_kernels.py {' '.join(sys.argv[1:])}", LINES, DOC_NOTE)
    return 0


if __name__ == "__main__":
    sys.exit(main())
