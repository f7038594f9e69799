"""The one abstract pythonfmu slave: it registers a subsystem's parameters and ports from its tables.

A concrete FMU script (``fmus/railcosim_*_fmu.py``) only names the subsystem class; ``railcosim build``
turns it into the FMU's slave script, importing a private copy of this package (see
:mod:`railcosim.orchestrator.build`). Everything else is here:

* parameters: every physical parameter (``SPECS``, start values from the parameter files shipped in
  the FMU's ``resources/params``) and every setting (``SETTINGS``) is an FMI parameter (causality
  ``parameter``, variability ``fixed``: set it before ``fmi2ExitInitializationMode``);
* ports: the subsystem's :class:`~railcosim.models.component.Port` table, inputs ``continuous`` with
  their port start, outputs ``initial="calculated"`` (computed in initialisation mode from the inputs set
  so far); the unit stands at the head of each description (pythonfmu writes no unit attribute; the
  builder turns it into one);
* life cycle: the model is built when initialisation mode first needs outputs or ends (the builder
  instantiates the class to write modelDescription.xml, so the constructor stays cheap), stepped in
  ``do_step``; the FMI 2.0 state machine is enforced (:class:`SubsystemSlave`);
* state: ``fmi2GetFMUstate``/``fmi2SetFMUstate`` copy the subsystem's whole internal state (arrays
  included) and ``fmi2SerializeFMUstate`` pickles it; a state can be set into any instance;
* the direct path: between steps the FMU's C wrapper (``fmus/status_shim.c``) sets inputs and gets outputs
  in the model's own input and output arrays without entering Python; the slave binds those arrays to it and
  says when they are the inputs and outputs (:meth:`SubsystemSlave._refresh_direct`).
"""

from __future__ import annotations

import _ctypes
import ctypes
import math
import os
import pickle
import sys
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, String

from railcosim.models.params import read_toml, unit_of
from railcosim.models.ports import TIME_STAMP_UNSET_S
from railcosim.models.settings import Setting

_KIND = {float: Real, int: Integer, str: String, bool: Boolean}


STRUCTURAL = ("n_axles",)
"""Settings that fix the port table (the track's number of axles): set when the FMU is built
(``railcosim build --axles N``, stored in ``resources/structure.json``), not FMU parameters."""


def structure(resources: str | None) -> dict[str, Any]:
    """The structural settings the FMU was built with."""
    import json

    if resources and Path(resources, "structure.json").is_file():
        return json.loads(Path(resources, "structure.json").read_text())
    return {}


START_VALUES_FILE = "start_values.json"
"""``resources/`` file of the inputs' declared start values, written when the FMU is built
(:mod:`railcosim.orchestrator.start_values`): the values the default partners give at the start time, so a
master that sets no inputs before the first step starts from a consistent state."""


def start_values(resources: str | None) -> dict[str, float]:
    """The inputs' declared start values the FMU was built with (empty: the port tables' starts)."""
    import json

    if resources and Path(resources, START_VALUES_FILE).is_file():
        return {k: float(v) for k, v in json.loads(Path(resources, START_VALUES_FILE).read_text()).items()}
    return {}


def default_values(cls, resources: str | None) -> dict[str, Any]:
    """Settings defaults plus the physical parameters of the parameter files in ``resources/params``."""
    values: dict[str, Any] = {s.name: s.default for s in cls.SETTINGS}
    values.update({k: v for k, v in structure(resources).items() if k in values})
    names = {s.name for s in cls.specs()}
    if resources:
        for f in sorted(Path(resources, "params").glob("*.toml")):
            for key, entry in read_toml(f).get("parameters", {}).items():
                if key in names and isinstance(entry, dict):
                    values[key] = float(entry["value"])
    return values


_PLATFORM = "linux64" if sys.platform.startswith("linux") and sys.maxsize > 2**32 else ""

LOG_CATEGORIES = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status: misuse (the message names the variable) or a failed step.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logEvents": "Life-cycle events: initialisation done, state restored.",
    "logAll": "Log all messages.",
}
"""The log categories every railcosim FMU declares (``LogCategories``); ``fmi2SetDebugLogging`` takes these
only (an unknown one is an error) and only messages of the enabled ones reach the logger."""

START_CHANGE = 1.0e-3
"""Change of an output [in units of its port's nominal magnitude] between the initialisation from the inputs'
declared start values and the one from the first step's inputs above which the FMU warns (fmi2Warning) that a
partner read outputs that do not hold (:meth:`SubsystemSlave._initialize_again`)."""

TIME_TOLERANCE = 1.0e-9
"""Relative tolerance [1] (of max(1 s, |t|)) within which a ``doStep`` communication point equals the
FMU's time: the sum of n steps h differs from n·h by rounding only (about n·1e-16·t)."""


