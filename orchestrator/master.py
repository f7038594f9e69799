"""Co-simulation master: a strictly wired :class:`System` and the algorithms that step it.

A :class:`System` holds the components in their *sweep order* and the connections
``source_component.output → destination_component.input``; every distinct source output that feeds a
connection is a *signal*, and the vector of all signal values is the *interface*. A signal is a
**feedback** signal when its source comes at or after one of its destinations in the sweep order (a
Gauss–Seidel sweep consumes it before producing it); otherwise it is a **forward** signal.

Input-time conventions. A component whose ``input_time`` is ``"start"`` (FMI 2.0's convention: the inputs set
before ``doStep(t, h)`` are the values at t; every railcosim component with ``coupling = "predictive"`` and
the wind) reads its inputs from the interface at ``t_n`` in every algorithm: such connections are
*sampled*, never iterated. So are the *prescribed* signals (positions and speeds of a vehicle at its set
speed), whatever the destination. Only connections into ``"end"`` components (the paper's iterated
scheme, or any FMU without a declared convention) take the newest values of a Gauss–Seidel sweep and can be
feedback signals.

Variable types. Every input and output has an FMI 2.0 type (:func:`port_type`: an FMU's declared type, Real
for railcosim's own components). Real, Integer, Enumeration and Boolean signals travel in the numeric interface
(Integer and Enumeration values as whole floats, Boolean as 1/0; the FMU component converts back); **String**
signals travel beside it: after each accepted step the master reads every String output that feeds a
connection (``fmi2GetString``) and before every ``doStep`` it sets the connected String inputs
(``fmi2SetString``) to the values at ``t_n``. String connections are therefore *sampled* in every algorithm,
never iterated nor extrapolated, and an iterating master keeps the values of ``t_n`` through every sweep and
every rollback of a step. A connection joins ports of the same type only (Integer and Enumeration count as
one, both being ``fmi2Integer`` in FMI 2.0); :func:`check_system` refuses any other pair, naming both types.

Master algorithms are strategies behind :class:`MasterAlgorithm`; :class:`Execution` drives one and
calls the observers. Call order (as libcosim's ``algorithm``):

1. :meth:`MasterAlgorithm.setup` (``system``, ``t0``, ``h``): calls every component's ``setup(t0)`` and
   builds the index maps;
2. :meth:`MasterAlgorithm.initialize`: components in sweep order get their inputs (outputs of
   components already initialized, otherwise the start values) and are initialized; returns the
   stats of step 0 (the interface at ``t0``);
3. :meth:`MasterAlgorithm.step` (``n``) for ``n = 0, 1, …``: advances from ``t_n`` to ``t_{n+1}``, with
   ``t_n = t0 + n·h`` computed from the integer step count (never accumulated);
4. :meth:`MasterAlgorithm.terminate`.

Observers (callables ``observer(n, t_n, stats)``) are called by :class:`Execution` after initialization
(``n = 0``) and after every accepted macro step, before the next step starts; so when a step fails
with :class:`CouplingError`, every accepted step has already been observed.

A component may end the simulation (FMI 2.0: ``fmi2DoStep`` returns ``fmi2Discard`` and
``fmi2GetBooleanStatus(fmi2Terminated)`` is true; its driver raises :class:`ComponentTerminated`). The step
it happened in is not accepted; :class:`Execution` keeps the stop in :attr:`Execution.termination` and the
simulation ends at the last accepted communication point ``t_n``, a finished run
(``docs/reference/fmi-stop-semantics.md``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from railcosim.models.component import Component
from railcosim.models.errors import InputError
from railcosim.orchestrator.acceleration import Accelerator, make_accelerator

__all__ = [
    "Connection",
    "Signal",
    "StringLink",
    "port_type",
    "System",
    "check_system",
    "StepStats",
    "CouplingError",
    "ComponentTerminated",
    "MasterAlgorithm",
    "Jacobi",
    "GaussSeidel",
    "GaussSeidelIterative",
    "ALGORITHMS",
    "ALGORITHM_DEFAULTS",
    "make_algorithm",
    "Execution",
    "Recorder",
    "Observer",
]


ALGORITHM_DEFAULTS: dict[str, Any] = {
    "name": "gauss-seidel-iterative",
    "acceleration": "iqn-ils",
    "tolerance": 1e-6,
    "max_iterations": 30,
    "extrapolate": True,
    "residual": "interface",
}
"""The defaults of every master-algorithm option, read by the classes below and by a scenario's
``[algorithm]`` table (:mod:`railcosim.orchestrator.scenario`)."""


# ------------------------------------------------------------------------------------------------
# wiring
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Connection:
    """One connection ``source → destination``, each written ``"component.port"``."""

    source: str
    destination: str

    def __str__(self) -> str:
        return f"{self.source} -> {self.destination}"


@dataclass(frozen=True)
class Signal:
    """A source output that feeds at least one connection.

    Attributes
    ----------
    name
        ``"component.port"`` of the source output.
    component
        Index of the source component in the sweep order.
    port, unit
        Port name and unit of the source output.
    nominal
        The source port's nominal magnitude (in ``unit``), the scale of residuals.
    feedback
        True when a destination that takes the newest values (not sampled at ``t_n``) comes at or before the
        source in the sweep order.
    destinations
        ``"component.port"`` of every input it feeds.
    prescribed
        The source port is prescribed (sampled by every destination, never iterated).
    """

    name: str
    component: int
    port: str
    unit: str
    nominal: float
    feedback: bool
    destinations: tuple[str, ...]
    prescribed: bool = False


@dataclass(frozen=True)
class StringLink:
    """One String connection, passed beside the numeric interface (see the module docstring).

    Attributes
    ----------
    source, destination
        ``"component.port"`` of both ends.
    signal
        Index of the source output in :attr:`System.string_signals` (one value per distinct source).
    """

    source: str
    destination: str
    signal: int


_EXCHANGE_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
                  "String": "String"}
"""FMI 2.0 variable type → the type a connection carries: Enumeration values are ``fmi2Integer`` (FMI 2.0 gets
and sets them with ``fmi2GetInteger``/``fmi2SetInteger``), so an Enumeration and an Integer port may be
connected; no other pair of different types may."""


def _article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"


def port_type(comp: Component, port: str) -> str:
    """The FMI 2.0 type of a component's port: from the component's ``port_types`` mapping (an FMU's declared
    types, :class:`~railcosim.orchestrator.fmu_component.FmuComponent`), ``"Real"`` where it has none (every
    railcosim subsystem). A component with String ports implements ``get_strings(names) -> list[str]`` and
    ``set_strings(names, values)``."""
    return getattr(comp, "port_types", {}).get(port, "Real")


def _split(ref: Any) -> tuple[str, str] | None:
    if not isinstance(ref, str) or "." not in ref:
        return None
    comp, port = ref.split(".", 1)
    if not comp or not port:
        return None
    return comp, port


def _as_connection(item: Any) -> Connection | None:
    if isinstance(item, Connection):
        return item
    if isinstance(item, (tuple, list)) and len(item) == 2:
        return Connection(item[0], item[1])
    return None


def _find_port(comp: Component, name: str):
    for p in comp.ports:
        if p.name == name:
            return p
    return None


def check_system(
    components: Sequence[Component],
    connections: Iterable[Connection | tuple[str, str]],
    start_values: Mapping[str, float] | None = None,
    origin: str = "system",
) -> list[str]:
    """Return every wiring problem (an empty list when the system is valid).

    Each problem reads ``"<origin>: <key>: <what was expected>"``. Checked: component names unique and
    free of dots; each connection's source is an existing *output* and its destination an existing
    *input*; both ends of the same FMI type (:data:`_EXCHANGE_TYPE`: Real, Integer or Enumeration, Boolean,
    String; no conversions, as libcosim, which connects each type only to its own); units of both ends equal;
    no input connected twice; start values name existing inputs and are finite numbers (a string for a
    String input); every input connected or given a start value; source nominal magnitudes finite and
    positive. Unused outputs are allowed (see :meth:`System.unused_outputs`).
    """
    problems: list[str] = []
    start_values = dict(start_values or {})
    by_name: dict[str, Component] = {}
    for i, comp in enumerate(components):
        name = getattr(comp, "name", None)
        key = f"components[{i}]"
        if not isinstance(name, str) or not name or "." in name:
            problems.append(f"{origin}: {key}: a non-empty component name without '.', got {name!r}")
            continue
        if name in by_name:
            problems.append(f"{origin}: {key}: a unique component name, {name!r} is used twice")
            continue
        by_name[name] = comp

    def resolve(ref: Any, key: str, causality: str):
        parts = _split(ref)
        if parts is None:
            problems.append(f"{origin}: {key}: 'component.port', got {ref!r}")
            return None
        comp_name, port_name = parts
        comp = by_name.get(comp_name)
        if comp is None:
            problems.append(f"{origin}: {key}: a known component (one of {sorted(by_name)}), got {comp_name!r}")
            return None
        port = _find_port(comp, port_name)
        if port is None:
            names = [p.name for p in comp.ports if p.causality == causality]
            problems.append(f"{origin}: {key}: an {causality} of {comp_name!r} (one of {names}), got {port_name!r}")
            return None
        if port.causality != causality:
            problems.append(f"{origin}: {key}: an {causality} port, {ref!r} is an {port.causality}")
            return None
        return port

    connected: dict[str, int] = {}
    for i, item in enumerate(connections):
        conn = _as_connection(item)
        key = f"connections[{i}]"
        if conn is None:
            problems.append(f"{origin}: {key}: a (source, destination) pair, got {item!r}")
            continue
        src = resolve(conn.source, f"{key}.source", "output")
        dst = resolve(conn.destination, f"{key}.destination", "input")
        if src is not None:
            nom = float(src.nominal)
            if not (math.isfinite(nom) and nom > 0.0):
                problems.append(
                    f"{origin}: {key}.source: a port with a finite positive nominal, "
                    f"{conn.source!r} has {src.nominal!r}"
                )
        if dst is not None:
            if conn.destination in connected:
                problems.append(
                    f"{origin}: {key}.destination: an input connected once, {conn.destination!r} is "
                    f"already fed by connections[{connected[conn.destination]}]"
                )
            else:
                connected[conn.destination] = i
        if src is not None and dst is not None:
            ts = port_type(by_name[_split(conn.source)[0]], src.name)
            td = port_type(by_name[_split(conn.destination)[0]], dst.name)
            if _EXCHANGE_TYPE.get(ts, ts) != _EXCHANGE_TYPE.get(td, td):
                problems.append(
                    f"{origin}: {key}: the same variable type at both ends (railcosim converts no types), "
                    f"{conn.source!r} is {_article(ts)} {ts} output and {conn.destination!r} {_article(td)} {td} input"
                )
                continue
        if src is not None and dst is not None and src.unit != dst.unit:
            problems.append(
                f"{origin}: {key}: equal units at both ends, {conn.source!r} is in {src.unit!r} and "
                f"{conn.destination!r} in {dst.unit!r}"
            )

    for ref, value in start_values.items():
        key = f"start_values.{ref!r}"
        port = resolve(ref, key, "input")
        if port is None:
            continue
        if port_type(by_name[_split(ref)[0]], port.name) == "String":
            if not isinstance(value, str):
                problems.append(f"{origin}: {key}: a string (a String input), got {value!r}")
            continue
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not math.isfinite(v):
            problems.append(f"{origin}: {key}: a finite number, got {value!r}")

    for name, comp in by_name.items():
        for p in comp.ports:
            ref = f"{name}.{p.name}"
            if p.causality == "input" and ref not in connected and ref not in start_values \
                    and getattr(p, "required", True):
                problems.append(f"{origin}: {ref}: a connection or a start value for this input")
    return problems


class System:
    """Components in sweep order, connections and start values, checked strictly.

    Parameters
    ----------
    components
        The components, in the order a Gauss–Seidel sweep visits them.
    connections
        :class:`Connection` objects or ``(source, destination)`` pairs of ``"component.port"``.
    start_values
        ``{"component.port": value}`` for inputs (in the port's unit; a ``str`` for a String input). An
        unconnected input keeps it throughout; a connected input uses it only at initialization when its
        source has not been initialized yet (otherwise the port's ``start`` is used). An input without
        one must be connected unless its port is not ``required`` (it keeps the component's own start).
    origin
        Name of the file or object the system came from, for error messages.

    Raises
    ------
    InputError
        With every problem :func:`check_system` finds.
    """

    def __init__(
        self,
        components: Sequence[Component],
        connections: Iterable[Connection | tuple[str, str]],
        start_values: Mapping[str, float] | None = None,
        *,
        origin: str = "system",
    ):
        components = tuple(components)
        connections = tuple(connections)
        start_values = dict(start_values or {})
        problems = check_system(components, connections, start_values, origin)
        if problems:
            raise InputError(problems)
        self.origin = origin
        self.components: tuple[Component, ...] = components
        self.connections: tuple[Connection, ...] = tuple(_as_connection(c) for c in connections)
        self.start_values: dict[str, float | str] = {k: (v if isinstance(v, str) else float(v))
                                                     for k, v in start_values.items()}
        self._build()

    # -- structure ---------------------------------------------------------------------------------
    def _build(self) -> None:
        index = {c.name: i for i, c in enumerate(self.components)}
        n = len(self.components)

        def is_string(ref: str) -> bool:
            comp_name, port = _split(ref)
            return port_type(self.components[index[comp_name]], port) == "String"

        # String connections: beside the numeric interface, one value per distinct source output
        string_conns = [c for c in self.connections if is_string(c.source)]
        str_signals = list(dict.fromkeys(c.source for c in string_conns))
        self.string_signals: tuple[str, ...] = tuple(str_signals)
        self.string_links: tuple[StringLink, ...] = tuple(
            StringLink(c.source, c.destination, str_signals.index(c.source)) for c in string_conns)
        s_in: list[list[tuple[str, int]]] = [[] for _ in range(n)]
        s_out: list[list[tuple[str, int]]] = [[] for _ in range(n)]
        for link in self.string_links:
            comp_name, port = _split(link.destination)
            s_in[index[comp_name]].append((port, link.signal))
        for k, ref in enumerate(str_signals):
            comp_name, port = _split(ref)
            s_out[index[comp_name]].append((port, k))
        self.string_inputs: tuple[tuple[tuple[str, int], ...], ...] = tuple(tuple(x) for x in s_in)
        """Per component: ``(input port, index in string_signals)`` of its connected String inputs."""
        self.string_outputs: tuple[tuple[tuple[str, int], ...], ...] = tuple(tuple(x) for x in s_out)
        """Per component: ``(output port, index in string_signals)`` of its String outputs that feed a connection."""

        dests: dict[str, list[str]] = {}
        numeric = tuple(c for c in self.connections if not is_string(c.source))
        for conn in numeric:
            dests.setdefault(conn.source, []).append(conn.destination)
        # signals in sweep order of their source, then in the source's port order
        signals: list[Signal] = []
        for i, comp in enumerate(self.components):
            for p in comp.ports:
                ref = f"{comp.name}.{p.name}"
                if p.causality != "output" or ref not in dests:
                    continue
                d = tuple(dests[ref])
                pre = bool(getattr(p, "prescribed", False))
                fb = any(index[_split(x)[0]] <= i and not self._sampled(pre, self.components[index[_split(x)[0]]])
                         for x in d)
                signals.append(Signal(ref, i, p.name, p.unit, float(p.nominal), fb, d, pre))
        self.signals: tuple[Signal, ...] = tuple(signals)
        sig_index = {s.name: k for k, s in enumerate(signals)}
        self.signal_index: dict[str, int] = sig_index

        in_names: list[list[str]] = [[] for _ in range(n)]
        in_index: list[list[int]] = [[] for _ in range(n)]
        fixed: list[dict[str, float | str]] = [{} for _ in range(n)]
        connected = {conn.destination for conn in self.connections}
        for conn in numeric:
            comp_name, port = _split(conn.destination)
            i = index[comp_name]
            in_names[i].append(port)
            in_index[i].append(sig_index[conn.source])
        for ref, v in self.start_values.items():
            if ref not in connected:
                comp_name, port = _split(ref)
                fixed[index[comp_name]][port] = v
        self.input_names: tuple[tuple[str, ...], ...] = tuple(tuple(x) for x in in_names)
        self.input_sampled: tuple[np.ndarray, ...] = tuple(
            np.array([self._sampled(signals[k_].prescribed, self.components[i]) for k_ in in_index[i]], dtype=bool)
            for i in range(n))
        self.input_index: tuple[np.ndarray, ...] = tuple(np.asarray(x, dtype=np.intp) for x in in_index)
        self.fixed_inputs: tuple[dict[str, float | str], ...] = tuple(fixed)
        self.output_names: tuple[tuple[str, ...], ...] = tuple(
            tuple(s.port for s in signals if s.component == i) for i in range(n)
        )
        self.output_index: tuple[np.ndarray, ...] = tuple(
            np.asarray([k for k, s in enumerate(signals) if s.component == i], dtype=np.intp) for i in range(n)
        )
        self.scale: np.ndarray = np.array([s.nominal for s in signals], dtype=float)
        self.feedback_index: np.ndarray = np.asarray([k for k, s in enumerate(signals) if s.feedback], dtype=np.intp)

    @staticmethod
    def _sampled(prescribed: bool, destination: Component) -> bool:
        """Whether ``destination`` reads a signal at ``t_n`` (its input-time convention, or a prescribed signal)."""
        return bool(prescribed) or getattr(destination, "input_time", "end") == "start"

    @property
    def signal_names(self) -> list[str]:
        """``"component.port"`` of every signal, in interface order."""
        return [s.name for s in self.signals]

    def component(self, name: str) -> Component:
        """The component called ``name``."""
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)

    def unused_outputs(self) -> list[str]:
        """Outputs (``"component.port"``) that feed no connection."""
        return [
            f"{c.name}.{p.name}"
            for c in self.components
            for p in c.ports
            if p.causality == "output" and f"{c.name}.{p.name}" not in self.signal_index
            and f"{c.name}.{p.name}" not in self.string_signals
        ]

    def connection_table(self) -> str:
        """A printable table of the connections, the fixed inputs and the unused outputs."""
        index = {c.name: i for i, c in enumerate(self.components)}
        rows = [("#", "source", "type", "unit", "destination", "kind", "nominal")]
        for k, conn in enumerate(self.connections):
            comp_name, port = _split(conn.source)
            ftype = port_type(self.components[index[comp_name]], port)
            if conn.source not in self.signal_index:  # a String connection: read at t_n, beside the interface
                rows.append((str(k), conn.source, ftype, "-", conn.destination, "sampled", "-"))
                continue
            sig = self.signals[self.signal_index[conn.source]]
            dest = self.components[index[_split(conn.destination)[0]]]
            if self._sampled(sig.prescribed, dest):
                kind = "sampled"  # read at t_n (start-of-step convention or a prescribed signal)
            else:
                kind = "feedback" if index[dest.name] <= sig.component else "forward"
            rows.append((str(k), conn.source, ftype, sig.unit, conn.destination, kind, f"{sig.nominal:g}"))
        widths = [max(len(r[j]) for r in rows) for j in range(len(rows[0]))]
        lines = [f"System {self.origin!r}: components in sweep order: " + ", ".join(c.name for c in self.components)]
        for j, r in enumerate(rows):
            lines.append("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip())
            if j == 0:
                lines.append("  ".join("-" * w for w in widths))
        fixed = [(f"{c.name}.{p}", v) for c, f in zip(self.components, self.fixed_inputs) for p, v in f.items()]
        if fixed:
            lines.append("fixed inputs (start values, unconnected):")
            lines.extend(f"  {ref} = {_show(v)}" for ref, v in fixed)
        fed = {conn.destination for conn in self.connections} | set(self.start_values)
        kept = [f"{c.name}.{p.name} = {_show(getattr(c, 'string_starts', {}).get(p.name, p.start))}"
                for c in self.components for p in c.ports
                if p.causality == "input" and f"{c.name}.{p.name}" not in fed]
        if kept:
            lines.append("unconnected inputs keeping their own start value: " + ", ".join(kept))
        unused = self.unused_outputs()
        if unused:
            lines.append("unused outputs: " + ", ".join(unused))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.connection_table()


def _show(value: float | str) -> str:
    """A start value as the connection table prints it: numbers with ``g``, strings quoted."""
    return repr(value) if isinstance(value, str) else f"{value:g}"


# ------------------------------------------------------------------------------------------------
# results, errors, observers
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepStats:
    """Coupling statistics of one accepted macro step (or of the initialization, ``step == 0``).

    Attributes
    ----------
    step
        Index ``n`` of the state reached.
    time
        ``t_n = t0 + n·h`` in s.
    iterations
        Sweeps performed in this step (0 for the initialization).
    residual
        Relative interface residual of the last sweep (see :class:`GaussSeidelIterative`; for the
        non-iterative schemes the same formula measures the change of the interface the step
        caused, i.e. the defect of the extrapolated inputs). NaN for the initialization.
    residual_history
        Relative residual of every sweep of the step.
    interface
        Copy of the signal values at ``t_n`` (interface order, each in its port's unit).
    strings
        Values at ``t_n`` of the String signals (:attr:`System.string_signals` order).
    """

    step: int
    time: float
    iterations: int
    residual: float
    residual_history: tuple[float, ...] = ()
    interface: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    strings: tuple[str, ...] = ()


Observer = Callable[[int, float, StepStats], None]
"""An observer: called as ``observer(n, t_n, stats)`` after each accepted step (and after init, n=0)."""


class CouplingError(RuntimeError):
    """A macro step failed: the interface did not converge, or a value became non-finite.

    Attributes
    ----------
    step
        Index of the failed macro step (it would have reached ``t_step``); the last accepted step is
        ``step − 1``.
    time
        Start time of the failed step, ``t_{step−1}``, in s.
    reason
        ``"nonconvergence"`` or ``"nonfinite"``.
    component
        Name of the component that produced the non-finite value (None for non-convergence).
    signal
        The non-finite signal, or for non-convergence the interface signal with the largest scaled
        residual (``"component.port"``).
    residual_history
        Relative residuals of the sweeps of the failed step.
    """

    def __init__(
        self,
        message: str,
        *,
        step: int,
        time: float,
        reason: str,
        component: str | None = None,
        signal: str | None = None,
        residual_history: Sequence[float] = (),
    ):
        super().__init__(message)
        self.step = step
        self.time = time
        self.reason = reason
        self.component = component
        self.signal = signal
        self.residual_history = tuple(residual_history)


class ComponentTerminated(Exception):
    """A component ended the simulation during a macro step (FMI 2.0 §4.2.3: ``fmi2DoStep`` returned
    ``fmi2Discard`` and ``fmi2GetBooleanStatus(fmi2Terminated)`` is true). Not an error: the run ends, as a
    finished run, at the last communication point every component reached (the start of that step).

    Attributes
    ----------
    component
        Name of the component.
    time
        Start of the step it ended the simulation in (s): where the results end.
    last_successful_time
        ``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` of the FMU (s), None when it does not tell.
    log
        The messages the FMU logged during that ``fmi2DoStep``.
    step
        Index of the step that was not accepted (set by :class:`Execution`; the last accepted is ``step − 1``).
    """

    def __init__(self, message: str, *, component: str, time: float, last_successful_time: float | None = None,
                 log: Sequence[str] = ()):
        super().__init__(message)
        self.component = component
        self.time = float(time)
        self.last_successful_time = last_successful_time
        self.log = tuple(log)
        self.step: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """What ``summary.json`` states of the stop: component, ``time_s`` (the results' end), ``step``,
        ``fmu_last_successful_time_s``, ``reason`` and ``message`` (the FMU's log of the call)."""
        return {"component": self.component, "time_s": self.time, "step": self.step,
                "fmu_last_successful_time_s": self.last_successful_time,
                "reason": "fmi2DoStep returned fmi2Discard with fmi2GetBooleanStatus(fmi2Terminated) = true",
                "message": "\n".join(self.log)}


class Recorder:
    """An observer that keeps the per-step coupling statistics (and optionally the interface).

    Parameters
    ----------
    interface
        Also keep a copy of the interface vector of every observed step.
    """

    def __init__(self, interface: bool = False):
        self.keep_interface = interface
        self.steps: list[int] = []
        self.times: list[float] = []
        self.iterations: list[int] = []
        self.residuals: list[float] = []
        self.interfaces: list[np.ndarray] = []

    def __call__(self, n: int, t: float, stats: StepStats) -> None:
        self.steps.append(n)
        self.times.append(t)
        self.iterations.append(stats.iterations)
        self.residuals.append(stats.residual)
        if self.keep_interface:
            self.interfaces.append(stats.interface)

    def mean_iterations(self) -> float:
        """Mean sweeps per macro step over the observed steps (the initialization excluded)."""
        its = [k for n, k in zip(self.steps, self.iterations) if n > 0]
        return float(np.mean(its)) if its else math.nan


# ------------------------------------------------------------------------------------------------
# algorithms
# ------------------------------------------------------------------------------------------------
class MasterAlgorithm(ABC):
    """A master algorithm; see the module docstring for the call order.

    Parameters
    ----------
    extrapolate
        Predict the end-of-step value of every signal a component consumes before it is produced
        (all signals for Jacobi, the feedback signals otherwise) by linear extrapolation,
        ``2·u_n − u_{n−1}`` (constant ``u_0`` in the first step), instead of holding ``u_n``. Integer,
        Enumeration and Boolean signals are held, never extrapolated: they are discrete (an FMU changes them
        at events only), and a Boolean extrapolated from 1 to 0 would read −1.
    """

    name: str = "algorithm"

    def __init__(self, extrapolate: bool = ALGORITHM_DEFAULTS["extrapolate"]) -> None:
        self.system: System | None = None
        self.t0 = 0.0
        self.h = math.nan
        self.u = np.empty(0)
        self.extrapolate = bool(extrapolate)
        self._u_prev: np.ndarray | None = None
        self._fast = None  # the compiled sweep over FMUs (setup)
        self.observed: dict[str, tuple[str, ...]] = {}
        """``{component name: output ports}`` read with the component's connected outputs in the same call
        (one ``fmi2GetReal`` per component and step), for an observer to take from :meth:`last_outputs`
        instead of reading them again; set before :meth:`setup` (:class:`Execution`'s ``observe``)."""

    # -- life cycle --------------------------------------------------------------------------------
    def setup(self, system: System, t0: float, h: float) -> None:
        """Attach the system, set the time grid ``t_n = t0 + n·h`` (s) and set up every component."""
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"step size h must be finite and positive, got {h!r}")
        if not math.isfinite(t0):
            raise ValueError(f"start time t0 must be finite, got {t0!r}")
        self.system = system
        self.t0 = float(t0)
        self.h = float(h)
        s = system.scale
        self._inv_scale = 1.0 / s
        self._inv_scale_fb = 1.0 / s[system.feedback_index]
        self._coupled_index = np.flatnonzero([not sig.prescribed for sig in system.signals])
        self._discrete_index = np.flatnonzero([port_type(system.components[sig.component], sig.port) != "Real"
                                               for sig in system.signals])
        for comp in system.components:
            comp.setup(self.t0)
        # ports resolved once: index handles of every component's connected inputs and read outputs
        self._in_handle = [c.input_index(list(n)) if n and hasattr(c, "input_index") else None
                           for c, n in zip(system.components, system.input_names)]
        # read per component: its connected outputs, then the observed ones no connection reads
        self._read_names = [n + tuple(p for p in dict.fromkeys(self.observed.get(c.name, ()))
                                      if p not in n and port_type(c, p) == "Real")
                            for c, n in zip(system.components, system.output_names)]
        self._out_handle = [c.output_index(list(n)) if n and hasattr(c, "output_index") else None
                            for c, n in zip(system.components, self._read_names)]
        self._last = [np.full(len(n), np.nan) for n in self._read_names]
        self._position = {c.name: i for i, c in enumerate(system.components)}
        self._n_connected = [len(n) for n in system.output_names]
        # per component: 0 if none of its inputs is sampled at t_n, 1 if all are, 2 if some are
        self._sampled_kind = [0 if not m.any() else 1 if m.all() else 2 for m in system.input_sampled]
        self._all_sampled = [bool(m.size) and bool(m.all()) for m in system.input_sampled]
        self.u = np.zeros(len(system.signals))
        # String signals: the accepted values at t_n, and those the current step's sweep has read
        self.strings: list[str] = [""] * len(system.string_signals)
        self._strings_new: list[str] = list(self.strings)
        from railcosim.orchestrator import fast_sweep

        self._fast = fast_sweep.build(self)  # the sweep over FMUs in one compiled call, where it applies

    initialization_order: Sequence[str] | None = None
    """Component names in the order they are initialized (default: the sweep order). A component reads
    the outputs of the components initialized before it and the start values for the others; the
    vehicle–track system initializes the track first, from the static wheel loads, so that the vehicle's
    static equilibrium sees the rail's static deflection and irregularities."""

    def initialize(self) -> StepStats:
        """Initialize the components in ``initialization_order``; return the stats of step 0 (state at ``t0``)."""
        sys_ = self.system
        u = self.u
        names = [c.name for c in sys_.components]
        order = list(self.initialization_order or names)
        if sorted(order) != sorted(names):
            raise InputError(f"<algorithm>: initialization_order: a permutation of {names}, got {order}")
        done: set[int] = set()
        source_of = [names.index(_split(ref)[0]) for ref in sys_.string_signals]
        for i in (names.index(n) for n in order):
            comp = sys_.components[i]
            values: dict[str, float | str] = dict(sys_.fixed_inputs[i])
            for port, k in zip(sys_.input_names[i], sys_.input_index[i]):
                sig = sys_.signals[k]
                if sig.component in done:
                    values[port] = float(u[k])
                else:
                    ref = f"{comp.name}.{port}"
                    values[port] = sys_.start_values.get(ref, comp.port(port).start)
            # String inputs: the source's value once it is initialized, else the system's start value if
            # there is one, else the component's own start
            strings = {p: v for p, v in values.items() if isinstance(v, str)}
            for p, k in sys_.string_inputs[i]:
                v = self._strings_new[k] if source_of[k] in done else sys_.start_values.get(f"{comp.name}.{p}")
                if v is not None:
                    strings[p] = v
            numbers = {p: v for p, v in values.items() if not isinstance(v, str)}
            if numbers:
                comp.set_inputs(numbers)
            if strings:
                comp.set_strings(list(strings), list(strings.values()))
            comp.initialize()
            self._read_outputs(i, u, 0, self.t0)
            done.add(i)
        self._u_prev = None
        self.strings = list(self._strings_new)
        return StepStats(0, self.t0, 0, math.nan, (), u.copy(), tuple(self.strings))

    @abstractmethod
    def step(self, n: int) -> StepStats:
        """Advance from ``t_n`` to ``t_{n+1}``; return the stats of step ``n + 1``.

        Raises
        ------
        CouplingError
            The step failed; the components are left at ``t_n`` when the algorithm can roll back.
        """

    def terminate(self) -> None:
        """Terminate every component."""
        for comp in self.system.components:
            comp.terminate()

    def time(self, n: int) -> float:
        """``t_n = t0 + n·h`` in s."""
        return self.t0 + n * self.h

    # -- helpers -----------------------------------------------------------------------------------
    def _predict(self, index: np.ndarray | None) -> np.ndarray:
        """Copy of ``u_n`` with the entries ``index`` (all if None) predicted for ``t_{n+1}``."""
        u = self.u.copy()
        if self.extrapolate and self._u_prev is not None:
            if index is None:
                u = 2.0 * self.u - self._u_prev
            else:
                u[index] = 2.0 * self.u[index] - self._u_prev[index]
            if self._discrete_index.size:
                u[self._discrete_index] = self.u[self._discrete_index]
        return u

    def _accept(self, u: np.ndarray) -> None:
        self._u_prev = self.u
        self.u = u
        if self.strings:
            self.strings = list(self._strings_new)

    def _stats(self, n: int, sweeps: int, residual: float, history: Sequence[float], u: np.ndarray) -> StepStats:
        """The stats of the accepted step reaching ``t_n``."""
        return StepStats(n, self.time(n), sweeps, residual, tuple(history), u.copy(), tuple(self.strings))

    def last_outputs(self, name: str) -> tuple[tuple[str, ...], np.ndarray]:
        """The output ports of component ``name`` the algorithm reads (connected, then :attr:`observed`) and
        their values as last read: after an accepted step, the component's outputs at its end (a component
        a step did not advance keeps those it had). Read-only; NaN before the component is initialized."""
        i = self._position[name]
        return self._read_names[i], self._last[i]

    def _read_outputs(self, i: int, u: np.ndarray, step: int, t: float) -> None:
        sys_ = self.system
        outs = sys_.string_outputs[i]
        if outs:  # kept aside until the step is accepted: the step's sweeps all read the values of t_n
            comp = sys_.components[i]
            for (_, k), v in zip(outs, comp.get_strings([p for p, _ in outs])):
                self._strings_new[k] = v
        names = self._read_names[i]
        if not names:
            return
        handle = self._out_handle[i]
        comp = sys_.components[i]
        y_all = comp.get_output_values(handle) if handle is not None else np.asarray(comp.get_outputs(names), float)
        self._last[i] = y_all
        y = self._check_finite(i, y_all, step, t)
        u[sys_.output_index[i]] = y

    def _check_finite(self, i: int, y_all: np.ndarray, step: int, t: float) -> np.ndarray:
        """The connected outputs of component ``i`` among the values read ``y_all``; CouplingError if one is not
        finite."""
        sys_ = self.system
        m = self._n_connected[i]
        y = y_all if m == y_all.size else y_all[:m]
        # a finite sum means finite values (one reduction); an infinite or NaN one is looked at value by value
        if not math.isfinite(y.sum()) and not np.isfinite(y).all():
            bad = [f"{sys_.components[i].name}.{p}" for p, v in zip(self._read_names[i], y) if not np.isfinite(v)]
            raise CouplingError(
                f"non-finite output {', '.join(bad)} from component {sys_.components[i].name!r} "
                f"in step {step} (t = {t:.9g} s)",
                step=step,
                time=t,
                reason="nonfinite",
                component=sys_.components[i].name,
                signal=bad[0],
            )
        return y

    def _set_inputs(self, i: int, u: np.ndarray, u_start: np.ndarray | None = None) -> None:
        """Give component ``i`` its inputs: the newest values in ``u``, its sampled ones from ``u_start``."""
        sys_ = self.system
        ins = sys_.string_inputs[i]
        if ins:  # String inputs: the values at t_n, whatever the algorithm (sampled)
            sys_.components[i].set_strings([p for p, _ in ins], [self.strings[k] for _, k in ins])
        names = sys_.input_names[i]
        if not names:
            return
        idx = sys_.input_index[i]
        kind = self._sampled_kind[i] if u_start is not None else 0
        if kind == 0:
            vals = u[idx]
        elif kind == 1:
            vals = u_start[idx]
        else:
            vals = np.where(sys_.input_sampled[i], u_start[idx], u[idx])
        handle = self._in_handle[i]
        if handle is not None:
            sys_.components[i].set_input_values(handle, vals)
        else:
            sys_.components[i].set_inputs(dict(zip(names, vals.tolist())))

    def _sweep(self, u: np.ndarray, t: float, step: int, u_start: np.ndarray | None = None,
               skip: Sequence[int] = ()) -> None:
        """One Gauss–Seidel sweep in place: each component uses the newest values in ``u``, except its sampled
        inputs, which it reads from ``u_start`` (the interface at ``t_n``); components in ``skip`` are not
        stepped (their outputs in ``u`` stand). Over FMUs, one compiled call where it applies
        (:mod:`railcosim.orchestrator.fast_sweep`: the same calls and values)."""
        if self._fast is not None and not skip:
            return self._fast.run(t, self.h, u, u_start, u, step)
        for i, comp in enumerate(self.system.components):
            if i in skip:
                continue
            self._set_inputs(i, u, u_start)
            comp.do_step(t, self.h)
            self._read_outputs(i, u, step, t)

    def _relative_residual(self, r: np.ndarray, u: np.ndarray, index: np.ndarray | None = None) -> float:
        """RMS over the signals ``index`` (default: every signal not prescribed) of the residual ``r`` in units
        of each signal's nominal magnitude: ``sqrt(mean((r_i / s_i)²))``. Normalised per signal, it does not
        change with the size of the interface values (an axle position growing along the track)."""
        idx = self._coupled_index if index is None else index
        if idx.size == 0:
            return 0.0
        a = r[idx] * self._inv_scale[idx]
        return float(math.sqrt((a @ a) / idx.size))


class Jacobi(MasterAlgorithm):
    """Non-iterative Jacobi coupling: every component steps on the outputs of ``t_n``.

    The components are stepped one after another, but each sees only the interface of ``t_n`` (held
    constant over the step, or linearly extrapolated with ``extrapolate=True``), so the result is that
    of a parallel step. First-order coupling error with constant inputs.
    """

    name = "jacobi"

    def step(self, n: int) -> StepStats:
        t = self.time(n)
        u_old = self._predict(None)
        u_new = u_old.copy()
        if self._fast is not None:
            self._fast.run(t, self.h, u_old, self.u, u_new, n + 1)
        else:
            for i, comp in enumerate(self.system.components):
                self._set_inputs(i, u_old, self.u)  # sampled inputs: the values at t_n, never extrapolated
                comp.do_step(t, self.h)
                self._read_outputs(i, u_new, n + 1, t)
        res = self._relative_residual(u_new - u_old, u_new)
        self._accept(u_new)
        return self._stats(n + 1, 1, res, (res,), u_new)


class GaussSeidel(MasterAlgorithm):
    """Non-iterative Gauss–Seidel coupling: one sweep in the sweep order, each using the newest outputs.

    Feedback signals are held at their ``t_n`` values over the step (first-order coupling error), or
    linearly extrapolated with ``extrapolate=True``.
    """

    name = "gauss-seidel"

    def step(self, n: int) -> StepStats:
        t = self.time(n)
        u = self._predict(self.system.feedback_index)
        before = u.copy()
        self._sweep(u, t, n + 1, self.u)
        res = self._relative_residual(u - before, u)
        self._accept(u)
        return self._stats(n + 1, 1, res, (res,), u)


class GaussSeidelIterative(MasterAlgorithm):
    """Iterated Gauss–Seidel with rollback and an accelerated fixed point on the feedback signals.

    Per macro step: save every component's state; with the feedback signals set to the iterate
    ``x_k`` (``x_0`` = their values at ``t_n``, or extrapolated), sweep; if not converged, restore
    every state, let the accelerator propose ``x_{k+1}`` from ``x_k`` and the sweep's ``x̃_k = H(x_k)``, and sweep again.
    On convergence the states left by the last sweep are accepted (no extra restore) and the
    interface is the last sweep's output. Every saved state is freed, whatever happens.

    Residual of sweep ``k``: with ``u⁻`` the interface the sweep started from (feedback entries ``x_k``,
    forward entries the previous sweep's outputs, or the values at ``t_n`` for ``k = 0``), ``ũ`` the interface
    after the sweep and ``s`` the signals' nominal magnitudes, over a set I of signals,

    ρ_k = sqrt( mean over i in I of ((ũ_i − u⁻_i) / s_i)² )

    (normalised per signal: the RMS residual in units of each signal's nominal magnitude). The step converges
    when ``ρ_k ≤ tolerance``. With ``residual="interface"`` I holds every signal that is not prescribed; with
    ``residual="feedback"`` only the feedback signals (the fixed-point residual ``x̃_k − x_k``): the forward
    signals are functions of the feedback iterate, so their error is bounded by it, and this saves the sweep
    that only confirms that an accelerated update did not move them. A system without feedback signals (every
    connection sampled, as with the predictive wheel–rail coupling) is exact after one sweep (reported with
    residual 0). Components whose inputs are all sampled are stepped once per macro step and not restored
    between sweeps (their inputs do not change).

    Parameters
    ----------
    tolerance
        Bound on the relative residual (dimensionless).
    max_iterations
        Maximum sweeps per macro step; exceeding it raises :class:`CouplingError`, after restoring the
        components to ``t_n``.
    acceleration
        ``"none"``, ``"aitken"``, ``"iqn-ils"`` or an :class:`Accelerator` instance.
    acceleration_options
        Keyword options for the accelerator when given by name.
    extrapolate
        Start from linearly extrapolated feedback signals (see :class:`MasterAlgorithm`).
    residual
        ``"interface"`` (all signals, the default) or ``"feedback"`` (fixed-point residual only).
    """

    name = "gauss-seidel-iterative"

    def __init__(
        self,
        tolerance: float = ALGORITHM_DEFAULTS["tolerance"],
        max_iterations: int = ALGORITHM_DEFAULTS["max_iterations"],
        acceleration: str | Accelerator = ALGORITHM_DEFAULTS["acceleration"],
        acceleration_options: Mapping[str, Any] | None = None,
        extrapolate: bool = ALGORITHM_DEFAULTS["extrapolate"],
        residual: str = ALGORITHM_DEFAULTS["residual"],
    ):
        super().__init__(extrapolate)
        if residual not in ("interface", "feedback"):
            raise ValueError(f"residual must be 'interface' or 'feedback', got {residual!r}")
        self.residual = residual
        if not (math.isfinite(tolerance) and tolerance > 0.0):
            raise ValueError(f"tolerance must be finite and positive, got {tolerance!r}")
        if int(max_iterations) < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations!r}")
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        if isinstance(acceleration, Accelerator):
            self.accelerator = acceleration
        else:
            self.accelerator = make_accelerator(acceleration, **dict(acceleration_options or {}))
        self.total_iterations = 0

    def setup(self, system: System, t0: float, h: float) -> None:
        if system.feedback_index.size:
            cannot = [c.name for c in system.components if getattr(c, "can_save_state", True) is False]
            if cannot:
                raise InputError(f"{system.origin}: algorithm.name: {self.name!r} iterates with rollback, but "
                                 f"{', '.join(cannot)} cannot save its state (canGetAndSetFMUstate=\"false\"): "
                                 f"use jacobi or gauss-seidel")
        super().setup(system, t0, h)
        self.accelerator.setup(len(system.feedback_index))
        # the residual's signals: the fixed-point residual alone ("feedback") or every coupled signal
        self._residual_index = (system.feedback_index if self.residual == "feedback" else self._coupled_index)
        # components that read nothing but sampled inputs produce the same outputs in every sweep of a step:
        # stepped once per macro step, never restored within it
        self._once = tuple(i for i, flag in enumerate(self._all_sampled) if flag)

    def step(self, n: int) -> StepStats:
        sys_ = self.system
        comps = sys_.components
        fb = sys_.feedback_index
        t = self.time(n)
        u_start = self.u
        if fb.size == 0:
            u = u_start.copy()
            self._sweep(u, t, n + 1, u_start)
            self.total_iterations += 1
            self._accept(u)
            return self._stats(n + 1, 1, 0.0, (0.0,), u)

        inv_fb = self._inv_scale_fb
        scale_fb = sys_.scale[fb]
        acc = self.accelerator
        history: list[float] = []
        states: list[Any] = []
        try:
            for comp in comps:
                states.append(comp.save_state())
            sweeps = 0
            for attempt in range(2):
                # A step that does not converge is tried once more from t_n with the accelerator's memory
                # of earlier steps dropped: secant information from before a change of contact regime
                # (flange contact, lift-off) can mislead it.
                once: Sequence[int] = ()
                if attempt:
                    acc.reset()
                    for comp, st in zip(comps, states):
                        comp.restore_state(st)
                acc.start_step()
                prev = self._predict(fb)
                x = prev[fb].copy()
                for k in range(self.max_iterations):
                    if k > 0:
                        once = self._once
                        for i, (comp, st) in enumerate(zip(comps, states)):
                            if i not in once:
                                comp.restore_state(st)
                    u = prev.copy()
                    u[fb] = x
                    before = u.copy()
                    self._sweep(u, t, n + 1, u_start, once)
                    self.total_iterations += 1
                    sweeps += 1
                    r = u - before
                    res = self._relative_residual(r, u, self._residual_index)
                    history.append(res)
                    if res <= self.tolerance:
                        acc.end_step()
                        self._accept(u)
                        return self._stats(n + 1, sweeps, res, history, u)
                    if k == self.max_iterations - 1:
                        break
                    x = acc.update(before[fb] * inv_fb, u[fb] * inv_fb) * scale_fb
                    if not np.isfinite(x).all():
                        worst = int(fb[np.flatnonzero(~np.isfinite(x))[0]])
                        raise CouplingError(
                            f"accelerator {acc.name!r} produced a non-finite iterate for "
                            f"{sys_.signals[worst].name} in step {n + 1} (t = {t:.9g} s)",
                            step=n + 1,
                            time=t,
                            reason="nonfinite",
                            signal=sys_.signals[worst].name,
                            residual_history=history,
                        )
                    prev = u
            ri = self._residual_index
            worst = int(ri[np.argmax(np.abs(r[ri] * self._inv_scale[ri]))]) if ri.size else 0
            raise CouplingError(
                f"interface did not converge in {self.max_iterations} sweeps in step {n + 1}, nor in "
                f"{self.max_iterations} more with the accelerator reset (t = {t:.9g} s): relative residual "
                f"{res:.3e} > {self.tolerance:.3e}; worst signal {sys_.signals[worst].name}",
                step=n + 1,
                time=t,
                reason="nonconvergence",
                signal=sys_.signals[worst].name,
                residual_history=history,
            )
        except CouplingError as exc:
            if not exc.residual_history:
                exc.residual_history = tuple(history)
            if len(states) == len(comps):  # leave the components at t_n
                for comp, st in zip(comps, states):
                    comp.restore_state(st)
            raise
        finally:
            for comp, st in zip(comps, states):
                comp.free_state(st)


ALGORITHMS: dict[str, type[MasterAlgorithm]] = {
    Jacobi.name: Jacobi,
    GaussSeidel.name: GaussSeidel,
    GaussSeidelIterative.name: GaussSeidelIterative,
}
"""Master algorithms by name."""


def make_algorithm(name: str, **options: Any) -> MasterAlgorithm:
    """Build a master algorithm by name with its options (only the iterative one takes options).

    Raises
    ------
    InputError
        Unknown name or options.
    """
    cls = ALGORITHMS.get(name)
    if cls is None:
        raise InputError(f"<algorithm>: name: expected one of {sorted(ALGORITHMS)}, got {name!r}")
    try:
        return cls(**options)
    except (TypeError, ValueError) as exc:
        raise InputError(f"<algorithm>: options of {name!r}: {exc}") from None


# ------------------------------------------------------------------------------------------------
# execution
# ------------------------------------------------------------------------------------------------
class Execution:
    """Drive a :class:`MasterAlgorithm` over a :class:`System` and notify the observers.

    Parameters
    ----------
    system, algorithm
        What to run and how.
    h
        Macro step size in s.
    t0
        Start time in s.
    observers
        Callables ``observer(n, t_n, stats)``, called in order after initialization and after every
        accepted step.
    observe
        ``{component name: output ports}`` the algorithm reads with each component's connected outputs
        (:attr:`MasterAlgorithm.observed`); an observer takes their values from :meth:`last_outputs`
        without another call into the component.

    A component that ends the simulation (:class:`ComponentTerminated`) ends it here: :meth:`step` returns None,
    :attr:`termination` holds the stop, :attr:`n` and :attr:`time` stay at the last accepted step and no
    further step is taken (:meth:`run` stops; :meth:`step` refuses).
    """

    def __init__(
        self,
        system: System,
        algorithm: MasterAlgorithm,
        h: float,
        *,
        t0: float = 0.0,
        observers: Iterable[Observer] = (),
        observe: Mapping[str, Sequence[str]] | None = None,
    ):
        self.system = system
        self.algorithm = algorithm
        if observe:
            algorithm.observed = {k: tuple(v) for k, v in observe.items()}
        self.h = float(h)
        self.t0 = float(t0)
        self.observers: list[Observer] = list(observers)
        self.n = 0
        self._initialized = False
        self.termination: ComponentTerminated | None = None
        """The stop, when a component ended the simulation (None otherwise)."""

    def add_observer(self, observer: Observer) -> None:
        self.observers.append(observer)

    @property
    def time(self) -> float:
        """Current time ``t_n = t0 + n·h`` in s."""
        return self.t0 + self.n * self.h

    def steps_until(self, t_end: float) -> int:
        """Number of steps from ``t0`` to ``t_end`` (s); ``t_end − t0`` must be a multiple of ``h``."""
        ratio = (t_end - self.t0) / self.h
        n = round(ratio)
        if n < 0 or abs(ratio - n) > 1e-9 * max(1.0, abs(ratio)):
            raise InputError(f"<execution>: t_end: t0 + n*h for an integer n >= 0 (h = {self.h:g} s), got {t_end!r}")
        return n

    def _notify(self, stats: StepStats) -> None:
        for obs in self.observers:
            obs(stats.step, stats.time, stats)

    def initialize(self) -> StepStats:
        """Set up and initialize the algorithm (and components); observe step 0."""
        self.algorithm.setup(self.system, self.t0, self.h)
        stats = self.algorithm.initialize()
        self.n = 0
        self._initialized = True
        self._notify(stats)
        return stats

    def step(self) -> StepStats | None:
        """Advance one macro step and observe it; None when a component ended the simulation in it
        (:attr:`termination`; the step is not accepted, nothing is observed)."""
        if not self._initialized:
            raise RuntimeError("Execution.initialize() must be called before step()")
        if self.termination is not None:
            raise RuntimeError(f"the simulation has ended: {self.termination}")
        try:
            stats = self.algorithm.step(self.n)
        except ComponentTerminated as stop:
            stop.step = self.n + 1
            self.termination = stop
            return None
        self.n += 1
        self._notify(stats)
        return stats

    def run(self, n_steps: int | None = None, *, t_end: float | None = None) -> int:
        """Initialize if needed, then advance ``n_steps`` steps (or up to ``t_end``); return the steps done
        (fewer when a component ends the simulation, :attr:`termination`)."""
        if not self._initialized:
            self.initialize()
        if n_steps is None:
            if t_end is None:
                raise ValueError("give n_steps or t_end")
            n_steps = self.steps_until(t_end) - self.n
        for k in range(int(n_steps)):
            if self.step() is None:
                return k
        return int(n_steps)

    def last_outputs(self, name: str) -> tuple[tuple[str, ...], np.ndarray]:
        """:meth:`MasterAlgorithm.last_outputs`: the ports of component ``name`` read and their last values."""
        return self.algorithm.last_outputs(name)

    def terminate(self) -> None:
        self.algorithm.terminate()
