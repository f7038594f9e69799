"""An FMI 2.0 co-simulation FMU behind the :class:`~railcosim.models.component.Component` interface.

Any FMU that a scenario names (ours or a user's own) is driven through fmpy's low-level
:class:`fmpy.fmi2.FMU2Slave`. Value references are resolved once; set/get use prebuilt ctypes arrays, and
the step's calls go to the binary's functions directly (:func:`_hot_functions`). Every ``doStep`` passes
``noSetFMUStatePriorToCurrentPoint = False`` since an iterating master may roll it back, and every
state got with ``fmi2GetFMUstate`` is freed by :meth:`free_state` (states leak otherwise).
Messages the FMU logs are kept and attached to errors.

Statuses (FMI 2.0 §2.1.3, co-simulation §4.2.3), as :class:`FmuComponent` reports them:

* ``fmi2Warning`` returned by a call, or a message the FMU logs with status ``fmi2Warning``: the run goes on;
  the warning is logged (logger ``railcosim.fmu``, which without a configured handler prints to stderr) and
  kept in :attr:`FmuComponent.warnings` (the run's ``summary.json`` lists them);
* ``fmi2Discard`` from ``fmi2DoStep`` with ``fmi2GetBooleanStatus(fmi2Terminated)`` true (the FMU ends the
  simulation): :class:`~railcosim.orchestrator.master.ComponentTerminated`, which ends the run as a finished
  one (:class:`~railcosim.orchestrator.master.Execution`); without terminateSimulation the step could not be
  completed and cannot be retried with a shorter step by railcosim's fixed-step masters: :class:`FmuError`;
* ``fmi2Error``, ``fmi2Fatal`` (or any other value): :class:`FmuError`, naming the call, the status and the
  messages the FMU logged during the call.

See ``docs/reference/fmi-stop-semantics.md``.
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import functools
import logging
import math
import os
import re
import shutil
import signal
import tempfile
import threading
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2ValueReference,
)

from railcosim.models.component import Component, Port
from railcosim.orchestrator.master import ComponentTerminated

log = logging.getLogger("railcosim.fmu")
"""Where FMU warnings go (see the module docstring); Python's last-resort handler prints them to stderr."""

STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
"""``fmi2Status`` values by number (FMI 2.0 ``fmi2TypesPlatform.h``)."""

FMI2_TERMINATED = 3
"""``fmi2StatusKind`` ``fmi2Terminated``: asked with ``fmi2GetBooleanStatus`` after an ``fmi2Discard``."""

FMI2_LAST_SUCCESSFUL_TIME = 2
"""``fmi2StatusKind`` ``fmi2LastSuccessfulTime``: asked with ``fmi2GetRealStatus`` after an ``fmi2Discard``."""

MAX_WARNINGS = 20
"""Distinct warnings (call and message) an FMU component keeps and logs; further ones are counted only."""

LOG_KEPT = 200
"""Log messages an FMU component keeps (the newest; older ones are dropped, so that a long run that logs
every step holds no growing list)."""


def status_name(status: int) -> str:
    """``fmi2OK`` ... ``fmi2Pending`` for an ``fmi2Status`` value; any other value as ``status N (not an
    fmi2Status)``."""
    return STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"status {status} (not an fmi2Status)"

_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


def variable_unit(v) -> str:
    """A variable's unit: its ``unit`` attribute, its declared type's, or a ``[unit]`` heading its description."""
    if getattr(v, "unit", None):
        return str(v.unit)
    dt = getattr(v, "declaredType", None)
    if dt is not None and getattr(dt, "unit", None):
        return str(dt.unit)
    d = (v.description or "").strip()
    if d.startswith("[") and "]" in d:
        return d[1:d.index("]")]
    return ""


def _nominal(v) -> float:
    """A variable's nominal magnitude (FMI ``nominal`` attribute), else that of the same-named railcosim port."""
    nom = getattr(v, "nominal", None)
    if nom not in (None, ""):
        try:
            val = abs(float(nom))
            if val > 0:
                return val
        except ValueError:
            pass
    return _KNOWN_NOMINALS().get(v.name, 1.0)


@functools.cache
def _KNOWN_NOMINALS() -> dict[str, float]:
    from railcosim.models.ports import nominal_by_name

    return nominal_by_name()


