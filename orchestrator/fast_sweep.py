"""The master's sweep over FMUs in one compiled call (``orchestrator/csrc/fmi_sweep.c``, loaded with ctypes).

When every component of a system is an FMU (:class:`~railcosim.orchestrator.fmu_component.FmuComponent`, ours or
anyone's) with Real connections only, a sweep of :class:`~railcosim.orchestrator.master.MasterAlgorithm` (and
the step of :class:`~railcosim.orchestrator.master.Jacobi`) is one call into C instead of, per component, three
FMI calls through ctypes and the Python around them: the same inputs gathered from the interface vector, the
same ``fmi2SetReal``, ``fmi2DoStep`` and ``fmi2GetReal`` of the FMUs' own binaries in the same order, the same
finiteness check and scatter of the outputs. The interface, the FMUs' states and everything the master
records are the same, bit for bit (``tests/test_fast_sweep.py``).

Statuses: the compiled sweep stops at the first call that returns anything but fmi2OK and hands it to the
component, which treats it as its Python path does (:meth:`FmuComponent._hot_status`: a warning is kept and the
sweep goes on from the next call; anything above is the same error, with the messages the FMU logged). The
messages attached to a call's error are those the FMU logged since the sweep reached that component (its
earlier calls of the sweep, which returned fmi2OK, included); the time a warning is stamped with is the start
of the step for every call of the sweep.

The Python path runs instead when a component is not an FMU, has String connections, has a method replaced
on the instance (a test's or a benchmark's wrapper), when no C compiler is present (the library is compiled on
first use into the kernels' cache folder, :mod:`railcosim.models.kernels`) or when
``RAILCOSIM_MASTER_SWEEP=python``.

The GIL: for railcosim's own FMUs (pythonfmu behind ``fmus/status_shim.c``) the call holds it, as the Python
path's calls do (:func:`railcosim.orchestrator.fmu_component._hot_functions`); with any other FMU in the system
it is released during the call, as fmpy releases it (such a binary may call the logger from a thread of its
own).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

SOURCE = Path(__file__).resolve().parent / "csrc" / "fmi_sweep.c"  # package data (pyproject.toml)
SWEEP_ENV = "RAILCOSIM_MASTER_SWEEP"
"""``python``: the master's Python sweep even where the compiled one applies (anything else, or unset: compiled
where it applies)."""

_P, _LL, _I, _D = ctypes.c_void_p, ctypes.c_longlong, ctypes.c_int, ctypes.c_double


class SweepComp(ctypes.Structure):
    _fields_ = [(n, _P) for n in ("instance", "set_real", "do_step", "get_real", "vr_in", "buf_in", "in_idx",
                                  "in_sampled", "vr_out", "buf_out", "out_idx")] + \
               [(n, _LL) for n in ("n_in", "n_out", "n_conn")] + [("kind", _I), ("pad_", _I)]


class Sweep(ctypes.Structure):
    _fields_ = [("comps", _P), ("n_comp", _LL), ("t", _D), ("h", _D), ("u_in", _P), ("u_start", _P),
                ("u_out", _P), ("at_comp", _LL), ("at_phase", _I), ("status", _I)]


def _library_name() -> str:
    from railcosim.models.kernels import CFLAGS

    h = hashlib.sha256(" ".join(CFLAGS).encode())
    h.update(SOURCE.read_bytes())
    return f"railcosim_sweep_{h.hexdigest()[:16]}.so"


@cache
def _load() -> tuple[ctypes.CDLL | None, str]:
    from railcosim.models.kernels import cached_library

    return cached_library(_library_name(), (SOURCE,))


def wanted() -> bool:
    return os.environ.get(SWEEP_ENV, "").strip().lower() != "python"


_OWN = ("do_step", "set_input_values", "get_output_values", "_hot_status")
_PHASE_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
"""The FMI call of each phase of ``railcosim_fmi_sweep`` (0 set, 1 step, 2 get)."""


def _refusal(master, comp, i: int) -> str:
    """Why component ``i`` keeps the master to its Python sweep ("" when nothing does)."""
    from railcosim.orchestrator.fmu_component import FmuComponent

    sys_ = master.system
    if type(comp) is not FmuComponent:
        return f"{comp.name} is not an FMU"
    if any(name in vars(comp) for name in _OWN):
        return f"{comp.name} has a method replaced on the instance"
    if comp.slave is None or comp._failed:
        return f"{comp.name} is not instantiated"
    if sys_.string_inputs[i] or sys_.string_outputs[i]:
        return f"{comp.name} has String connections"
    for handle, names in ((master._in_handle[i], sys_.input_names[i]), (master._out_handle[i], master._read_names[i])):
        if names and (handle is None or type(handle) is not FmuComponent._Handle or not handle.real):
            return f"{comp.name} has connections that are not Real"
    return ""


def _why_not(master) -> str:
    if not wanted():
        return f"{SWEEP_ENV}=python"
    comps = list(master.system.components)
    if not comps:
        return "no component"
    for i, c in enumerate(comps):
        why = _refusal(master, c, i)
        if why:
            return why
    return _load()[1]


def build(master) -> CompiledSweep | None:
    """The compiled sweep of ``master`` (set up), or None where the Python sweep runs (module docstring); why
    not is kept for :func:`describe`."""
    master._sweep_note = _why_not(master)
    if master._sweep_note:
        return None
    return CompiledSweep(_load()[0], master)


def describe(master) -> str:
    """For a run's summary: ``"compiled"``, or ``"Python (why)"`` (as decided when the master was set up)."""
    if master._fast is not None:
        return "compiled"
    return f"Python ({getattr(master, '_sweep_note', '') or 'the master was not set up'})"


