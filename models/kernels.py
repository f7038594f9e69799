"""Compiled kernels of the vehicle's and the track's predictive macro step (C, loaded with ctypes).

The sources are ``models/csrc/vehicle_step.c`` and ``models/csrc/track_step.c`` (which also holds the rigid
track's step, :class:`RigidKernel`): the same formulas, in the same order (but for the track's sums, below), as
the numpy reference (:meth:`VehicleDynamics._advance_predictive
<railcosim.models.vehicle_dynamics.VehicleDynamics._advance_predictive>`, :meth:`TrackWindow.step_predictive
<railcosim.models.track_dynamics.TrackWindow.step_predictive>` with what ``TrackSubsystem.do_step`` does around
it), working on the reference's own preallocated arrays, one call per macro step. ``tests/test_kernels.py``
holds the two to 1e-10 over seconds of the paper's case; ``benchmarks/bench_kernels.py`` times them.

The track's kernel takes some sums in another order than the reference (which rounds otherwise, in the last
digits): the right-hand side's product on operands :class:`TrackKernel` derives once from the window's
(:func:`rhs_operator_stencils`: the three blocks on one pattern, three independent sums a row, the rows that
are the same as stencils) and the banded substitutions the farther terms first, each plane with its own
bandwidth (:func:`factor_bands`; the window's factor is fixed: its matrices do not change when it moves). Its vectorised
loops are compiled twice with GCC (``target_clones``: an AVX2 clone, picked at load time where the machine has
it, and the baseline x86-64 one); neither uses FMA, so both give the same results.

Why C through ctypes (measured, ``docs/studies/kernels.md``): it needs a C compiler where the library is built
and nothing at all where it runs (no Python headers, no new package in the FMU host: the host requirement
stays numpy and scipy); it compiles once, in about 3 s of CPU time; a ctypes call with one pointer costs
about a microsecond. Cython would need Cython and the Python headers to build and ties the library to one Python ABI;
numba would add numba and llvmlite to every FMU host and compile the kernels at each instantiation (an FMU
is extracted afresh for each instance, so its cache would not survive).

Where the library comes from
----------------------------
* **In an FMU**, ``railcosim build`` compiles it with ``$CC`` (default ``cc``) into the FMU's private package
  (``models/csrc/``) and records what it did in ``models/csrc/kernels.json``; the FMU never compiles on its
  host. An FMU built without a compiler carries ``{"library": null, "reason": ...}``: it runs the numpy
  reference, slower, and says so (:func:`status`, the modelDescription's description, the build's warning).
* **In process**, the library is compiled on first use with ``$CC`` into the folder of the contact tables' cache
  (:data:`railcosim.models.contact_geometry.CACHE_ENV`: ``$RAILCOSIM_CACHE_DIR``, else
  ``$XDG_CACHE_HOME/railcosim``, else ``~/.cache/railcosim``; with the cache ``off``, a temporary folder of the
  process), named by the digest of the sources, so a changed source is compiled again and a stale library is
  never loaded.

``RAILCOSIM_KERNELS=numpy`` (read when a subsystem is set up) runs the numpy reference everywhere: the
reference the kernels are tested and benchmarked against.

Not covered by the kernels (they run the numpy reference): the iterated coupling, the vehicle with
``contact_spin = "free-rolling"``, and, on the track, the first step after the static initialisation and a
correction close to a window end (both rare; the kernel hands such a step back untouched).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path

import numpy as np

CSRC = Path(__file__).resolve().parent / "csrc"  # package data (pyproject.toml), beside this module
SOURCES = ("vehicle_step.c", "track_step.c")
KERNELS_ENV = "RAILCOSIM_KERNELS"
"""``numpy``: run the numpy reference instead of the compiled kernels (anything else, or unset: compiled where
available)."""
BUILD_RECORD = "kernels.json"
"""Written by ``railcosim build`` into an FMU's ``models/csrc/``: the library it compiled, or why none."""
CFLAGS = ("-O3", "-shared", "-fPIC", "-fno-fast-math")


def source_digest() -> str:
    """Digest of the kernel sources and flags (names the compiled library)."""
    h = hashlib.sha256(" ".join(CFLAGS).encode())
    for name in SOURCES:
        h.update((CSRC / name).read_bytes())
    return h.hexdigest()[:16]