_INF = math.inf  # a module global: one lookup fewer on the hot path (do_step)


DIRECT_ENV = "RAILCOSIM_FMU_DIRECT"
"""Environment variable: ``0`` when an instance is created turns the direct path off for it (every set and
get then goes through pythonfmu's wrapper, as on a platform without the C wrapper); to compare, or to rule the
direct path out when a result is in doubt. Anything else, or unset: on."""


INPUT_PROBLEM = "bad input: "
"""Head of each line of an fmi2Error message that reports a problem of the FMU's parameters or inputs as the
model states it (its InputError), one problem a line; a host turns these lines back into that message."""


class SlaveError(Exception):
    """A misuse or failure the slave reports as ``fmi2Error`` (message naming the variable or call)."""


class SubsystemSlave(Fmi2Slave):
    """Abstract adapter; concrete subclasses set ``subsystem`` to a class of ``railcosim.models.subsystems``.

    The FMI 2.0 co-simulation state machine is enforced here: the instance is in one of the phases
    ``instantiated``, ``initialization``, ``step``, ``terminated`` or ``error``. A misuse (a non-finite
    Real, a ``fixed`` parameter set after initialisation, a ``doStep`` whose communication point is not
    the FMU's time, a call the phase does not allow) and an exception inside the model are reported as
    ``fmi2Error`` with a logged message naming the variable or call, and the instance enters ``error``:
    from there, as FMI 2.0 (§4.2.4) prescribes, only getters, ``fmi2SetFMUstate`` (back to ``step`` at
    the state's time), ``fmi2Reset`` and ``fmi2FreeInstance`` are accepted.

    pythonfmu's C++ wrapper turns any Python exception into ``fmi2Fatal`` and destroys the Python object.
    The FMUs therefore carry a small C wrapper (``fmus/status_shim.c``, ``resources/status_shim.txt``
    lists the platforms it is built for) that returns ``fmi2Error`` from every call during which the
    slave logged a message with status error; there the slave logs and returns. On a platform without
    it, the slave raises instead (``fmi2Fatal``: the best the bare wrapper can say).
    """

    subsystem: Any = None
    author = "railcosim"
    license = "MIT"
    log_categories = dict(LOG_CATEGORIES)

    def __init_subclass__(cls, **kwargs):
        # pythonfmu 0.7.0's wrapper (PySlaveInstance.cpp, findClass) releases, on every fmi2Instantiate, a
        # reference to the slave module's dict that it never took: after one instance the dict is freed and
        # a second instance of the same FMU in the process crashes. pythonfmu runs the slave script (so
        # this hook) once per instantiation: holding one reference here balances each release.
        super().__init_subclass__(**kwargs)
        module = sys.modules.get(cls.__module__)
        if module is not None:
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(vars(module)))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        module = sys.modules.get(type(self).__module__)
        if getattr(module, "_RAILCOSIM_SLAVE", False):
            # the next fmi2Instantiate imports the slave script again, from its own extraction folder (the
            # wrapper puts that first on sys.path), so it runs on its own copy of the code
            sys.modules.pop(type(self).__module__, None)
        cls = self.subsystem
        self.description = (cls.__doc__ or "").strip().splitlines()[0]
        self._shimmed = bool(self.resources) and _PLATFORM in _shim_platforms(self.resources)
        self._phase = "instantiated"
        self._error_cause = ""
        self._start_time = 0.0
        self._time = 0.0
        self._values = default_values(cls, self.resources)
        self._component = None
        self._component_values: dict[str, Any] | None = None
        self._ports = cls(self._values).ports
        self._fixed: set[int] = set()
        self._names: dict[int, str] = {}
        for s in cls.SETTINGS:
            if s.name not in STRUCTURAL:
                self._register_parameter(s)
        specs = {s.name: s for s in cls.specs()}
        for name, spec in specs.items():
            self._register_parameter(Setting(name, float, self._values.get(name, 0.0), unit_of(name), spec.description))
        starts = start_values(self.resources)
        self._inputs = {p.name: starts.get(p.name, float(p.start)) if not p.time_stamp else float(p.start)
                        for p in self._ports if p.causality == "input"}
        self._outputs = {p.name: float(p.start) for p in self._ports if p.causality == "output"}
        for p in self._ports:
            desc = f"[{p.unit}] {p.description}"
            if p.causality == "input":
                self.register_variable(Real(p.name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                            description=desc, getter=self._input_getter(p.name),
                                            setter=self._input_setter(p.name)))
            else:
                self.register_variable(Real(p.name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                            initial=Fmi2Initial.calculated, description=desc,
                                            getter=self._output_getter(p.name)))
        self._names = {vr: v.name for vr, v in self.vars.items()}
        # the hot path (inputs set and outputs got between steps) addresses the stores by value reference
        self._input_vr = {vr: v.name for vr, v in self.vars.items() if v.name in self._inputs
                          and v.causality == Fmi2Causality.input}
        self._output_vr = {vr: v.name for vr, v in self.vars.items() if v.name in self._outputs
                           and v.causality == Fmi2Causality.output}
        # the component's port order, and per list of value references their positions in it (the hot path)
        self._in_order = tuple(p.name for p in self._ports if p.causality == "input")
        self._out_order = tuple(p.name for p in self._ports if p.causality == "output")
        self._in_pos = {n: i for i, n in enumerate(self._in_order)}
        self._out_pos = {n: i for i, n in enumerate(self._out_order)}
        self._out_nominal = np.array([p.nominal for p in self._ports if p.causality == "output"])
        self._out_unit = [p.unit for p in self._ports if p.causality == "output"]
        self._set_pos: dict[tuple, Any] = {}
        self._get_pos: dict[tuple, Any] = {}
        # time-stamped input blocks (models.ports.stamped; the component stamps its outputs): per block its
        # stamp's position and its members' positions in the component's input array
        ins = [p for p in self._ports if p.causality == "input"]
        self._ports_by_name = {p.name: p for p in self._ports}
        self._stamp_names = [p.name for p in ins if p.time_stamp]
        self._stamp_in = np.array([self._in_pos[n] for n in self._stamp_names], dtype=np.intp)
        self._block_pos = [np.array([i for i, p in enumerate(ins) if p.block == n and not p.time_stamp],
                                    dtype=np.intp) for n in self._stamp_names]
        self._stiff = [b for b, n in enumerate(self._stamp_names) if self._ports_by_name[n].stiff]
        self._stiff_mask = np.array([self._ports_by_name[n].stiff for n in self._stamp_names], dtype=bool)
        self._stiff_flags = self._stiff_mask.tolist()
        # the hot path (_advance) reads the stamps the stiff blocks' first: positions, flags, counts
        order = [b for b, stiff in enumerate(self._stiff_flags) if stiff] + [
            b for b, stiff in enumerate(self._stiff_flags) if not stiff]
        self._stamp_in_stiff_first = self._stamp_in[np.array(order, dtype=np.intp)]
        self._stiff_first_flags = [self._stiff_flags[b] for b in order]
        self._n_stamps, self._n_stiff = len(order), len(self._stiff)
        self._received: np.ndarray | None = None  # the inputs received at the last doStep (or initialisation)
        self._inputs_set = False  # an input was set before fmi2ExitInitializationMode
        self._deferred = False  # no input was: initialise again at the first doStep, from its inputs
        # Between steps the inputs and outputs live in the component's arrays (the hot path sets and gets them
        # there); the dicts are brought up to date when anything else reads them (_sync_dicts), and an input
        # set through them (the checked path) is handed to the component before the next step (_dict_newer).
        self._arrays_newer = False
        self._dict_newer = False
        # the direct path (the C wrapper sets and gets the arrays itself): its binder, the arrays bound, the flags
        self._direct = (_direct_binder(self.resources) if self._shimmed and os.environ.get(DIRECT_ENV, "1") != "0"
                        else None)
        self._direct_bound: tuple | None = None
        self._direct_flags = None

    def _sync_dicts(self) -> None:
        """The dicts of inputs and outputs from the component's arrays, if those are newer (set or stepped
        here, or inputs set by the C wrapper's direct path)."""
        flags = self._direct_flags
        if self._arrays_newer or (flags is not None and flags[1]):
            comp = self._component
            self._inputs.update(zip(self._in_order, comp._u.tolist()))
            self._outputs.update(zip(self._out_order, comp._y.tolist()))
            self._arrays_newer = False
            if flags is not None:
                flags[1] = 0

    # --- the direct path ---------------------------------------------------------------------------------
    def _refresh_direct(self) -> None:
        """Tell the C wrapper whether the model's arrays are the inputs and outputs now (the step phase, a
        model with ``direct_ports``, no input pending on the checked path), binding them first if the model
        holds other arrays than those bound (a model rebuilt, or one that replaced its arrays). Run at the end of every
        call the slave handles (:meth:`_guard`), so inside a call the wrapper forwarded, as binding needs."""
        if self._direct is None:
            return
        comp = self._component
        hot = self._phase == "step" and not self._dict_newer and getattr(comp, "direct_ports", False)
        if hot:
            bound = self._direct_bound
            if bound is None or bound[0] is not comp._u or bound[1] is not comp._y:
                hot = self._bind_direct(comp)
        if self._direct_flags is not None:
            self._direct_flags[0] = int(hot)

    def _bind_direct(self, comp) -> bool:
        """Bind the model's input and output arrays and the value references' positions in them."""
        u, y = comp._u, comp._y
        ok = all(isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous
                 for a in (u, y))
        if ok:
            n = max(self.vars) + 1
            in_pos, out_pos = np.full(n, -1, dtype=np.intc), np.full(n, -1, dtype=np.intc)
            for vr, name in self._input_vr.items():
                in_pos[vr] = comp._in_pos[name]
            for vr, name in self._output_vr.items():
                out_pos[vr] = comp._out_pos[name]
            flags = self._direct(u.ctypes.data, u.size, y.ctypes.data, y.size, in_pos.ctypes.data,
                                 out_pos.ctypes.data, n)
            ok = bool(flags)
        if not ok:  # the wrapper cannot take them: pythonfmu's path from now on
            if self._direct_flags is not None:
                self._direct_flags[0] = 0
            self._direct = None
            return False
        self._direct_bound = (u, y)  # kept alive while bound
        self._direct_flags = flags.contents
        return True

    def _output_getter(self, name):
        def get():
            if self._phase == "initialization":
                self._initial_outputs()
            self._sync_dicts()
            return self._outputs[name]
        return get

    def _input_getter(self, name):
        def get():
            self._sync_dicts()
            return self._inputs[name]
        return get

    def _input_setter(self, name):
        def set_(v):
            self._sync_dicts()
            self._inputs[name] = v
            self._dict_newer = True
        return set_

    @staticmethod
    def _getter(store, name):
        return lambda: store[name]


    def _register_parameter(self, s: Setting) -> None:
        var = _KIND[s.kind]
        self._values.setdefault(s.name, s.default)
        desc = f"[{s.unit}] {s.description}" if s.unit else s.description
        self.register_variable(var(s.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                   description=desc, getter=self._getter(self._values, s.name),
                                   setter=self._parameter_setter(s.name)))
        self._fixed.add(len(self.vars) - 1)

    def _parameter_setter(self, name):
        def set_(v):
            if self._values.get(name) != v:
                self._values[name] = v
                self._component = None  # a model built during initialisation is rebuilt with the new value
                self._initialized_for = None
        return set_

    # --- error reporting -----------------------------------------------------------------------------------
    def _fail(self, message: str) -> None:
        """Report ``message`` as fmi2Error (logged, category logStatusError) and enter the error phase."""
        if self._phase != "error":
            self._error_cause = message
        self._phase = "error"
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error, "logStatusError")
        if not self._shimmed:
            raise SlaveError(message)

    def _guard(self, call: str, fn, *args):
        """Run one FMI call: a SlaveError or any exception of the model becomes fmi2Error. Then the C wrapper
        learns whether its direct path may serve the next calls (:meth:`_refresh_direct`)."""
        try:
            return fn(*args)
        except SlaveError as exc:
            self._fail(str(exc))
        except Exception as exc:
            if type(exc).__name__ == "InputError" and getattr(exc, "problems", None):
                # the model's refusal of its parameters: one line per problem, marked, no traceback, so a host
                # shows the very message the model gives in process (orchestrator.validate.input_error_of)
                self._fail(f"{call}: bad input:\n" + "\n".join(INPUT_PROBLEM + str(p) for p in exc.problems))
            else:
                self._fail(f"{call} failed:\n{traceback.format_exc()}")
        finally:
            if self._direct is not None:
                self._refresh_direct()
        return None

    def _allowed(self, call: str, *phases: str) -> None:
        if self._phase == "error":
            raise SlaveError(f"{call} refused: the instance is in the error state ({self._error_cause.splitlines()[0]}); "
                             "restore a state (fmi2SetFMUstate), reset (fmi2Reset) or free it")
        if self._phase not in phases:
            raise SlaveError(f"{call} not allowed in the {self._phase} phase (allowed in: {', '.join(phases)})")

    # --- setters: checked --------------------------------------------------------------------------------
    def _set(self, call: str, kind, vrs, values) -> None:
        self._allowed(call, "instantiated", "initialization", "step")
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if not isinstance(var, kind):
                raise SlaveError(f"{call}: value reference {vr} is not a {kind.__name__} variable")
            if vr in self._fixed and self._phase == "step":
                raise SlaveError(f"{call}: {var.name} is a fixed parameter; it cannot be set after initialisation "
                                 "(set it before fmi2ExitInitializationMode)")
            if kind is Real and not math.isfinite(value):
                raise SlaveError(f"{call}: {var.name} = {value!r} is not finite")
            var.setter(value)
            if var.causality == Fmi2Causality.input and self._phase != "step":
                self._inputs_set = True

    @staticmethod
    def _hot_positions(cache: dict, names: dict, positions: dict, vrs):
        """Positions in the component's port order of the value references ``vrs`` if all are in ``names``
        (inputs or outputs), kept per list; else None. A master sends the same list every step: it is compared
        with the last one first (``cache[None]``)."""
        last = cache.get(None)
        if last is not None and last[0] == vrs:
            return last[1]
        key = tuple(vrs)
        hit = cache.get(key, False)
        if hit is False:
            hit = (np.array([positions[names[vr]] for vr in key], dtype=np.intp)
                   if all(vr in names for vr in key) else None)
            cache[key] = hit
        cache[None] = (list(key), hit)
        return hit

    def _push_dict(self) -> None:
        """Hand the component the inputs set through the checked path (the dict) since the last step."""
        comp = self._component
        if getattr(comp, "direct_ports", False):  # the dict holds the inputs in the port table's order
            comp.set_input_values(slice(None), list(self._inputs.values()))
        else:
            comp.set_inputs(self._inputs)
        self._dict_newer = False
        if self._direct is not None:  # the arrays are the inputs again: the direct path may serve
            self._refresh_direct()

    def set_real(self, vrs, values):
        if self._phase == "step" and getattr(self._component, "direct_ports", False):
            # inputs between steps: no check left to make if all are inputs and all finite (a sum of finite
            # values that is not finite can only be an overflow: then the checked path tests each value)
            pos = self._hot_positions(self._set_pos, self._input_vr, self._in_pos, vrs)
            if pos is not None and math.isfinite(sum(values)):
                if self._dict_newer:
                    self._push_dict()
                self._component.set_input_values(pos, values)
                self._arrays_newer = True
                return
        self._guard("fmi2SetReal", self._set, "fmi2SetReal", Real, vrs, values)

    def set_integer(self, vrs, values):
        self._guard("fmi2SetInteger", self._set, "fmi2SetInteger", Integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._guard("fmi2SetBoolean", self._set, "fmi2SetBoolean", Boolean, vrs, values)

    def set_string(self, vrs, values):
        self._guard("fmi2SetString", self._set, "fmi2SetString", String, vrs, values)

    def _get(self, call: str, getter, vrs, default):
        try:
            return getter(vrs)
        except Exception:
            self._fail(f"{call} failed:\n{traceback.format_exc()}")
            return [default] * len(vrs)

    def get_real(self, vrs):
        if self._phase == "step" and getattr(self._component, "direct_ports", False):
            pos = self._hot_positions(self._get_pos, self._output_vr, self._out_pos, vrs)
            if pos is not None:
                return self._component.get_output_values(pos).tolist()
        return self._get("fmi2GetReal", super().get_real, vrs, math.nan)

    def get_integer(self, vrs):
        return self._get("fmi2GetInteger", super().get_integer, vrs, 0)

    def get_boolean(self, vrs):
        return self._get("fmi2GetBoolean", super().get_boolean, vrs, False)

    def get_string(self, vrs):
        return self._get("fmi2GetString", super().get_string, vrs, "")

    # --- FMI life cycle -----------------------------------------------------------------------------------
    _initialized_for: dict[str, float] | None = None

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        def run():
            self._allowed("fmi2SetupExperiment", "instantiated")
            self._start_time = self._time = float(start_time or 0.0)
        self._guard("fmi2SetupExperiment", run)

    def enter_initialization_mode(self):
        def run():
            self._allowed("fmi2EnterInitializationMode", "instantiated")
            self._phase = "initialization"
        self._guard("fmi2EnterInitializationMode", run)

    def _initial_outputs(self) -> None:
        """Outputs at the start time for the inputs set so far (initialisation mode).

        A master that exchanges values during initialisation mode (libcosim does) reads outputs computed
        from the inputs it has set: the model is built once, then re-initialised whenever the inputs have
        changed since the last read.
        """
        if self._initialized_for == self._inputs:
            return
        try:
            if self._component is None:
                self._check_values()
                comp = self.subsystem(self._values, name=self.instance_name)
                comp.setup(self._start_time)
                self._component, self._component_values = comp, dict(self._values)
            self._component.set_inputs(self._inputs)
            self._component.initialize()
        except Exception:
            self._component = None
            raise
        self._initialized_for = dict(self._inputs)
        self._outputs.update(self._component.outputs_dict())

    def _check_values(self) -> None:
        """The parameters' ranges, as the built-in component's are checked (the subsystem's own SETTINGS and
        SPECS: the one definition); every problem at once, as an InputError (fmi2Error, :data:`INPUT_PROBLEM`)."""
        from railcosim.models.errors import InputError
        from railcosim.models.settings import check_values

        cls = self.subsystem
        where = f"{self.instance_name}.parameters"
        checked = [st for st in cls.SETTINGS if st.name not in STRUCTURAL]
        problems = check_values(checked, {st.name: self._values[st.name] for st in checked if st.name in self._values},
                                f"{where}: ")[1]
        for spec in cls.specs():
            if spec.name in self._values:
                msg = spec.check(self._values[spec.name])
                if msg:
                    problems.append(f"{where}: {spec.name}: {msg}")
        if not problems:
            problems = list(cls.check(self._values, where))
        if problems:
            raise InputError(problems)

    def exit_initialization_mode(self):
        def run():
            self._allowed("fmi2ExitInitializationMode", "initialization")
            self._initial_outputs()
            self._phase = "step"
            self._time = self._start_time
            self._received = self._component._u.copy()
            self._deferred = not self._inputs_set
            self.log(f"{self.instance_name}: initialised at t = {self._time:g} s"
                     + (" from the inputs' declared start values (none was set); again at the first doStep from "
                        "its inputs" if self._deferred else ""), Fmi2Status.ok, "logEvents")
        self._guard("fmi2ExitInitializationMode", run)

    def do_step(self, current_time: float, step_size: float) -> bool:
        comp, t = self._component, self._time
        # (current_time == t, t finite) is the common case of |current_time − t| <= tolerance, told in fewer
        # operations: that test itself follows when it does not hold (t − t is NaN for an infinite t)
        if (self._phase == "step" and not self._dict_newer and getattr(comp, "direct_ports", False)
                and (current_time == t and t - t == 0.0 or abs(current_time - t) <= TIME_TOLERANCE * max(1.0, abs(t)))
                and 0.0 < step_size < _INF):
            # the step between steps, its inputs in the model's array already: what _checked_step checks and
            # does in this case, in fewer operations (a macro step's own cost through the FMU)
            try:
                self._advance(t, step_size)
            except SlaveError as exc:
                self._fail(str(exc))
                self._refresh_direct()
                return True
            except Exception:
                self._fail(f"fmi2DoStep failed:\n{traceback.format_exc()}")
                self._refresh_direct()
                return True
            self._arrays_newer = True  # the outputs are in the component's array (see _sync_dicts)
            self._time = t + step_size
            bound = self._direct_bound
            if bound is not None and (bound[0] is not comp._u or bound[1] is not comp._y):
                self._refresh_direct()  # a model that replaced its arrays in the step: bind the new ones
            return True
        self._guard("fmi2DoStep", self._checked_step, current_time, step_size)
        return True  # a failure is fmi2Error (reported above), never fmi2Discard

    def _checked_step(self, current_time: float, step_size: float) -> None:
        self._allowed("fmi2DoStep", "step")
        t, h = float(current_time), float(step_size)
        if abs(t - self._time) > TIME_TOLERANCE * max(1.0, abs(self._time)):
            raise SlaveError(f"fmi2DoStep: currentCommunicationPoint = {t!r} s is not the FMU's time "
                             f"{self._time!r} s (the end of the last step)")
        if not (math.isfinite(h) and h > 0.0):
            raise SlaveError(f"fmi2DoStep: communicationStepSize = {h!r} s must be finite and > 0")
        comp = self._component
        if self._dict_newer or not getattr(comp, "direct_ports", False):
            self._push_dict()
        self._advance(self._time, h)
        if getattr(comp, "direct_ports", False):
            self._arrays_newer = True  # the outputs are in the component's array (see _sync_dicts)
        else:
            self._outputs.update(comp.outputs_dict())
        self._time = self._time + h

    # --- one step: inputs of their time, outputs stamped -----------------------------------------------------
    def _advance(self, t: float, h: float) -> None:
        """Step the component from ``t`` by ``h`` with the inputs of time ``t`` (it stamps its outputs t + h).

        Each time-stamped input block (:func:`railcosim.models.ports.stamped`) holds the values of ``t`` (a Jacobi
        master, or a Gauss-Seidel one that steps this FMU first) or of ``t + h`` (its sender stepped first): those
        are kept for the next step and the block received one exchange earlier, the values of ``t``, is used.
        An unconnected stamp (its start value) takes the block as FMI 2.0 does, for ``t``; a stiff block
        (:attr:`railcosim.models.component.Port.stiff`) stamped with any other time is refused
        (:class:`SlaveError`, fmi2Error) naming the block and the orderings served, any other block is read for
        ``t`` (a master that sets unconnected inputs to 0, stamps included, as CoFmuPy does). A component whose
        inputs are end-of-step values (``coupling = "iterated"``, railcosim's iterating master) is stepped with
        what it was given. After an initialisation that had no inputs set (:attr:`_deferred`), the component is
        initialised again from the inputs of this first step (the values at the start time)."""
        comp = self._component
        u = comp._u
        received = None
        n = self._n_stamps
        if n and comp.input_time == "start":
            # every block within the tolerance of t, or unconnected and not stiff: nothing to do (the loop below,
            # in plain floats, is the whole rule); told first by counts in the common case (a Jacobi master, the
            # senders' times those of this FMU): every stamp exactly t, or unset and not that of a stiff block
            stamps = u[self._stamp_in_stiff_first].tolist()
            unset = TIME_STAMP_UNSET_S
            n_t = stamps.count(t)
            if t == unset or (n_t != n and (n_t + stamps.count(unset) != n or unset in stamps[:self._n_stiff])):
                tol = TIME_TOLERANCE * max(1.0, abs(t))
                for s, stiff in zip(stamps, self._stiff_first_flags):
                    if (s == unset and stiff) or (s != unset and abs(s - t) > tol):
                        received = self._align_blocks(t, h, tol)  # (whichever stamp tells it: all blocks)
                        break
        if self._deferred:
            self._initialize_again(t)
        comp.do_step(t, h)
        if received is not None:
            u[...] = received  # the inputs as the master set them (it may read them back)
        kept = self._received
        if kept is None:
            self._received = u.copy()
        else:
            kept[...] = u  # np.copyto's copy, in less time

    def _align_blocks(self, t: float, h: float, tol: float) -> np.ndarray | None:
        """The blocks of another time than ``t`` (:meth:`_advance`): a stiff block never stamped is checked
        (:meth:`_check_unstamped`), a block of ``t + h`` replaced by the one received before (the inputs as the
        master set them returned, to restore after the step), a stiff block of any other time refused."""
        u = self._component._u
        stamps = u[self._stamp_in]
        unset = stamps == TIME_STAMP_UNSET_S
        if unset.any():
            self._check_unstamped(np.flatnonzero(unset).tolist())
        late = (np.abs(stamps - t) > tol) & ~unset
        late &= self._stiff_mask | (np.abs(stamps - (t + h)) <= tol)
        if not late.any():
            return None
        received = u.copy()
        for b in np.flatnonzero(late).tolist():
            self._use_earlier_block(b, float(stamps[b]), t, h, tol)
        return received

    def _check_unstamped(self, blocks: list[int]) -> None:
        """Refuse a stiff block (:attr:`railcosim.models.component.Port.stiff`, the wheel-rail contact) whose
        inputs change from one step to the next while its time stamp was never set: this FMU cannot tell the
        values of t from those of t + h then, and a step on values one step off is an impact at the contact.
        Inputs held constant (an FMU run alone) hold at every time and are accepted."""
        u, prev = self._component._u, self._received
        for b in blocks:
            if b in self._stiff and prev is not None:
                pos = self._block_pos[b]
                if not np.array_equal(u[pos], prev[pos]):
                    name = self._stamp_names[b]
                    raise SlaveError(
                        f"fmi2DoStep: the inputs of the block stamped by {name} change from step to step, but {name} "
                        f"was never set: connect {name} to the sender's output of that name (railcosim's FMUs have "
                        "it) so that this FMU can tell the values of the communication point t from those of t + h; "
                        "with it, Jacobi and Gauss-Seidel masters of either order are served (without it the block "
                        "crosses the wheel-rail contact one step off whenever the sender steps first)")

    def _use_earlier_block(self, b: int, stamp: float, t: float, h: float, tol: float) -> None:
        """Put into the component's inputs block ``b`` as received one exchange earlier (the values of ``t``),
        the block now received holding those of ``t + h``; at the first step after an initialisation that set
        none of its inputs, the block's declared start values."""
        name = self._stamp_names[b]
        prev = self._received
        earlier = float(prev[self._stamp_in[b]]) if prev is not None else TIME_STAMP_UNSET_S
        if abs(stamp - (t + h)) > tol:
            raise SlaveError(
                f"fmi2DoStep(t = {t!r} s, h = {h!r} s): {name} = {stamp!r} s: the block's inputs hold neither the "
                "values of the communication point t (a Jacobi master, or Gauss-Seidel stepping this FMU first) nor "
                "those of t + h (Gauss-Seidel stepping the sender first); set the sender's outputs of t or t + h "
                "(with this stamp) before each doStep")
        # at the first step, a block never set before holds its declared start values: those of the start time
        first = earlier == TIME_STAMP_UNSET_S and abs(t - self._start_time) <= tol
        if abs(earlier - t) > tol and not first:
            raise SlaveError(
                f"fmi2DoStep(t = {t!r} s, h = {h!r} s): {name} = {stamp!r} s holds the values of t + h (the sender "
                f"stepped first), but the block received one exchange earlier holds those of {earlier!r} s, not of "
                "t: set the sender's outputs before every doStep (Jacobi or Gauss-Seidel, either order)")
        pos = self._block_pos[b]
        self._component._u[pos] = prev[pos]

    def _initialize_again(self, t: float) -> None:
        """The first step after an initialisation without inputs: initialise from the inputs now given (FMI 2.0:
        inputs set before ``doStep(t0, h)`` hold at t0); warn (fmi2Warning) when the outputs a partner may have
        read at t0 change by more than :data:`START_CHANGE` of their nominal magnitude."""
        comp = self._component
        self._deferred = False
        before = comp._y.copy()
        comp.initialize()
        change = np.abs(comp._y - before) / self._out_nominal
        worst = int(np.argmax(change)) if change.size else 0
        if change.size and change[worst] > START_CHANGE:
            name = self._out_order[worst]
            self.log(f"{self.instance_name}: no input was set before fmi2ExitInitializationMode, so the outputs "
                     f"at t = {t:g} s were computed from the inputs' declared start values; from the inputs of the "
                     f"first doStep they differ (most: {name} by {comp._y[worst] - before[worst]:.4g} "
                     f"{self._out_unit[worst]}), so a partner that read them started from other values: set the "
                     "inputs in initialisation mode (exchange the outputs there) for a consistent start",
                     Fmi2Status.warning, "logStatusWarning")

    def terminate(self):
        def run():
            self._allowed("fmi2Terminate", "step", "initialization")
            self._phase = "terminated"
        self._guard("fmi2Terminate", run)

    # --- FMU state: the whole internal state, copied -----------------------------------------------------
    def _get_fmu_state(self):
        self._sync_dicts()
        return {"component": self._component.save_state() if self._component is not None else None,
                "inputs": dict(self._inputs), "outputs": dict(self._outputs), "values": dict(self._values),
                "phase": self._phase if self._phase != "error" else "step", "time": self._time,
                "start_time": self._start_time, "initialized_for": self._initialized_for,
                "received": None if self._received is None else self._received.copy(),
                "inputs_set": self._inputs_set, "deferred": self._deferred}

    def _set_fmu_state(self, state):
        def run():
            if self._phase == "terminated":
                raise SlaveError("fmi2SetFMUstate not allowed after fmi2Terminate")
            self._values.clear()
            self._values.update(state["values"])
            self._inputs.clear()
            self._inputs.update(state["inputs"])
            self._outputs.clear()
            self._outputs.update(state["outputs"])
            self._start_time, self._time = state["start_time"], state["time"]
            if state["component"] is not None:
                comp = self._component
                if comp is None or self._component_values != self._values:
                    # an instance not initialised yet, or with other parameters: build the model first
                    comp = self.subsystem(self._values, name=self.instance_name)
                    comp.setup(self._start_time)
                comp.restore_state(state["component"])
                self._component, self._component_values = comp, dict(self._values)
            else:
                self._component = None
            self._initialized_for = state["initialized_for"]
            self._received = None if state["received"] is None else state["received"].copy()
            self._inputs_set, self._deferred = state["inputs_set"], state["deferred"]
            self._arrays_newer = self._dict_newer = False  # the component's arrays were saved with the dicts
            if self._direct_flags is not None:
                self._direct_flags[1] = 0
            self._phase, self._error_cause = state["phase"], ""
            self.log(f"{self.instance_name}: state restored at t = {self._time:g} s ({self._phase} phase)",
                     Fmi2Status.ok, "logEvents")
        self._guard("fmi2SetFMUstate", run)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return pickle.loads(state)


_DirectFlags = ctypes.c_int * 2
"""``DirectFlags`` of ``fmus/status_shim.c``: [hot (written by the slave), inputs_set (written by the wrapper)]."""

_BIND = ctypes.CFUNCTYPE(ctypes.POINTER(_DirectFlags), ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                         ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)


def _direct_binder(resources: str):
    """``railcosim_direct_bind`` of this FMU's C wrapper (``binaries/<platform>/<modelIdentifier>.so`` beside
    ``resources``) if the host has loaded that very file; else None (pythonfmu's path serves every call).

    The library is looked up with ``RTLD_NOLOAD`` and the reference that takes is given back at once: the
    host alone decides when the wrapper is unloaded (its destructor must run then, see the wrapper)."""
    folder = Path(resources).parent / "binaries" / _PLATFORM
    for so in sorted(folder.glob("*.so")):
        if so.name.endswith("_pythonfmu.so"):
            continue
        try:
            lib = ctypes.CDLL(str(so), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue
        try:
            return _BIND(ctypes.cast(lib.railcosim_direct_bind, ctypes.c_void_p).value)
        except AttributeError:
            continue
        finally:
            _ctypes.dlclose(lib._handle)
    return None


def _shim_platforms(resources: str) -> set[str]:
    """Platforms whose binary returns fmi2Error for calls that logged an error (``resources/status_shim.txt``)."""
    f = Path(resources, "status_shim.txt")
    return set(f.read_text().split()) if f.is_file() else set()