EXTRACT_PREFIX = "railcosim_fmu_"
"""Extraction folders are ``<tmp>/railcosim_fmu_<pid>_<component>_<random>``: the pid tells whose they are."""

_extracted: set[str] = set()
_cleanup_lock = threading.Lock()
_handlers_installed = False
_reusable: dict[tuple[str, int, int], list[str]] = {}
"""Extraction folders of FMU files whose instance this process freed after a normal end, by the file's
(resolved path, size, mtime): the next instance of the same file takes one instead of extracting again
(:func:`_extraction_for`)."""


def _file_key(path) -> tuple[str, int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return str(Path(path).resolve()), st.st_size, st.st_mtime_ns


@functools.lru_cache(maxsize=64)
def _description(key: tuple[str, int, int]):
    return read_model_description(key[0])


def model_description(path):
    """fmpy's ``read_model_description`` of the FMU file ``path`` (validated against the schema), read once per
    file as it is on disk (resolved path, size, mtime) in a process: a sweep's next case does not parse and
    validate its FMUs' modelDescriptions again. The object is shared: read it, never change it."""
    key = _file_key(path)
    return read_model_description(str(path)) if key is None else _description(key)


def _extraction_for(path, name: str) -> str:
    """A folder holding the FMU file ``path`` extracted: one a freed instance of the same file left (its
    binary already loaded and, for a pythonfmu FMU, its Python package already imported: a sweep's next case
    starts without either), or a new one."""
    key = _file_key(path)
    with _cleanup_lock:
        free = _reusable.get(key, []) if key is not None else []
        while free:
            d = free.pop()
            if Path(d).is_dir():
                return d
            _extracted.discard(d)
    d = tempfile.mkdtemp(prefix=f"{EXTRACT_PREFIX}{os.getpid()}_{name}_")
    with _cleanup_lock:
        _extracted.add(d)
    extract(path, d)
    return d


def _release_extraction(path, folder: str) -> None:
    """Offer ``folder`` (its instance freed after a normal end) to the next instance of the same FMU file."""
    key = _file_key(path)
    if key is None:
        return
    with _cleanup_lock:
        if folder in _extracted:
            _reusable.setdefault(key, []).append(folder)


def _remove_extracted() -> None:
    """Remove every folder this process extracted FMUs into (at exit, on SIGTERM, on an unhandled SIGINT)."""
    with _cleanup_lock:
        for d in list(_extracted):
            shutil.rmtree(d, ignore_errors=True)
        _extracted.clear()


atexit.register(_remove_extracted)


def _on_signal(signum, frame, previous) -> None:
    _remove_extracted()
    if callable(previous):
        previous(signum, frame)
    else:  # SIG_DFL: end as the signal would have, with its exit status
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)


def _install_signal_handlers() -> None:
    """Remove the extraction folders on SIGTERM (whose default action skips ``atexit``) and on SIGINT when
    no Python handler turns it into KeyboardInterrupt (then ``atexit`` removes them as the process ends).
    Previous handlers are called afterwards; ignored signals stay ignored. Main thread only (elsewhere
    Python cannot set handlers, and ``atexit`` alone applies). SIGKILL cannot be caught: the folders of
    dead processes are removed by the next run (:func:`_remove_stale`)."""
    global _handlers_installed
    if _handlers_installed or threading.current_thread() is not threading.main_thread():
        return
    _handlers_installed = True
    for sig in (signal.SIGTERM, signal.SIGINT):
        previous = signal.getsignal(sig)
        if previous in (signal.SIG_IGN, None) or previous is signal.default_int_handler:
            continue
        signal.signal(sig, functools.partial(_on_signal, previous=previous))


HOT_CALLS = ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
"""The FMI functions of a macro step (the hot path calls them without fmpy's wrapper)."""


def _holds_gil(unzip: Path) -> bool:
    """Whether the FMU's hot calls are made holding the GIL: an FMU built by railcosim (see :func:`_hot_functions`)."""
    return (unzip / "resources" / "status_shim.txt").is_file()