def library_name() -> str:
    return f"railcosim_kernels_{source_digest()}.so"


def compile_library(dest: Path, sources: tuple[Path, ...] | None = None, name: str | None = None
                    ) -> tuple[Path | None, str]:
    """Compile the kernel sources (or ``sources``, into the library ``name``) into ``dest`` with ``$CC``;
    ``(path, "")`` or ``(None, why not)``."""
    if not sys.platform.startswith("linux"):
        return None, f"no kernel build for platform {sys.platform}"
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        return None, f"no C compiler ({cc}; set $CC)"
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / (name or library_name())
    paths = [str(p) for p in sources] if sources is not None else [str(CSRC / s) for s in SOURCES]
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=dest)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *CFLAGS, "-o", tmp, *paths, "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return None, f"compiling {', '.join(Path(p).name for p in paths)} with {cc} failed: {proc.stderr.strip()[:300]}"
        os.replace(tmp, out)  # atomic: parallel workers may compile at once
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out, ""


def _cache_dir() -> Path:
    """The contact tables' cache folder (one cache setting for both), or a temporary folder of this process."""
    import atexit

    from .contact_geometry import _cache_dir as tables_cache_dir

    folder = tables_cache_dir()
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix="railcosim_kernels_"))
        atexit.register(shutil.rmtree, folder, True)
    return folder


@cache
def _load() -> tuple[ctypes.CDLL | None, str]:
    record = CSRC / BUILD_RECORD
    if record.is_file():  # inside an FMU: what its build compiled, never a compile on the host
        rec = json.loads(record.read_text())
        if not rec.get("library"):
            return None, f"this FMU was built without compiled kernels ({rec.get('reason', 'no reason recorded')})"
        path = CSRC / rec["library"]
        if rec["library"] != library_name() or not path.is_file():
            return None, f"this FMU's kernel library {rec['library']} does not match its sources"
        return _with_argtypes(*_open(path))
    return _with_argtypes(*cached_library(library_name(), None))


def _open(path: Path) -> tuple[ctypes.CDLL | None, str]:
    try:
        return ctypes.CDLL(str(path)), ""
    except OSError as exc:
        return None, f"loading {path.name} failed: {exc}"


def cached_library(name: str, sources: tuple[Path, ...] | None) -> tuple[ctypes.CDLL | None, str]:
    """The library ``name`` from the cache folder (:func:`_cache_dir`), compiled there from ``sources`` (None:
    the kernels') first when it is not there; ``(library, "")`` or ``(None, why not)``."""
    path = _cache_dir() / name
    if not path.is_file():
        built, why = compile_library(path.parent, sources, name)
        if built is None:
            return None, why
    return _open(path)


def _with_argtypes(lib: ctypes.CDLL | None, why: str) -> tuple[ctypes.CDLL | None, str]:
    if lib is None:
        return None, why
    lib.railcosim_vehicle_step.argtypes = [ctypes.c_void_p]
    lib.railcosim_vehicle_step.restype = ctypes.c_int
    lib.railcosim_track_step.argtypes = [ctypes.c_void_p]
    lib.railcosim_track_step.restype = ctypes.c_int
    lib.railcosim_rigid_step.argtypes = [ctypes.c_void_p]
    lib.railcosim_rigid_step.restype = ctypes.c_int
    return lib, ""


def wanted() -> bool:
    """Whether the compiled kernels are asked for (``$RAILCOSIM_KERNELS`` is not ``numpy``)."""
    return os.environ.get(KERNELS_ENV, "").strip().lower() != "numpy"


def library() -> ctypes.CDLL | None:
    """The loaded kernel library, or None (numpy reference) when not wanted or not available."""
    return _load()[0] if wanted() else None


def status() -> str:
    """One line for a run's output: which implementation steps the vehicle and the track, and why."""
    if not wanted():
        return f"numpy reference ({KERNELS_ENV}=numpy)"
    lib, why = _load()
    if lib is None:
        return f"numpy reference, slower: compiled kernels unavailable ({why})"
    return "compiled C kernels"


# --------------------------------------------------------------------------------------------------------------
# The argument structs (the C structs VehStep and TrkStep, field for field)
# --------------------------------------------------------------------------------------------------------------
_P = ctypes.c_void_p
_D = ctypes.c_double
_I = ctypes.c_int