class CompiledSweep:
    """The sweep over the FMUs of one set-up master (:func:`build`)."""

    def __init__(self, lib: ctypes.CDLL, master) -> None:
        sys_ = master.system
        self.master = master
        self.comps = list(sys_.components)
        n = len(self.comps)
        self._keep: list[Any] = []
        arr = (SweepComp * n)()
        self._views: list[np.ndarray | None] = []
        for i, c in enumerate(self.comps):
            sc = arr[i]
            sc.instance = c.slave.component
            for field, fname in (("set_real", "fmi2SetReal"), ("do_step", "fmi2DoStep"), ("get_real", "fmi2GetReal")):
                setattr(sc, field, ctypes.cast(c._raw[fname], _P).value)
            h_in, h_out = master._in_handle[i], master._out_handle[i]
            if sys_.input_names[i]:
                vrs, buf, k, _ = h_in.arrays
                idx = np.ascontiguousarray(sys_.input_index[i], dtype=np.intp)
                samp = np.ascontiguousarray(sys_.input_sampled[i], dtype=np.uint8)
                self._keep += [idx, samp]
                sc.vr_in, sc.buf_in, sc.n_in = ctypes.addressof(vrs), ctypes.addressof(buf), k
                sc.in_idx, sc.in_sampled = idx.ctypes.data, samp.ctypes.data
                sc.kind = master._sampled_kind[i]
            if master._read_names[i]:
                vrs, buf, k, view = h_out.arrays
                out = np.ascontiguousarray(sys_.output_index[i], dtype=np.intp)
                self._keep.append(out)
                sc.vr_out, sc.buf_out, sc.n_out = ctypes.addressof(vrs), ctypes.addressof(buf), k
                sc.out_idx, sc.n_conn = out.ctypes.data, master._n_connected[i]
                self._views.append(view)
            else:
                self._views.append(None)
        self._arr = arr
        s = Sweep()
        s.comps, s.n_comp = ctypes.addressof(arr), n
        self._s = s
        self._arg = ctypes.addressof(s)
        self._known: list[tuple[np.ndarray, int]] = []
        shimmed = all(getattr(c, "_raw_holds_gil", False) for c in self.comps)
        proto = (ctypes.PYFUNCTYPE if shimmed else ctypes.CFUNCTYPE)(ctypes.c_int, ctypes.c_void_p)
        self._fn = proto(ctypes.cast(lib.railcosim_fmi_sweep, _P).value)

    def run(self, t: float, h: float, u_in: np.ndarray, u_start: np.ndarray | None, u_out: np.ndarray,
            step: int) -> None:
        """One sweep from ``t`` by ``h``: inputs from ``u_in`` (the sampled ones from ``u_start``, when given),
        outputs into ``u_out`` (arrays of the interface, float64, contiguous)."""
        s, comps, addr = self._s, self.comps, self._address
        s.t, s.h = t, h
        s.u_in, s.u_out = addr(u_in), addr(u_out)
        s.u_start = None if u_start is None else addr(u_start)
        s.at_comp, s.at_phase = 0, 0
        marks = []
        for c in comps:
            c._t = t
            marks.append(c._n_logged)
        fn, arg = self._fn, self._arg
        while True:
            r = fn(arg)
            if r == 0:
                break
            i, phase = s.at_comp, s.at_phase
            self._take_last(i + (phase == 3))
            if r == 2:  # a non-finite output: the Python path's error
                self.master._check_finite(i, self._views[i].copy(), step, t)
                raise AssertionError("compiled sweep: non-finite output not confirmed")  # pragma: no cover
            c = comps[i]
            c._hot_status(_PHASE_CALLS[phase], s.status, marks[i], t, h)
            # a warning (kept by _hot_status): on with the next call
            marks[i] = c._n_logged
            s.at_phase = phase + 1
        self._take_last(len(comps))

    def _address(self, a: np.ndarray) -> int:
        """The data address of ``a``, a contiguous float64 array (the last three arrays' addresses kept: a
        step's interface vector is the next step's start, so most are known)."""
        known = self._known
        for k in range(len(known)):
            if known[k][0] is a:
                return known[k][1]
        if not (a.dtype == np.float64 and a.flags.c_contiguous):
            raise ValueError("the compiled sweep needs contiguous float64 interface arrays")
        try:
            address = ctypes.addressof(ctypes.c_char.from_buffer(a))  # cheaper than a.ctypes.data
        except (TypeError, ValueError):  # a read-only array
            address = a.ctypes.data
        known.insert(0, (a, address))
        del known[3:]
        return address

    def _take_last(self, upto: int) -> None:
        """The master's last read outputs of components ``0..upto-1`` (copies, as the Python path keeps them)."""
        last = self.master._last
        for i in range(upto):
            v = self._views[i]
            if v is not None:
                last[i] = v.copy()