def _hot_functions(slave: FMU2Slave, unzip: Path) -> dict[str, Any]:
    """:data:`HOT_CALLS` of the FMU's binary, as the hot path calls them.

    For an FMU built by railcosim (``resources/status_shim.txt``: pythonfmu's binary behind railcosim's C
    wrapper, which runs the slave's Python on the calling thread) they are called holding the GIL (ctypes'
    ``PYFUNCTYPE``): pythonfmu then finds the GIL with its thread instead of the host releasing it and
    pythonfmu taking it back (about 1 µs a call saved). Any other
    FMU's functions are called as fmpy calls them, the GIL released: such a binary may call the logger from
    a thread of its own while the call waits for it."""
    raw = {f: slave._functions[f] for f in HOT_CALLS}
    if not _holds_gil(unzip):
        return raw
    return {f: ctypes.PYFUNCTYPE(fn.restype, *fn.argtypes)(ctypes.cast(fn, ctypes.c_void_p).value)
            for f, fn in raw.items()}


def _remove_stale() -> None:
    """Remove extraction folders left by railcosim processes that no longer run (killed with SIGKILL)."""
    for d in Path(tempfile.gettempdir()).glob(f"{EXTRACT_PREFIX}*_*"):
        pid = d.name[len(EXTRACT_PREFIX):].split("_", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except OSError:  # alive, or not ours to signal
            pass


@functools.cache
def _KNOWN_PORTS(n_axles: int = 4) -> dict[str, Port]:
    """railcosim's port tables by name (the track's for ``n_axles`` axles)."""
    from railcosim.models.ports import track_ports, vehicle_ports, wind_ports

    out: dict[str, Port] = {}
    for p in vehicle_ports() + track_ports(n_axles) + wind_ports():
        out.setdefault(p.name, p)
    return out


def _axles_named(names) -> int:
    """The highest wheel-set number k of the port names ``ws<k>_…`` (at least 4)."""
    return max([4] + [int(m.group(1)) for m in map(re.compile(r"ws(\d+)_").match, names) if m])


def _port(v, n_axles: int = 4) -> Port:
    """A variable as a Port; railcosim port names keep their table's prescribed/required flags."""
    known = _KNOWN_PORTS(n_axles).get(v.name)
    pre = bool(known.prescribed) if known is not None else False
    # an input of another FMU with a declared start value keeps it when nothing feeds it
    req = bool(known.required) if known is not None else getattr(v, "start", None) in (None, "")
    return Port(v.name, v.causality, variable_unit(v), v.description or "", _nominal(v), _start_value(v), pre, req)


def fmu_port_types(path) -> dict[str, str]:
    """FMI 2.0 type (``"Real"``, ``"Integer"``, ``"Enumeration"``, ``"Boolean"``, ``"String"``) of every input and
    output of the FMU file ``path``, from its modelDescription (``info`` prints them)."""
    md = model_description(path)
    return {v.name: v.type for v in md.modelVariables if v.causality in ("input", "output")}


class FmuError(RuntimeError):
    """An FMU call failed; the message includes what the FMU logged.

    ``function`` (the FMI function, when known), ``status`` (the ``fmi2Status`` it returned, when known) and
    ``log`` (the messages the FMU logged during the call, else its last ones) say the same for a program."""

    def __init__(self, message: str, *, function: str | None = None, status: int | None = None,
                 log: tuple[str, ...] = ()):
        super().__init__(message)
        self.function = function
        self.status = status
        self.log = tuple(log)


def check_fmu_kind(name: str, path: str) -> None:
    """Refuse, by name, what railcosim cannot drive: not an FMU, FMI other than 2.0, no co-simulation.

    Raises
    ------
    InputError
        naming the component, the file and what is expected.
    """
    import zipfile

    from lxml import etree

    from railcosim.models.errors import InputError

    try:
        with zipfile.ZipFile(path) as zf:
            root = etree.fromstring(zf.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, etree.XMLSyntaxError) as exc:
        raise InputError(f"{path}: component {name}: expected an FMU (zip with modelDescription.xml): {exc}") from None
    version = root.get("fmiVersion", "?")
    if version != "2.0":
        raise InputError(f"{path}: component {name}: an FMI {version} FMU; railcosim drives FMI 2.0 co-simulation "
                         "FMUs only")
    if root.find("CoSimulation") is None:
        kinds = [k for k in ("ModelExchange",) if root.find(k) is not None]
        raise InputError(f"{path}: component {name}: a {' and '.join(kinds) or 'no-interface'}-only FMU; "
                         "railcosim drives FMI 2.0 co-simulation FMUs only (CoSimulation element expected)")


def _start_value(v) -> float:
    """A port's declared start value as a number (Boolean 1/0; String and none: 0)."""
    if v.start in (None, "") or v.type == "String":
        return 0.0
    if v.type == "Boolean":
        return 1.0 if str(v.start).lower() in ("true", "1") else 0.0
    try:
        return float(v.start)
    except (TypeError, ValueError):
        return 0.0


class FmuComponent(Component):
    """Drive one FMU file as a component named ``name``.

    Variables of every FMI 2.0 type (Real, Integer, Enumeration, Boolean, String) are accepted as
    parameters, start values, inputs and outputs: numbers cross the component interface as floats
    (Integer and Enumeration rounded, Boolean 1/0), String values as they are (:meth:`get_strings`,
    :meth:`set_strings`: the master's String connections; ``port_types`` gives every port's type). Each port's ``start``
    is the FMU's declared start value, so an input nobody connects takes it. An FMU that declares
    ``canGetAndSetFMUstate="false"`` runs, but :meth:`save_state` refuses (``can_save_state`` tells a
    master beforehand). A file that is not an FMI 2.0 co-simulation FMU is refused by name
    (:func:`check_fmu_kind`).
    """

    def __init__(self, name: str, fmu_path, parameters: Mapping[str, Any] | None = None,
                 start: Mapping[str, Any] | None = None):
        self.name = name
        self.path = str(fmu_path)
        check_fmu_kind(name, self.path)
        self.md = model_description(self.path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.parameters = dict(parameters or {})
        self.start = dict(start or {})
        # an input given a start value here (a scenario's start table: numbers, strings, booleans) is fed
        io = [v for v in self.md.modelVariables if v.causality in ("input", "output")]
        n_axles = _axles_named(v.name for v in io)
        self.ports = [replace(p, required=False) if p.causality == "input" and p.name in self.start else p
                      for p in (_port(v, n_axles) for v in io)]
        self.can_save_state = bool(self.md.coSimulation.canGetAndSetFMUstate)
        self.port_types: dict[str, str] = {v.name: v.type for v in self.md.modelVariables
                                           if v.causality in ("input", "output")}
        """FMI 2.0 type of every input and output (``"Real"``, ``"Integer"``, ``"Enumeration"``, ``"Boolean"``,
        ``"String"``): read by the master's type check (:func:`railcosim.orchestrator.master.check_system`)."""
        self.string_ports = {k for k, t in self.port_types.items() if t == "String"}
        self.string_starts: dict[str, str] = {
            k: str(self.start.get(k, self.vars[k].start or "")) for k in self.string_ports}
        """Start value of every String port (the ``start`` given here, else the declared one): what an
        unconnected String input keeps (the master's connection table prints it)."""
        self.log_records: collections.deque[tuple[int, str, str]] = collections.deque(maxlen=LOG_KEPT)
        """The newest :data:`LOG_KEPT` messages the FMU logged: ``(fmi2Status, category, text)``."""
        self._n_logged = 0
        self.warnings: list[dict[str, Any]] = []
        """Every distinct warning (first :data:`MAX_WARNINGS`): ``component``, ``function`` (the FMI call that
        returned fmi2Warning, or ``"logger"`` for a message logged with status fmi2Warning), ``status``,
        ``message``, ``first_time_s`` and ``last_time_s`` (start of the step it came in; None: before the first
        step) and ``count``."""
        self.warnings_not_kept = 0
        """Warnings beyond the first :data:`MAX_WARNINGS` distinct ones (counted, not kept)."""
        self._t: float | None = None
        self._unzip = None
        self.slave = None
        self._arr_cache: dict[tuple[str, ...], tuple[Any, Any, int]] = {}
        self._real_only: dict[tuple[str, ...], bool] = {}
        self._failed = False
        self._fatal = False  # fmi2Fatal (or a failure of unknown status): no further call to this FMU at all

    # --- helpers ---------------------------------------------------------------------------------------
    @property
    def messages(self) -> list[str]:
        """The texts of :attr:`log_records`, oldest first."""
        return [text for _, _, text in self.log_records]

    def _log(self, env, instance, status, category, message):
        try:
            # FMI passes a printf format; railcosim's FMUs escape '%' as '%%' (fmpy does not format)
            text = message.decode(errors="replace").replace("%%", "%") if message else ""
            self.log_records.append((int(status), (category or b"").decode(errors="replace"), text))
            self._n_logged += 1
            if status == 1:
                self._warn("logger", 1, text)
        except Exception:  # never raise into C
            pass

    def _logged_since(self, mark: int) -> list[tuple[int, str, str]]:
        """The records logged since the message count was ``mark`` (those still kept)."""
        n = min(self._n_logged - mark, len(self.log_records))
        return list(self.log_records)[len(self.log_records) - n:] if n > 0 else []

    @staticmethod
    def _format_log(records) -> str:
        return "\n".join(f"[{status_name(st)}] {text}" if st else text for st, _, text in records if text)

    def _log_text(self, mark: int | None = None) -> tuple[str, ...]:
        """The messages logged since ``mark`` (all kept ones' last five when none, or when ``mark`` is None),
        formatted ``[status] text`` for all but OK."""
        records = self._logged_since(mark) if mark is not None else []
        records = records or list(self.log_records)[-5:]
        return tuple(f"[{status_name(st)}] {text}" if st else text for st, _, text in records if text)

    def _warn(self, function: str, status: int, message: str) -> None:
        """Keep and log one warning (distinct ones up to :data:`MAX_WARNINGS`; repeats are counted)."""
        for w in self.warnings:
            if w["function"] == function and w["message"] == message:
                w["count"] += 1
                w["last_time_s"] = self._t
                return
        if len(self.warnings) >= MAX_WARNINGS:
            if not self.warnings_not_kept:
                log.warning("%s: more than %d distinct warnings; further ones are counted in summary.json only",
                            self.name, MAX_WARNINGS)
            self.warnings_not_kept += 1
            return
        self.warnings.append({"component": self.name, "function": function, "status": status_name(status),
                              "message": message, "first_time_s": self._t, "last_time_s": self._t, "count": 1})
        when = "before the first step" if self._t is None else f"in the step from t = {self._t:.9g} s"
        what = "logged" if function == "logger" else f"{function} returned {status_name(status)}"
        log.warning("warning from FMU %s (%s) %s: %s%s", self.name, Path(self.path).name, when, what,
                    f": {message}" if message else "")

    def _call(self, what: str, fn, *args):
        mark = self._n_logged
        try:
            return fn(*args)
        except Exception as exc:
            self._failed = True
            logged = self._log_text(mark)
            status = getattr(exc, "status", None)
            self._fatal = status not in (2, 3)  # fmi2Discard and fmi2Error leave fmi2FreeInstance allowed
            raise FmuError(f"{self.name} ({self.path}): {what} failed: {exc}"
                           + ("\nFMU log:\n" + "\n".join(logged) if logged else ""),
                           function=getattr(exc, "function", None), status=status, log=logged) from None

    def _vr_array(self, names: Sequence[str]):
        """(value references, value buffer, count, numpy view of the buffer) of ``names``, kept per list."""
        key = tuple(names)
        hit = self._arr_cache.get(key)
        if hit is None:
            n = len(names)
            vrs = (fmi2ValueReference * n)(*[self.vars[k].valueReference for k in names])
            buf = (fmi2Real * n)()
            hit = (vrs, buf, n, np.frombuffer(buf, dtype=np.float64, count=n) if n else np.zeros(0))
            self._arr_cache[key] = hit
        return hit

    def _raw_call(self, fname: str, *args) -> None:
        """The hot path's FMI call (``fmi2SetReal``, ``fmi2GetReal``): the shared library's function itself (fmpy's
        wrapper adds nothing when no call logger is set), its status checked (:meth:`_hot_status`)."""
        mark = self._n_logged
        status = self._raw[fname](self.slave.component, *args)
        if status:
            self._hot_status(fname, status, mark)

    def _hot_status(self, fname: str, status: int, mark: int, t: float = math.nan, h: float = math.nan) -> None:
        """The status other than fmi2OK of a hot call (:data:`HOT_CALLS`; ``t``, ``h`` those of an fmi2DoStep),
        whoever made it (this component or the master's compiled sweep, :mod:`railcosim.orchestrator.fast_sweep`):
        fmi2Warning is kept and logged, an fmi2Discard of fmi2DoStep asked whether the FMU ends the simulation,
        anything above an error."""
        if fname == "fmi2DoStep":
            if status == 2:
                self._discarded(t, h, mark)
            what = f"doStep at t = {t:.9g} s (h = {h:g} s)"
        else:
            what = {"fmi2SetReal": "setReal", "fmi2GetReal": "getReal"}[fname]
        self._status(what, fname, status, mark)

    def _status(self, what: str, fname: str, status: int, mark: int) -> None:
        """Handle a call's status other than fmi2OK (the messages logged since ``mark`` were logged in it)."""
        logged = self._logged_since(mark)
        if status == 1:
            if not any(st == 1 for st, _, _ in logged):  # a warning the FMU logged is kept already
                self._warn(fname, 1, self._format_log(logged))
            return
        self._failed = True
        self._fatal = status not in (2, 3)
        text = self._log_text(mark)
        raise FmuError(f"{self.name} ({self.path}): {what} failed: {fname} returned {status_name(status)}"
                       + ("\nFMU log:\n" + "\n".join(text) if text else " (the FMU logged nothing)"),
                       function=fname, status=int(status), log=text)

    # --- life cycle ------------------------------------------------------------------------------------
    def setup(self, start_time: float = 0.0) -> None:
        if not _handlers_installed:
            _remove_stale()
        _install_signal_handlers()
        self._unzip = _extraction_for(self.path, self.name)
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_libc.calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_libc.free)
        self._callbacks = cb
        self._raw = _hot_functions(self.slave, Path(self._unzip))
        self._raw_holds_gil = _holds_gil(Path(self._unzip))  # the compiled sweep calls it so too (fast_sweep)
        # logging on: pythonfmu forwards the slave's log messages (tracebacks on failure) only then
        self._call("instantiate", self.slave.instantiate, False, cb, True)
        self._call("setupExperiment", self.slave.setupExperiment, None, start_time)
        for name, value in self.parameters.items():
            self._set_typed(f"set parameter {name}", name, value)
        self._call("enterInitializationMode", self.slave.enterInitializationMode)
        for name, value in self.start.items():
            self._set_typed(f"set start value {name}", name, value)

    def _set_typed(self, what: str, name: str, value: Any) -> None:
        """Set one variable by its declared type."""
        v = self.vars.get(name)
        if v is None:
            raise FmuError(f"{self.name} ({self.path}): {what}: no variable named {name!r}")
        vr = [v.valueReference]
        if v.type == "Real":
            self._call(what, self.slave.setReal, vr, [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self._call(what, self.slave.setInteger, vr, [int(round(float(value)))])
        elif v.type == "Boolean":  # a number (an iterate of the master) is true when it rounds to non-zero
            flag = value.strip().lower() in ("true", "1") if isinstance(value, str) else round(float(value)) != 0
            self._call(what, self.slave.setBoolean, vr, [flag])
        else:
            self._call(what, self.slave.setString, vr, [str(value)])

    def _get_typed(self, name: str) -> Any:
        """One variable's value: a float for numbers (Boolean 1/0), a str for String."""
        v = self.vars[name]
        vr = [v.valueReference]
        if v.type == "Real":
            return float(self._call(f"get {name}", self.slave.getReal, vr)[0])
        if v.type in ("Integer", "Enumeration"):
            return float(self._call(f"get {name}", self.slave.getInteger, vr)[0])
        if v.type == "Boolean":
            return 1.0 if self._call(f"get {name}", self.slave.getBoolean, vr)[0] else 0.0
        return (self._call(f"get {name}", self.slave.getString, vr)[0] or b"").decode()

    def _all_real(self, names: Sequence[str]) -> bool:
        key = tuple(names)
        hit = self._real_only.get(key)
        if hit is None:
            hit = self._real_only[key] = all(self.vars[k].type == "Real" for k in names)
        return hit

    def get_values(self, names: Sequence[str] | None = None) -> list[Any]:
        """Values of any variables by their types (String values as str), for recording."""
        return [self._get_typed(k) for k in (names if names is not None else self.output_names())]

    def get_strings(self, names: Sequence[str]) -> list[str]:
        """The values of String variables ``names``, in one ``fmi2GetString`` call (UTF-8 decoded)."""
        vrs = [self.vars[k].valueReference for k in names]
        raw = self._call("getString " + ", ".join(names), self.slave.getString, vrs)
        return [(b or b"").decode("utf-8", errors="replace") for b in raw]

    def set_strings(self, names: Sequence[str], values: Sequence[str]) -> None:
        """Set String variables ``names`` to ``values`` in one ``fmi2SetString`` call (UTF-8 encoded)."""
        vrs = [self.vars[k].valueReference for k in names]
        self._call("setString " + ", ".join(names), self.slave.setString, vrs, [str(v) for v in values])

    def initialize(self) -> None:
        self._call("exitInitializationMode", self.slave.exitInitializationMode)

    def set_inputs(self, values: Mapping[str, Any]) -> None:
        names = tuple(values)
        if not self._all_real(names):
            for k in names:
                self._set_typed(f"set {k}", k, values[k])
            return
        vrs, arr, n, _ = self._vr_array(names)
        for i, k in enumerate(names):
            arr[i] = values[k]
        self._call("setReal", self.slave.fmi2SetReal, self.slave.component, vrs, n, arr)

    @property
    def input_time(self) -> str:
        """From the FMU's ``coupling`` parameter where it has one (railcosim's track and vehicle); an FMU whose
        inputs are all prescribed ports reads them at t anyway; any other FMU: ``"end"`` (the newest values)."""
        v = self.vars.get("coupling")
        if v is None:
            return "end"
        value = self.parameters.get("coupling", v.start)
        return "end" if value == "iterated" else "start"

    class _Handle(tuple):
        """The names of a list of variables (a tuple of them), with what the hot path needs resolved once:
        whether all are Real, and their value references, value buffer and its numpy view."""

        real: bool
        arrays: tuple

    def _handle(self, names: Sequence[str]) -> _Handle:
        h = self._Handle(names)
        h.real = self._all_real(h)
        h.arrays = self._vr_array(h) if h.real else ()
        return h

    def input_index(self, names: Sequence[str]) -> _Handle:
        """A handle for :meth:`set_input_values` (names resolved once)."""
        return self._handle(names)

    def output_index(self, names: Sequence[str]) -> _Handle:
        """A handle for :meth:`get_output_values` (names resolved once)."""
        return self._handle(names)

    def set_input_values(self, index: Sequence[str], values: np.ndarray) -> None:
        if type(index) is not self._Handle:
            index = self._handle(index)
        if not index.real:
            return self.set_input_array(index, values)
        vrs, arr, n, view = index.arrays
        view[:] = values
        self._raw_call("fmi2SetReal", vrs, n, arr)

    def get_output_values(self, index: Sequence[str]) -> np.ndarray:
        if type(index) is not self._Handle:
            index = self._handle(index)
        if not index.real:
            return self.get_outputs(index)
        vrs, arr, n, view = index.arrays
        self._raw_call("fmi2GetReal", vrs, n, arr)
        return view.copy()

    def set_input_array(self, names: Sequence[str], values: np.ndarray) -> None:
        if not self._all_real(names):
            self.set_inputs(dict(zip(names, values)))
            return
        vrs, arr, n, _ = self._vr_array(names)
        arr[:] = values.tolist()
        self._call("setReal", self.slave.fmi2SetReal, self.slave.component, vrs, n, arr)

    def get_outputs(self, names: Sequence[str] | None = None) -> np.ndarray:
        if names is None:
            names = self.output_names()
        if not self._all_real(names):  # String outputs read as NaN here (see get_values)
            return np.array([v if isinstance(v, float) else np.nan for v in self.get_values(names)])
        vrs, arr, n, _ = self._vr_array(names)
        self._call("getReal", self.slave.fmi2GetReal, self.slave.component, vrs, n, arr)
        return np.frombuffer(arr, dtype=np.float64, count=n).copy()

    def do_step(self, t: float, h: float) -> None:
        """``fmi2DoStep(t, h)``; see the module docstring for what each status does.

        Raises
        ------
        ComponentTerminated
            ``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)`` true: the FMU ends the simulation.
        FmuError
            Any other status above fmi2Warning (an fmi2Discard without terminateSimulation included).
        """
        self._t = t
        mark = self._n_logged
        status = self._raw["fmi2DoStep"](self.slave.component, t, h, 0)
        if status:
            self._hot_status("fmi2DoStep", status, mark, t, h)

    @staticmethod
    def _inquire(getter, kind: int):
        """``fmi2Get…Status(kind)``, or None when the FMU does not answer (any status above fmi2Warning)."""
        try:
            return getter(kind)
        except Exception:  # noqa: BLE001 - an FMU need not support the inquiry
            return None

    def _discarded(self, t: float, h: float, mark: int) -> None:
        """After ``fmi2DoStep`` returned fmi2Discard: raise ComponentTerminated when the FMU asks to end the
        simulation, else FmuError saying that the step could not be completed."""
        logged = self._log_text(mark) if self._logged_since(mark) else ()
        terminated = self._inquire(self.slave.getBooleanStatus, FMI2_TERMINATED)
        last = self._inquire(self.slave.getRealStatus, FMI2_LAST_SUCCESSFUL_TIME)
        last = float(last) if last is not None and np.isfinite(last) else None
        if terminated:
            raise ComponentTerminated(
                f"{self.name} ({Path(self.path).name}) ended the simulation in the step from t = {t:.9g} s "
                f"(fmi2DoStep returned fmi2Discard, fmi2GetBooleanStatus(fmi2Terminated) = true"
                + (f", last successful time {last:.9g} s" if last is not None else "") + ")"
                + (": " + "; ".join(logged) if logged else ""),
                component=self.name, time=t, last_successful_time=last, log=logged)
        self._failed = True
        asked = {None: "does not answer fmi2GetBooleanStatus(fmi2Terminated)", False: "does not ask to end the "
                 "simulation (fmi2GetBooleanStatus(fmi2Terminated) = false)"}[terminated]
        text = logged or self._log_text()
        raise FmuError(f"{self.name} ({self.path}): doStep at t = {t:.9g} s (h = {h:g} s) failed: fmi2DoStep "
                       "returned fmi2Discard (the FMU computed only part of the step"
                       + (f", up to t = {last:.9g} s" if last is not None else "") + f") and {asked}; railcosim's "
                       "masters keep one fixed macro step and cannot redo it shorter: a smaller "
                       "simulation.step_size_s may serve it"
                       + ("\nFMU log:\n" + "\n".join(text) if text else ""),
                       function="fmi2DoStep", status=2, log=text)

    def save_state(self) -> Any:
        if not self.can_save_state:
            raise FmuError(f"{self.name} ({self.path}): the FMU declares canGetAndSetFMUstate=\"false\": it cannot "
                           "be rolled back, so an algorithm that saves and restores states (iterating or "
                           "step-size control) cannot run it; choose a non-iterative algorithm for this system")
        return self._call("getFMUstate", self.slave.getFMUstate)

    def restore_state(self, state: Any) -> None:
        self._call("setFMUstate", self.slave.setFMUstate, state)

    def free_state(self, state: Any) -> None:
        self._call("freeFMUstate", self.slave.freeFMUstate, state)

    def serialize_state(self, state: Any) -> bytes:
        return bytes(self._call("serializeFMUstate", self.slave.serializeFMUstate, state))

    def deserialize_state(self, data: bytes) -> Any:
        return self._call("deSerializeFMUstate", self.slave.deSerializeFMUstate, data)

    def terminate(self) -> None:
        freed_normally = False
        if self.slave is not None:
            # FMI 2.0 §2.1.3: after fmi2Discard or fmi2Error only fmi2Reset or fmi2FreeInstance may follow
            # (pythonfmu's wrapper crashes in fmi2Terminate then), after fmi2Fatal nothing: a failed instance
            # is freed without fmi2Terminate, a fatal one left alone.
            if not self._failed:
                try:
                    self.slave.terminate()
                    freed_normally = True
                except Exception:
                    pass
            if not self._fatal:
                self.slave.freeInstance()
            self.slave = None
            # a binary that may be instantiated once per process gets a fresh copy (a new folder) each time
            freed_normally = freed_normally and not getattr(
                self.md.coSimulation, "canBeInstantiatedOnlyOncePerProcess", False)
        if self._unzip:
            # pythonfmu FMUs share one interpreter: a user's pythonfmu FMU may leave modules in sys.modules
            # that later instances import from this folder, so it is removed at exit (or on a signal), not now;
            # after a normal end (fmi2Terminate and fmi2FreeInstance) the next instance of the file may take it
            if freed_normally:
                _release_extraction(self.path, self._unzip)
            self._unzip = None