class VehStep(ctypes.Structure):
    _fields_ = [(n, _I) for n in ("n", "k", "yaw", "max_iter", "ncell", "pad_")] + \
               [(n, _D) for n in ("alpha", "c0", "c1", "c2", "c3", "c4", "c5", "dt", "speed", "tol", "chord_rate",
                                  "y0", "inv_dy", "r_ref", "mu_inv")] + \
               [(n, _P) for n in ("cells", "iw", "K", "B_V", "B_A", "K_hat", "neg_K_hat", "ext_L", "gravity", "u",
                                  "i_ext", "i_model", "st", "W", "N", "diag")] + \
               [(n, _D) for n in ("t_out", "x0", "t0")] + \
               [(n, _P) for n in ("y", "ws_off", "cp_rows", "o_cb", "d_cb", "o_cba", "d_cba", "o_wsYZ", "d_wsYZ", "o_F",
                                  "o_N", "o_scalar", "o_wsx", "o_wsvx", "o_cd", "o_cv")]


class TrkStep(ctypes.Structure):
    _fields_ = [(n, _I) for n in ("k", "n", "nv", "n_st", "n_win", "n_total", "m", "max_offset", "u_band")] + \
               [("np_", _I * 2), ("off", _I * 2), ("cnt", _I * 2), ("has_irr", _I), ("n_int", _I)] + \
               [(n, _D) for n in ("h", "spacing", "lead", "length_m", "alpha", "c0", "c1", "irr_x0", "irr_x_end",
                                  "irr_dx")] + \
               [(n, _P) for n in ("u", "i_x", "i_vx", "i_F", "y", "o_motion", "o_model", "S", "F", "f_held", "ctl",
                                  "pt_base")] + \
               [("corr_ops", _P * 2), ("corr_z", _P * 2)] + \
               [(n, _P) for n in ("corr", "update", "herm", "a_tptr", "a_offs", "a_vals", "a_rptr", "a_rows",
                                  "fac", "inv_diag")] + [("band", _I * 2), ("a_nt", _I)] + [(n, _P) for n in ("tab", "irr", "work")]


class RigStep(ctypes.Structure):
    _fields_ = [(n, _I) for n in ("k", "has_irr", "n_int", "advance")] + \
               [(n, _D) for n in ("h", "length_m", "irr_x0", "irr_x_end", "irr_dx")] + \
               [(n, _P) for n in ("u", "i_x", "i_vx", "y", "o_motion", "o_model", "irr")]


def _ptr(keep: list, arr, dtype) -> int:
    """The address of ``arr`` as a C-contiguous array of ``dtype`` (a copy when it is not one: kept alive in
    ``keep``; arrays the kernel writes must already be such, see :func:`_out`)."""
    a = np.ascontiguousarray(arr, dtype=dtype)
    keep.append(a)
    return a.ctypes.data


def _out(arr: np.ndarray) -> int:
    if not (arr.dtype == np.float64 and arr.flags.c_contiguous and arr.flags.writeable):
        raise ValueError("a kernel's output array must be a writable C-contiguous float64 array")
    return arr.ctypes.data


VEHICLE_STATE_EXTRA = 16 * 3 + 9 + 2 + 32 + 16
"""The vehicle state buffer: X, V, A, F_nl, F_ext, X_static, F_add_now, F_add_next [n each], then the wheel forces now, one and two
steps earlier [16 each], the external inputs of the last step [9], how many earlier wheel-force sets are held
(0, 1, 2), whether the last step's external inputs are held (0, 1), the rails of the last step [4, 4, 2] and the
track frame's velocities at the wheel-sets' DOF [4, k] in 16 (``VehicleDynamics.V_frame``) (the ``ST_*`` offsets
of ``csrc/vehicle_step.c``)."""


def vehicle_state_size(n: int) -> int:
    return 8 * n + VEHICLE_STATE_EXTRA


class VehicleKernel:
    """The compiled predictive step bound to one vehicle's arrays (built by the vehicle subsystem)."""

    def __init__(self, lib, **kw):
        self._keep: list = []
        k, d, i = self._keep, np.float64, np.intp
        s = VehStep()
        for name in ("n", "k", "yaw", "max_iter", "ncell"):
            setattr(s, name, int(kw[name]))
        for name in ("alpha", "c0", "c1", "c2", "c3", "c4", "c5", "dt", "speed", "tol", "chord_rate", "y0",
                     "inv_dy", "r_ref", "mu_inv"):
            setattr(s, name, float(kw[name]))
        for name in ("cells", "K", "B_V", "B_A", "K_hat", "neg_K_hat", "ext_L", "gravity", "ws_off", "cp_rows"):
            setattr(s, name, _ptr(k, kw[name], d))
        for name in ("iw", "i_ext", "i_model", "o_cb", "d_cb", "o_cba", "d_cba", "o_wsYZ", "d_wsYZ", "o_F", "o_N",
                     "o_scalar", "o_wsx", "o_wsvx", "o_cd", "o_cv"):
            setattr(s, name, _ptr(k, kw[name], i))
        s.x0, s.t0 = float(kw["x0"]), float(kw["t0"])
        self.u, self.st = kw["u"], kw["st"]
        self.W, self.N = np.zeros(16), np.zeros(8)
        self.diag = np.zeros(2)
        s.u = self.u.ctypes.data
        s.st, s.y = _out(self.st), _out(kw["y"])
        s.W, s.N, s.diag = (_out(a) for a in (self.W, self.N, self.diag))
        self._s = s
        self._arg = ctypes.addressof(s)
        self._fn = lib.railcosim_vehicle_step

    def step(self, t_out: float) -> int:
        """One step to the time ``t_out`` [s] (the outputs' time); the Newton iterations (> 0), or < 0 when the
        iteration did not converge (nothing changed then)."""
        self._s.t_out = t_out
        return self._fn(self._arg)


def factor_bands(fac, nv: int) -> list[int]:
    """The half-bandwidth of each plane's block (vertical rows ``0 .. nv - 1``, lateral the rest) of the track
    window's banded Cholesky factor U (``fac`` [n, u + 1]: LAPACK's upper band storage, transposed,
    ``fac[j, u + i - j] = U[i, j]``): the largest d with a nonzero U[i, i + d] in it (0 for none); the kernel's
    substitutions leave out the rest of the shared band. The factor is the window's for good (the window's
    matrices do not change when it moves, nothing factorises again), so this is read once, when the kernel is
    bound."""
    fac = np.asarray(fac, dtype=np.float64)
    n, u = fac.shape[0], fac.shape[1] - 1
    band = []
    for lo, hi in ((0, nv), (nv, n)):
        b = 0
        for d in range(1, u + 1):  # U[i, i + d] = fac[i + d, u - d], i and i + d in the block
            if np.any(fac[lo + d:hi, u - d] != 0.0):
                b = d
        band.append(b)
    return band


def rhs_operator_stencils(indptr, indices, data, n: int):
    """The track's CSR right-hand-side operator ``[A_v A_a -K]`` (n x 3n) by rows on one pattern for its three
    blocks (the union of theirs; a block without an entry there holds 0), as stencils: the rows with the same
    entries (bit for bit) at the same column offsets share one (the track is uniform: a DOF's rows at all inner
    stations of the window are the same). ``(tptr [T + 1], offs [E], vals [E, 3], rptr [T + 1], rows [n])``:
    stencil t has the column offsets (column - row) ``offs[tptr[t]:tptr[t + 1]]``, ascending, with their three
    entries, and is the rows ``rows[rptr[t]:rptr[t + 1]]``; the stencils are ordered by their count of entries.
    The kernel loads one offset for the three products (the blocks of the track's operator share their pattern,
    to the explicit zeros of K), takes each stencil's rows in one loop of known length, and its operand is a
    few kilobytes instead of the whole operator."""
    indptr, indices = np.asarray(indptr, dtype=np.int64), np.asarray(indices, dtype=np.int64)
    if indptr.shape != (n + 1,) or (indices.size and (indices.min() < 0 or indices.max() >= 3 * n)):
        raise ValueError("the track window's rhs operator is not n x 3n")
    row_of = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    block, col = np.divmod(indices, n)
    key, at = np.unique(row_of * n + col, return_inverse=True)
    vals = np.zeros((key.size, 3))
    np.add.at(vals, (at, block), np.asarray(data, dtype=np.float64))
    start = np.searchsorted(key // n, np.arange(n + 1))
    stencils: dict[bytes, list[int]] = {}
    entries = {}
    for i in range(n):
        offs = (key[start[i]:start[i + 1]] % n - i).astype(np.int32)
        v = np.ascontiguousarray(vals[start[i]:start[i + 1]])
        sig = offs.tobytes() + b"|" + v.tobytes()
        stencils.setdefault(sig, []).append(i)
        entries[sig] = (offs, v)
    order = sorted(stencils, key=lambda sig: (len(entries[sig][0]), stencils[sig][0]))
    tptr = np.concatenate(([0], np.cumsum([len(entries[sig][0]) for sig in order]))).astype(np.int32)
    rptr = np.concatenate(([0], np.cumsum([len(stencils[sig]) for sig in order]))).astype(np.int32)
    offs = np.concatenate([entries[sig][0] for sig in order] or [np.zeros(0, np.int32)]).astype(np.int32)
    v = np.concatenate([entries[sig][1] for sig in order] or [np.zeros((0, 3))])
    rows = np.concatenate([stencils[sig] for sig in order] or [np.zeros(0, np.int64)]).astype(np.int32)
    return tptr, offs, np.ascontiguousarray(v, dtype=np.float64), rptr, rows


class TrackKernel:
    """The compiled predictive step bound to one track window's arrays (built by the track subsystem)."""

    def __init__(self, lib, **kw):
        self._keep: list = []
        k, d, i = self._keep, np.float64, np.intp
        s = TrkStep()
        for name in ("k", "n", "nv", "n_st", "n_win", "n_total", "m", "max_offset", "u_band", "has_irr", "n_int"):
            setattr(s, name, int(kw[name]))
        for name in ("np_", "off", "cnt"):
            getattr(s, name)[:] = [int(v) for v in kw[name]]
        for name in ("h", "spacing", "lead", "length_m", "alpha", "c0", "c1", "irr_x0", "irr_x_end", "irr_dx"):
            setattr(s, name, float(kw[name]))
        for name in ("corr", "update", "herm", "fac", "inv_diag", "tab", "irr"):
            setattr(s, name, _ptr(k, kw[name], d))
        s.band[:] = factor_bands(kw["fac"], int(kw["nv"]))
        tptr, offs, vals, rptr, rows = rhs_operator_stencils(kw["a_indptr"], kw["a_indices"], kw["a_data"], int(kw["n"]))
        s.a_tptr, s.a_offs, s.a_rptr, s.a_rows = (_ptr(k, a, np.int32) for a in (tptr, offs, rptr, rows))
        s.a_vals, s.a_nt = _ptr(k, vals, d), len(tptr) - 1
        for name in ("i_x", "i_vx", "i_F", "o_motion", "o_model", "pt_base"):
            setattr(s, name, _ptr(k, kw[name], i))
        s.corr_ops[0], s.corr_ops[1] = (_ptr(k, a, d) for a in kw["corr_ops"])
        s.corr_z[0], s.corr_z[1] = (_ptr(k, a, d) for a in kw["corr_z"])
        self.work = np.zeros(2 * int(kw["n"]))
        s.work = _out(self.work)
        for name in ("u", "y", "S", "F", "f_held", "ctl"):
            setattr(s, name, _out(kw[name]))
        self._s = s
        self._arg = ctypes.addressof(s)
        self._fn = lib.railcosim_track_step

    def step(self) -> int:
        """One step; 0 done, 1 handed back untouched (the caller runs the reference)."""
        return self._fn(self._arg)


class RigidKernel:
    """The rigid track's step (its outputs from the irregularities) bound to one rigid track's arrays."""

    def __init__(self, lib, **kw):
        self._keep: list = []
        k = self._keep
        s = RigStep()
        for name in ("k", "has_irr", "n_int"):
            setattr(s, name, int(kw[name]))
        for name in ("h", "length_m", "irr_x0", "irr_x_end", "irr_dx"):
            setattr(s, name, float(kw[name]))
        for name in ("i_x", "i_vx", "o_motion", "o_model"):
            setattr(s, name, _ptr(k, kw[name], np.intp))
        s.irr = _ptr(k, kw["irr"], np.float64)
        s.u, s.y = _out(kw["u"]), _out(kw["y"])
        self._s = s
        self._arg = ctypes.addressof(s)
        self._fn = lib.railcosim_rigid_step

    def step(self, advance: bool) -> int:
        """The outputs at the end of the step (``advance``) or now; 0 done, 1 handed back untouched."""
        self._s.advance = int(advance)
        return self._fn(self._arg)
