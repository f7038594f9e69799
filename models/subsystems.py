"""The coupled subsystems as steppable components: vehicle, elastic track, rigid track, wind load.

Each class implements :class:`~railcosim.models.component.Component` over the physics modules and is
what both the in-process mode and the pythonfmu adapters (``fmus/``) drive. Each one declares

* ``SPECS``: its physical parameters (from parameter files, units in the names, sources in the files);
* ``SETTINGS``: its run settings with code defaults (speeds, seeds, integrator options);
* ``ports``: its port table (:mod:`railcosim.models.ports`).

A subsystem is constructed from a complete ``dict`` of values (see :func:`~railcosim.models.settings.resolve`);
the constructor is cheap, :meth:`setup` builds the matrices and excitations.

The paper's procedure (§4, steps a–f) maps onto the components as follows: (a) the track outputs the
rail-head motions at the wheels, irregularities included; (b)–(d) the vehicle solves Eq. 2 with the
HHT-α method and the nonlinear contact forces inside a Newton iteration (its "internal iteration");
(e) the track takes the contact forces and integrates Eq. 4; (f) the master repeats the sweep until the
interface converges (:mod:`railcosim.orchestrator.master`).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import ports as P
from .component import Component
from .conventions import SIDES
from .coupler_points import COUPLER_POINT_SETTINGS
from .gust import GUST_SETTINGS, WIND_MODEL
from .settings import Setting
from .vehicle import DEFAULT_WHEELSET_YAW

HHT_ALPHA = Setting("hht_alpha", float, -0.1, "1",
                    "HHT-alpha parameter (paper Eq. 23, -1/3 <= alpha <= 0); -0.1 damps spurious high frequencies "
                    "(Hughes 1987) while keeping second-order accuracy", -1.0 / 3.0, 0.0)


COUPLING = Setting("coupling", str, "predictive", "-",
                   "wheel-rail coupling: 'predictive' (FMI-conformant, inputs are the values at the communication "
                   "point t; the track publishes the rail-head response model of the coming step and the vehicle "
                   "solves its contact against it: one exchange per step in any master) or 'iterated' (the paper's "
                   "steps a-f: the forces and rail motions are end-of-step values iterated by the master with "
                   "rollback); track and vehicle must use the same", choices=("predictive", "iterated"))

COMMUNICATION_STEP = Setting("communication_step_s", float, 1.0e-3, "s",
                             "the master's communication step h: the predictive rail model published at t is for "
                             "t + h (a doStep with another h is an error)", 1e-6, 0.1)


# --- the track alignment (issue 20) ----------------------------------------------------------------------
ALIGNMENT = Setting("alignment", str, "", "-",
                    "the track's alignment (models.alignment): empty, straight level track; else the JSON station table "
                    "a scenario's [alignment] table gives every component (stations_m, curvature_per_m, cant_m) or the "
                    "name of a CSV file (station [m], curvature [1/m], cant [mm]); the same for the vehicle, the track "
                    "and the wind (docs/reference/curves-and-cant.md)")


def _read_alignment(values, origin):
    """``(alignment or None, problems)`` of an ``alignment`` setting, read as the run would (None: straight)."""
    from .alignment import alignment_from_setting
    from .errors import InputError

    try:
        return alignment_from_setting(values.get("alignment", ""), origin), []
    except InputError as exc:
        return None, list(exc.problems)
# ----------------------------------------------------------------------------------------------------------


def _stamping_outputs(fn):
    """``fn`` (a component's initialize or do_step), then the output time stamps set to the component's time."""

    @functools.wraps(fn)
    def run(self, *args, **kwargs):
        fn(self, *args, **kwargs)
        one = self._o_time_one
        if one is not None:  # one stamp (the wind's): a scalar store, not a fancy-indexed one
            self._y[one] = self.t
        else:
            self._y[self._o_time] = self.t

    run._stamps_outputs = True
    return run


def _copy(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tuple) and all(isinstance(v, np.ndarray) for v in value):
        return tuple(v.copy() for v in value)
    return copy.deepcopy(value)


class _Base(Component):
    SPECS: Sequence = ()
    SETTINGS: Sequence[Setting] = ()
    _o_time_one: int | None = None
    """The output time stamp's position when the outputs carry exactly one (the wind's), else None
    (:func:`_stamping_outputs`)."""
    direct_ports = True
    """The inputs and outputs are the float arrays ``_u`` and ``_y`` (positions ``_in_pos``, ``_out_pos``),
    set and read without side effects: an FMU's C wrapper may set and get them directly between steps
    (see ``fmus/status_shim.c``). A subclass whose setting or getting of ports does more sets it False."""

    def __init_subclass__(cls, **kwargs):
        # every output block carries the time it belongs to (ports.stamped): the component's time ``t`` after
        # initialize and do_step, written here once for every subsystem
        super().__init_subclass__(**kwargs)
        for name in ("initialize", "do_step"):
            fn = cls.__dict__.get(name)
            if fn is not None and not getattr(fn, "_stamps_outputs", False):
                setattr(cls, name, _stamping_outputs(fn))

    @classmethod
    def check(cls, values: Mapping[str, Any], origin: str) -> list[str]:
        """Problems that involve several values (checked when a scenario is loaded, before anything runs)."""
        return []

    def __init__(self, values: Mapping[str, Any], name: str | None = None):
        self.values = dict(values)
        if name:
            self.name = name
        self.ports = self.make_ports()
        ins = [p for p in self.ports if p.causality == "input"]
        outs = [p for p in self.ports if p.causality == "output"]
        self._in_pos = {p.name: i for i, p in enumerate(ins)}
        self._out_pos = {p.name: i for i, p in enumerate(outs)}
        self._out_names = [p.name for p in outs]
        self._u = np.array([p.start for p in ins], dtype=float)
        self._y = np.array([p.start for p in outs], dtype=float)
        self._o_time = np.array([i for i, p in enumerate(outs) if p.time_stamp], dtype=np.intp)
        self._o_time_one = int(self._o_time[0]) if self._o_time.size == 1 else None

    def make_ports(self) -> list:
        raise NotImplementedError

    @property
    def input_time(self) -> str:
        """``"start"``: inputs are the values at the communication point t (FMI); ``"end"``: at t + h."""
        return "end" if self.values.get("coupling") == "iterated" else "start"

    # --- ports by index: names are resolved once -----------------------------------------------------------
    def _index(self, positions: Mapping[str, int], names, kind: str) -> np.ndarray:
        """Positions of ``names`` (any nesting of lists) in one port table, shaped like ``names``."""
        try:
            return np.array([positions[n] for n in np.ravel(np.asarray(names, dtype=object))],
                            dtype=np.intp).reshape(np.shape(names))
        except KeyError as exc:
            raise KeyError(f"{self.name}: no {kind} named {exc.args[0]!r}") from None

    def input_index(self, names) -> np.ndarray:
        """Positions of the named inputs (for :meth:`set_input_values`); names as in the port table."""
        return self._index(self._in_pos, names, "input")

    def output_index(self, names) -> np.ndarray:
        """Positions of the named outputs (for :meth:`get_output_values`)."""
        return self._index(self._out_pos, names, "output")

    def set_input_values(self, index: np.ndarray, values: np.ndarray) -> None:
        self._u[index] = values

    def get_output_values(self, index: np.ndarray) -> np.ndarray:
        return self._y[index].copy()

    def set_inputs(self, values: Mapping[str, float]) -> None:
        for k, v in values.items():
            i = self._in_pos.get(k)
            if i is None:
                raise KeyError(f"{self.name}: no input named {k!r}")
            self._u[i] = float(v)

    def get_outputs(self, names: Sequence[str] | None = None) -> np.ndarray:
        if names is None:
            return self._y.copy()
        return self._y[[self._out_pos[n] for n in names]]

    def outputs_dict(self) -> dict[str, float]:
        return dict(zip(self._out_names, self._y.tolist()))

    # state: subclasses list their mutable attributes in _STATE; inputs and outputs are always part of it
    _STATE: tuple[str, ...] = ()

    def save_state(self) -> Any:
        st = {k: _copy(getattr(self, k)) for k in self._STATE}
        st["_u"] = self._u.copy()
        st["_y"] = self._y.copy()
        return st

    def restore_state(self, state: Any) -> None:
        for k in self._STATE:
            setattr(self, k, _copy(state[k]))
        # into the arrays the component has: whoever holds them (an FMU's C wrapper, see ``direct_ports``)
        # keeps holding the inputs and outputs, with nothing to bind again after a rollback
        self._u[...] = state["_u"]
        self._y[...] = state["_y"]


def _rail_index(comp: _Base, n_axles: int, outputs: bool) -> dict[str, np.ndarray]:
    """Index arrays [n_axles, 2] of the rail-motion ports and [n_axles, 2, 2 (y, z), 6] of the rail model."""
    resolve = comp.output_index if outputs else comp.input_index
    motion = {q: resolve([[f"ws{k + 1}_{side}_rail_{q}" for side in SIDES] for k in range(n_axles)])
              for q in ("y", "z", "vy", "vz")}
    terms = [t[0] for t in P.RAIL_MODEL_TERMS]
    model = resolve([[[[f"ws{k + 1}_{side}_rail_{t.format(d=d)}" for t in terms] for d in ("y", "z")]
                      for side in SIDES] for k in range(n_axles)])
    return {**motion, "model": model}


_POWERS = np.arange(4.0)


def _dynamics_attribute(name: str, doc: str) -> property:
    return property(lambda self: getattr(self.dyn, name), lambda self, v: setattr(self.dyn, name, v), doc=doc)


# ----------------------------------------------------------------------------------------------------------
class VehicleSubsystem(_Base):
    """The 27-DOF vehicle with wheel–rail contact inside (paper §2.1, §2.3; Eqs. 2, 5–8), or with the setting
    ``wheelset_yaw = true`` the 31-DOF option with wheel-set yaw (the yaw DOFs are internal: same ports).

    Inputs: rail-head motions at the eight contact points (with ``coupling = "predictive"`` also the track's
    rail-head model of the coming step), the three aerodynamic loads and the coupler forces at the car body's
    two coupler points (0 when no coupler is connected; :mod:`railcosim.models.coupler`): with the predictive
    coupling the values at the communication point t (FMI), with the paper's iterated scheme the values for the
    end of the macro step (t + h), which its master iterates. Outputs: wheel-on-rail forces (Eq. 7), axle and
    car-body positions, car-body motions for assessment, the motions of the two coupler points. Gravity is
    applied as a constant load and the initial state is the static equilibrium on the initial rail position under
    the initial aerodynamic loads, so the reported displacements are relative to the static equilibrium without
    wind (the paper's Eq. 2).
    """

    name = "vehicle"

    @classmethod
    def specs(cls):
        from .contact import CONTACT_SPECS
        from .vehicle import VEHICLE_SPECS

        return list(VEHICLE_SPECS) + list(CONTACT_SPECS)

    SETTINGS = (
        Setting("speed_m_s", float, 160.0 / 3.6, "m/s", "vehicle running speed V_T (paper §5.4: 160 km/h)", 0.1, 150.0),
        Setting("x0_carbody_m", float, 30.0, "m", "car-body position along the track at the start time", 0.0),
        HHT_ALPHA,
        COUPLING,
        Setting("newton_tolerance", float, 1e-7, "1",
                "relative tolerance of the Newton iteration on the vehicle's Eq. 2 with contact forces, on the "
                "displacement increment and the wheel forces relative to their size (1e-7: about 0.01 N of wheel "
                "force and 1e-12 m of approach); the predictive step tests the estimated error of the iterate "
                "(Hairer & Wanner's θ/(1 − θ)·correction), the iterated scheme's step the last correction",
                1e-14, 1e-3),
        Setting("newton_max_iterations", int, 30, "1", "maximum Newton iterations per vehicle step", 1, 200),
        Setting("wheel_profile_file", str, "", "-",
                "two-column wheel profile point file (mm; models.profiles.read_profile); empty: S1002 (EN 13715)"),
        Setting("rail_profile_file", str, "", "-",
                "two-column rail profile point file (mm; models.profiles.read_profile); empty: 60E1"),
        Setting("contact_spin", str, "nominal", "-",
                "wheel-set spin in the longitudinal creepage (models.contact): 'nominal' spins every wheel-set at "
                "V/r_ref, the paper's model (no spin DOF); 'free-rolling' takes the spin from the balance of the "
                "longitudinal creep moments about the axle (quasi-static), so a displaced wheel-set carries no net "
                "braking force", choices=("nominal", "free-rolling")),
        Setting("wheelset_yaw", bool, DEFAULT_WHEELSET_YAW, "-",
                "the vehicle model: false, the paper's 27 DOF (no wheel-set yaw, so no hunting); true, the 31-DOF "
                "option with the wheel-set yaws, their primary longitudinal suspension, the secondary longitudinal "
                "springs and the yaw dampers (models.vehicle, parameters of YAW_SPECS) and the yaw terms of the "
                "creepages and the creep forces' yaw moment in the contact (models.contact); same ports"),
        Setting("contact_smoothing_m", float, 1.0e-3, "m",
                "standard deviation of the Gaussian that spreads the rigid-profile contact-point jumps of the "
                "contact tables (ContactGeometry.smoothed): a fraction of the contact patch's lateral semi-axis "
                "(about 9 mm at the static load); 0 keeps the rigid-profile tables", 0.0, 0.005),
        *COUPLER_POINT_SETTINGS,
        ALIGNMENT,
    )

    def make_ports(self):
        return P.vehicle_ports()

    @staticmethod
    def _profiles(values):
        """The wheel and rail profiles named by the settings (None: the built-in S1002 / 60E1)."""
        from .profiles import read_profile

        wheel = read_profile(values["wheel_profile_file"], "wheel") if values["wheel_profile_file"] else None
        rail = read_profile(values["rail_profile_file"], "rail") if values["rail_profile_file"] else None
        return wheel, rail

    @classmethod
    def check(cls, values, origin):
        from .errors import InputError

        try:
            cls._profiles(values)
        except InputError as exc:
            return [f"{origin}: {p}" for p in exc.problems]
        al, problems = _read_alignment(values, origin)
        if al is not None:
            from .vehicle_dynamics import curving_problem

            msg = curving_problem(al, bool(values["wheelset_yaw"]), origin)
            problems += [msg] if msg else []
        return problems

    _STATE = ("step_index", "t", "t0")

    def setup(self, start_time: float = 0.0) -> None:
        from .vehicle_dynamics import VehicleDynamics

        wheel, rail = self._profiles(self.values)
        self.dyn = VehicleDynamics(self.values, self.name, wheel, rail)
        self._kernels: dict[float, Any] = {}  # the compiled predictive step per step size (None: numpy)
        self.t0 = float(start_time)
        self.t = self.t0
        self.step_index = 0
        self.predictive = self.values["coupling"] == "predictive"
        self._build_index()
        self._y[self._o_P0] = self.P0
        self._y[self._o_QS] = self.P0
        self._update_kinematic_outputs(self.t0)

    # the dynamics' state as attributes of the subsystem (views of its buffer; assigning copies into it)
    X = _dynamics_attribute("X", "displacements from the static equilibrium without wind's reference [m, rad]")
    V = _dynamics_attribute("V", "velocities [m/s, rad/s]")
    A = _dynamics_attribute("A", "accelerations [m/s², rad/s²]")
    Fnl = _dynamics_attribute("Fnl", "generalized contact forces [N, N m]")
    Fext = _dynamics_attribute("Fext", "generalized external loads [N, N m]")
    X_static = _dynamics_attribute("X_static", "the static equilibrium without wind [m, rad]")
    F_wheel = _dynamics_attribute("F_wheel", "wheel-on-rail (Fy, Fz) at the current time [N] [4, 2, 2]")

    def __getattr__(self, name: str):
        """The dynamics' model, contact and solvers (``model``, ``contact``, ``ws_idx``, ``n``, ``_contact``, …)
        as the subsystem's, once set up."""
        dyn = self.__dict__.get("dyn")
        if dyn is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(dyn, name)

    def save_state(self):
        st = super().save_state()
        st["dynamics"] = self.dyn.save()
        return st

    def restore_state(self, state):
        super().restore_state(state)
        self.dyn.restore(state["dynamics"])

    def _build_index(self) -> None:
        """Index arrays of every port the step reads or writes (resolved once from the port table)."""
        self._i_rail = _rail_index(self, 4, outputs=False)
        self._i_aero = self.input_index([n for n, *_ in P.AERO_PORT_DEFS] + self._coupler_force_names)
        o = self.output_index
        self._o_F = o([[[f"ws{w + 1}_{side}_F{d}" for d in ("y", "z")] for side in SIDES] for w in range(4)])
        self._o_N = o([[f"ws{w + 1}_{side}_N" for side in SIDES] for w in range(4)])
        self._o_P0 = o([[f"ws{w + 1}_{side}_Fy_static" for side in SIDES] for w in range(4)])
        self._o_QS = o([[f"ws{w + 1}_{side}_Fy_quasi_static" for side in SIDES] for w in range(4)])
        self._o_wsx = o([f"ws{w + 1}_x" for w in range(4)])
        self._o_wsvx = o([f"ws{w + 1}_vx" for w in range(4)])
        self._o_wsYZ = o([[f"ws{w + 1}_{d}" for d in ("Y", "Z")] for w in range(4)])
        i = self.model.dof_index
        self._o_cb = o(["carbody_Y", "carbody_Z", "carbody_roll"])
        self._d_cb = np.array([i("carbody.Y"), i("carbody.Z"), i("carbody.roll")])
        self._o_cba = o(["carbody_aY", "carbody_aZ"])
        self._d_cba = np.array([i("carbody.Y"), i("carbody.Z")])
        self._d_wsYZ = self.ws_idx[:, :2]
        self._o_scalar = {n: self._out_pos[n] for n in ("x_carbody", "vx_carbody", "lift_off", "newton_iterations")}
        self._o_coupler_d = o([f"{end}_coupler_{a}" for end in P.COUPLER_ENDS for a in P.COUPLER_AXES])
        self._o_coupler_v = o([f"{end}_coupler_v{a}" for end in P.COUPLER_ENDS for a in P.COUPLER_AXES])

    # --- helpers ----------------------------------------------------------------------------------------
    def _rail(self):
        """The rail-head motion inputs (y, z, vy, vz), each [4, 2]."""
        u, ix = self._u, self._i_rail
        return u[ix["y"]], u[ix["z"]], u[ix["vy"]], u[ix["vz"]]

    _coupler_force_names = [f"{end}_coupler_F{a}" for end in P.COUPLER_ENDS for a in P.COUPLER_AXES]

    def _aero_inputs(self) -> np.ndarray:
        """The external inputs (:meth:`VehicleDynamics.loads`): aerodynamic loads, coupler forces [9]."""
        return self._u[self._i_aero]

    def _positions(self, t: float):
        x_cb = float(self.values["x0_carbody_m"]) + self.speed * (t - self.t0)
        return x_cb, self.model.wheelset_positions(x_cb)

    def _update_kinematic_outputs(self, t: float) -> None:
        x_cb, x_ws = self._positions(t)
        y, o = self._y, self._o_scalar
        y[o["x_carbody"]] = x_cb
        y[o["vx_carbody"]] = self.speed
        y[self._o_wsx] = x_ws
        y[self._o_wsvx] = self.speed
        # coupler points: displacement from the static equilibrium without wind, and velocity
        y[self._o_coupler_d] = self._coupler_rows @ (self.X - self.X_static)
        y[self._o_coupler_v] = self._coupler_rows @ self.V

    def _update_quasi_static(self, t: float) -> None:
        """The quasi-static wheel loads at the car body's position at ``t`` (only on an alignment; P0 else)."""
        if self.dyn.curve is not None:
            self._y[self._o_QS] = self.dyn.quasi_static_wheel_loads(self._positions(t)[0])

    def _update_outputs(self, W: np.ndarray, N: np.ndarray) -> None:
        """Outputs of the current state: ``W`` [4, 2, 2] the wheels' (Fy, Fz) on the rails, ``N`` [4, 2] normal forces."""
        d = self.X - self.X_static
        y = self._y
        y[self._o_cb] = d[self._d_cb]
        y[self._o_cba] = self.A[self._d_cba]
        y[self._o_wsYZ] = d[self._d_wsYZ]
        self.F_wheel = W
        y[self._o_F] = W
        y[self._o_N] = N
        y[self._o_scalar["lift_off"]] = float(np.count_nonzero(~(N > 0.0)))

    # --- life cycle ---------------------------------------------------------------------------------------
    def initialize(self) -> None:
        """The state the run starts from (:meth:`VehicleDynamics.start`: the static equilibrium without wind on
        the initial rail position, the reference of the reported displacements, then under the initial
        external loads) and its outputs."""
        x_cb = self._positions(self.t)[0]
        self.dyn.set_alignment(x_cb, x_cb)  # the curve's loads at the start (nothing on straight track)
        res = self.dyn.start(self._rail(), self._aero_inputs())
        self._update_outputs(np.stack([res.Fy, res.Fz], axis=-1), res.N)
        self._update_kinematic_outputs(self.t)
        self._update_quasi_static(self.t)

    def do_step(self, t: float, h: float) -> None:
        if self.dyn.curve is not None:  # the alignment's loads at t and t + h (prescribed motion along the track)
            self.dyn.set_alignment(self._positions(t)[0], self._positions(t + h)[0])
        if self.predictive:
            kernel = self._kernels.get(h, False)
            if kernel is False:
                kernel = self._kernels[h] = self._make_kernel(h)
            if kernel is not None:  # the compiled step writes the outputs too
                self._advance_compiled(kernel, t + h)
                self.step_index += 1
                self.t = t + h
                self._update_quasi_static(self.t)
                return
            res, iters = self.dyn._advance_predictive(h, self._aero_inputs(), self._u[self._i_rail["model"]])
        else:
            rail = self._rail()
            res, iters = self.dyn._advance(h, rail, self.dyn.loads(self._aero_inputs(), at_end=True), 0)
            res = (np.stack([res.Fy, res.Fz], axis=-1), res.N)
        self.step_index += 1
        self.t = t + h
        self._update_outputs(*res)
        self._y[self._o_scalar["newton_iterations"]] = float(iters)
        self._update_kinematic_outputs(self.t)
        self._update_quasi_static(self.t)

    def _make_kernel(self, h: float):
        """The compiled predictive step for step size ``h`` bound to this vehicle's arrays
        (:class:`railcosim.models.kernels.VehicleKernel`), or None where the numpy reference runs: kernels not
        wanted or not available (:func:`railcosim.models.kernels.status`), or the free-rolling spin."""
        from . import kernels

        lib = kernels.library()
        if lib is None or self.contact.free_rolling:
            return None
        co = self._integrator(h).coef
        ops = self._predictive_ops(h)
        c = self.contact
        return kernels.VehicleKernel(
            lib, n=self.n, k=self.ws_idx.shape[1], yaw=int(self.model.wheelset_yaw),
            max_iter=int(self.values["newton_max_iterations"]), ncell=c._n, alpha=co.alpha, c0=co.c0, c1=co.c1,
            c2=co.c2, c3=co.c3, c4=co.c4, c5=co.c5, dt=co.dt, speed=self.speed,
            tol=float(self.values["newton_tolerance"]), chord_rate=self.CHORD_RATE, y0=c._y0, inv_dy=c._inv_dy,
            r_ref=c.r_ref, mu_inv=1.0 / c.mu, cells=c._cells, iw=self.ws_idx, K=self.model.K, B_V=ops.B_V,
            B_A=ops.B_A, K_hat=-ops.neg_K_hat, neg_K_hat=ops.neg_K_hat, ext_L=self._aero_L, gravity=self.gravity,
            u=self._u, i_ext=self._i_aero, i_model=self._i_rail["model"], st=self._st, y=self._y,
            x0=float(self.values["x0_carbody_m"]), t0=self.t0,
            ws_off=self.model.wheelset_positions(0.0), cp_rows=self._coupler_rows, o_cb=self._o_cb, d_cb=self._d_cb,
            o_cba=self._o_cba, d_cba=self._d_cba, o_wsYZ=self._o_wsYZ, d_wsYZ=self._d_wsYZ, o_F=self._o_F,
            o_N=self._o_N, o_wsx=self._o_wsx, o_wsvx=self._o_wsvx, o_cd=self._o_coupler_d, o_cv=self._o_coupler_v,
            o_scalar=[self._o_scalar[k] for k in ("x_carbody", "vx_carbody", "lift_off", "newton_iterations")])

    def _advance_compiled(self, kernel, t_out: float) -> None:
        """:meth:`_advance_predictive` and the outputs of :meth:`do_step` by the compiled kernel (the same
        iteration on the same state buffer)."""
        it = kernel.step(t_out)
        if it < 0:
            from .hht import ConvergenceError

            n = int(self.values["newton_max_iterations"])
            cx, cf = kernel.diag
            raise ConvergenceError(f"{self.name}: predictive contact Newton did not converge in {n} chord "
                                   f"and {n} Newton iterations (last corrections {cx:.3e} m, {cf:.3e} N)")

    def static_wheel_load(self) -> float:
        """Mean static wheel load P0 (N) from gravity."""
        return float(np.mean(self.P0))


# ----------------------------------------------------------------------------------------------------------
from .irregularity import DEFAULT_IRREGULARITY_MODEL, IRREGULARITY_MODELS, PARTS, SPECTRUM_NAMES  # noqa: E402

_SPECTRA = SPECTRUM_NAMES + ("none",)

_IRREGULARITY_SETTINGS = (
    Setting("irregularity_spectrum", str, "china_trunk", "-",
            "rail irregularity PSD: china_trunk (paper Eq. 28), fra_class1..6, german_low, german_high, or none",
            choices=_SPECTRA),
    Setting("irregularity_seed", int, 2006, "1", "seed of the random phases of Eq. 9", 0),
    Setting("irregularity_lambda_min_m", float, 1.0, "m", "shortest wavelength of the irregularity band", 0.01),
    Setting("irregularity_lambda_max_m", float, 50.0, "m", "longest wavelength of the irregularity band", 0.1),
    Setting("irregularity_dx_m", float, 0.25, "m", "sampling interval of the generated irregularity", 0.001, 5.0),
    Setting("irregularity_model", str, DEFAULT_IRREGULARITY_MODEL, "-",
            "how the two rails are composed: correlated (mean profiles plus cross-level and gauge from their "
            "spectra), mean_difference, or independent (the former generation); models.irregularity",
            choices=IRREGULARITY_MODELS),
    Setting("irregularity_gauge_spectrum", str, "", "-",
            "set whose gauge spectrum is used (empty: the set's own; china_trunk has none and uses german_high)",
            choices=("",) + SPECTRUM_NAMES),
    Setting("irregularity_file", str, "", "-",
            "measured irregularities (CSV: x and the four rails with units, models.irregularity."
            "read_irregularities_file); when given, the spectrum settings are not used"),
) + tuple(
    Setting(f"irregularity_{part}", bool, True, "-", f"include the {text} in the rails (switch for studies)")
    for part, text in zip(PARTS, ("mean vertical profile", "mean alignment", "cross-level", "gauge variation"))
)


class _TrackBase(_Base):
    """Irregularities, positions and the port table shared by the elastic and rigid tracks.

    Input-time convention: the axle positions and speeds are the values at the communication point t (they
    are prescribed: the track extrapolates them, x(t + h) = x(t) + vx·h); the wheel forces are the forces
    at t with ``coupling = "predictive"`` and at t + h with ``"iterated"``."""

    @classmethod
    def check(cls, values, origin):
        from .errors import InputError
        from .irregularity import check_band, read_irregularities_file

        _, align = _read_alignment(values, origin)
        if align:
            return align
        if values["irregularity_file"]:
            try:
                read_irregularities_file(values["irregularity_file"])
            except InputError as exc:
                return [f"{origin}: irregularity_file: {p}" for p in exc.problems]
            return []
        if values["irregularity_spectrum"] == "none":
            return []
        return check_band((values["irregularity_lambda_min_m"], values["irregularity_lambda_max_m"]),
                          values["irregularity_dx_m"], origin)

    def __init__(self, values, name=None, n_axles: int | None = None):
        self.n_axles = int(n_axles if n_axles is not None else values.get("n_axles", 4))
        super().__init__(values, name)

    def make_ports(self):
        return P.track_ports(self.n_axles)

    def _setup_irregularities(self, length_m: float) -> None:
        from .errors import InputError
        from .irregularity import generate_irregularities, read_irregularities_file

        v = self.values
        self.irregularity = None
        parts = {p: bool(v[f"irregularity_{p}"]) for p in PARTS}
        if v["irregularity_file"]:
            irr = read_irregularities_file(v["irregularity_file"])
            if irr.x0 > 1e-9 or irr.x_end < length_m - 1e-9:
                raise InputError(f"{v['irregularity_file']}: x: covers {irr.x0:g}..{irr.x_end:g} m, expected at "
                                 f"least the track, 0..{length_m:g} m")
            self.irregularity = irr.with_parts(parts)
        elif v["irregularity_spectrum"] != "none":
            self.irregularity = generate_irregularities(
                v["irregularity_spectrum"], length_m, float(v["irregularity_dx_m"]),
                (float(v["irregularity_lambda_min_m"]), float(v["irregularity_lambda_max_m"])),
                int(v["irregularity_seed"]), model=v["irregularity_model"], parts=parts,
                gauge_spectrum=v["irregularity_gauge_spectrum"])
        self.sides = np.tile(np.array([0, 1]), self.n_axles)
        k = range(1, self.n_axles + 1)
        self._i_x = self.input_index([f"ws{i}_x" for i in k])
        self._i_vx = self.input_index([f"ws{i}_vx" for i in k])
        self._i_F = self.input_index([[f"ws{i}_{side}_F{d}" for side in SIDES] for i in k for d in ("y", "z")])
        self._i_F = self._i_F.reshape(self.n_axles, 2, 2).transpose(0, 2, 1)  # [axle, side, dir]
        self._o = _rail_index(self, self.n_axles, outputs=True)
        self._i_Fp = self._i_F.transpose(2, 0, 1)  # [plane (vertical, lateral), axle, side]
        o = self._o
        # rail motion [(X, V), plane, axle, side] and rail model [term, plane, axle, side] (one write each)
        self._o_motion = np.array([[o["y"], o["z"]], [o["vy"], o["vz"]]])
        self._o_model = o["model"].transpose(3, 2, 0, 1)
        self.h = float(self.values["communication_step_s"])
        self._irr_table = None if self.irregularity is None else self.irregularity.power_series()

    def _positions(self):
        """Contact-point positions [2 n_axles] at t and the speeds (inputs, values at t)."""
        return np.repeat(self._u[self._i_x], 2), np.repeat(self._u[self._i_vx], 2)

    def _forces(self):
        """Wheel forces (Fy, Fz), each [2 n_axles] (axle-major, left then right)."""
        F = self._u[self._i_F]
        return F[..., 0].reshape(-1), F[..., 1].reshape(-1)

    def _check_on_track(self, xs):
        if xs.min() < 0.0 or xs.max() > self.length_m:
            raise ValueError(f"{self.name}: an axle at x = {xs.min():.2f}..{xs.max():.2f} m is off the track "
                             f"(0..{self.length_m:.2f} m)")

    def _check_step(self, h: float) -> None:
        if self.values.get("coupling") == "predictive" and abs(h - self.h) > 1e-9 * self.h:
            raise ValueError(f"{self.name}: doStep with h = {h:g} s, but the predictive rail model is published "
                             f"for communication_step_s = {self.h:g} s: set that parameter to the master's step")

    def _irregularity_at(self, xs, vxs):
        n = xs.size
        if self.irregularity is None:
            z = np.zeros(n)
            return z, z.copy(), z.copy(), z.copy()
        ry, rz, dry, drz = self.irregularity.evaluate(xs, np.resize(self.sides, n))
        return ry, rz, dry * vxs, drz * vxs

    def _irregularity_axles(self, xs: np.ndarray, vx: np.ndarray, bounds: tuple[float, float] | None = None
                            ) -> np.ndarray:
        """Irregularities under the axles ``xs`` [sets, n_axles] [m] moving at ``vx`` [m/s]:
        [set, (displacement [m], rail-head velocity V·dr/dx [m/s]), plane (vertical, lateral), axle, side]
        (the values of :meth:`Irregularities.evaluate`, from the cubic coefficients of each grid interval);
        ``bounds``: the smallest and the largest of ``xs``, when known."""
        sets, k = xs.shape
        if self._irr_table is None:
            return np.zeros((sets, 2, 2, k, 2))
        coef, x0, x_end, dx = self._irr_table
        lo, hi = bounds if bounds is not None else (float(xs.min()), float(xs.max()))
        if lo < x0 - 1e-9 or hi > x_end + 1e-9:
            raise ValueError(f"irregularity requested at x = {lo:.3f}..{hi:.3f} m, outside the generated profile "
                             f"{x0:.3f}..{x_end:.3f} m")
        s = (xs - x0) / dx
        i = s.astype(np.intp)  # s > −1e−9: truncation is the floor of the grid interval
        if hi >= x_end - dx:
            np.minimum(i, coef.shape[0] - 1, out=i)
        t = s - i
        # coef[interval] = (row (plane, side), (value, slope)) [8, 4 (t⁰..t³)]
        r = np.matmul(coef[i], np.power(t[..., None], _POWERS)[..., None])  # [sets, k, 8, 1]
        r = r.reshape(sets, k, 2, 2, 2).transpose(0, 4, 2, 1, 3)
        r[:, 1] *= vx[:, None]
        return r

    def _set_rail_outputs(self, y, z, vy, vz):
        o, out = self._o, self._y
        shape = (self.n_axles, 2)
        out[o["y"]] = y.reshape(shape)
        out[o["z"]] = z.reshape(shape)
        out[o["vy"]] = vy.reshape(shape)
        out[o["vz"]] = vz.reshape(shape)

    def _set_rail_model(self, terms):
        """Write the rail model: ``terms`` [2 n_axles, 2 (y, z), 6] in the order of ports.RAIL_MODEL_TERMS."""
        self._y[self._o["model"]] = terms.reshape(self.n_axles, 2, 2, 6)


_TRACK_SETTINGS = (
    Setting("n_axles", int, 4, "1", "number of axles loading the track (4 per vehicle)", 1, P.MAX_AXLES),
    COUPLING,
    COMMUNICATION_STEP,
    ALIGNMENT,
)


class TrackSubsystem(_TrackBase):
    """Two rails as Euler–Bernoulli beams on the discrete three-layer foundation (paper §2.2, Eqs. 3–4),
    integrated with the linear HHT-α method in two decoupled planes on a moving window
    (:mod:`railcosim.models.track_dynamics`), loaded by the wheel-on-rail forces through Hermite shape
    functions; outputs rail-head motions plus irregularities and, with the predictive coupling, the rail-head
    response model of the coming step."""

    name = "track"

    @classmethod
    def specs(cls):
        from .track import TRACK_SPECS

        return list(TRACK_SPECS)

    SETTINGS = (
        Setting("n_sleepers", int, 2001, "1", "number of sleeper stations (paper §5.1: 2001 over 1090 m)", 3),
        HHT_ALPHA,
        Setting("window_length_m", float, 60.0, "m",
                "length of the moving window of track that is integrated (0: the whole track); the window keeps "
                "window_lead_m of track ahead of the leading axle and must hold the train with a wake behind it "
                "(60 m: 22 m behind the paper's car; against the full 2001-sleeper track, 8 s of the paper's case: "
                "Q/P, dP/P0, Sperling and car-body maxima within 2.1e-9, benchmarks/bench_track_window.py)", 0.0),
        Setting("window_lead_m", float, 20.0, "m",
                "track kept ahead of the leading axle in the moving window; the window moves by whole sleeper "
                "bays when less is left (20 m: 25 decay lengths 1/beta = 0.8 m of a wheel load's near field)", 5.0),
    ) + _TRACK_SETTINGS + _IRREGULARITY_SETTINGS

    _STATE = ("t", "f_held", "first", "origin")

    # the step's control state in arrays a compiled kernel can hold (assigning copies into them)
    origin = property(lambda self: int(self._ctl[0]), lambda self, v: self._ctl.__setitem__(0, v),
                      doc="first station of the moving window")
    first = property(lambda self: bool(self._ctl[1]), lambda self, v: self._ctl.__setitem__(1, float(bool(v))),
                     doc="the next step is the first after the static initialisation")
    @property
    def f_held(self) -> np.ndarray:
        """(vertical, lateral) forces [plane, axle, side] [N] held since the last input."""
        return self._f_held

    @f_held.setter
    def f_held(self, value) -> None:
        value = np.asarray(value, dtype=float)
        if value.shape == self._f_held.shape:
            self._f_held[...] = value  # in place: the compiled kernel holds this array
        else:  # a stepper of another layout (benchmarks/bench_track_step.py's per-plane reference)
            self._f_held = value.copy()

    def setup(self, start_time: float = 0.0) -> None:
        from .track import TRACK_SPECS, TrackModel
        from .track_dynamics import window_stations

        self._ctl = np.zeros(2)
        self._f_held = np.zeros((2, self.n_axles, 2))
        params = {s.name: self.values[s.name] for s in TRACK_SPECS}
        self.n_total = int(self.values["n_sleepers"])
        self.spacing = float(params["sleeper_spacing_m"])
        self.length_m = self.spacing * (self.n_total - 1)
        self._setup_irregularities(self.length_m)
        self.alpha = float(self.values["hht_alpha"])
        self.n_win = window_stations(float(self.values["window_length_m"]), self.spacing, self.n_total)
        window = TrackModel(params, n_sleepers=self.n_win)
        self.model = window
        self._make_stepper(params, window)
        self.t = float(start_time)
        self.origin = 0  # first station of the window
        # (vertical, lateral) forces [plane, axle, side] held since the last input
        self.f_held = np.zeros((2, self.n_axles, 2))
        self.first = True
        self.predictive = self.values["coupling"] == "predictive"
        self._xs = np.empty((3, self.n_axles))  # axle positions at T, T + h, T + 2h
        self._kernel = self._make_kernel() if self.predictive else None

    def _make_kernel(self):
        """The compiled predictive step bound to this window's arrays (:class:`railcosim.models.kernels.TrackKernel`),
        or None where the numpy reference runs (kernels not wanted or not available, or a window factorised
        otherwise than by banded Cholesky)."""
        from . import kernels
        from .track_dynamics import PlaneOperators

        lib = kernels.library()
        win = getattr(self, "win", None)
        if lib is None or type(win).__name__ != "TrackWindow" or win.hht.solver.kind != "banded-cholesky":
            return None
        A = win.hht._rhs_op
        irr = self._irr_table
        co = win.coef
        return kernels.TrackKernel(
            lib, k=self.n_axles, n=win.n, n_st=win.n_st, n_win=self.n_win, n_total=self.n_total, m=win.m,
            max_offset=PlaneOperators.MAX_OFFSET, u_band=win.hht.solver.u, np_=win.np_, off=win._off, cnt=win._cnt,
            has_irr=int(irr is not None), n_int=0 if irr is None else irr[0].shape[0], h=self.h, spacing=self.spacing,
            lead=float(self.values["window_lead_m"]), length_m=self.length_m, alpha=co.alpha, c0=co.c0, c1=co.c1,
            irr_x0=0.0 if irr is None else irr[1], irr_x_end=0.0 if irr is None else irr[2],
            irr_dx=1.0 if irr is None else irr[3], u=self._u, i_x=self._i_x, i_vx=self._i_vx, i_F=self._i_Fp,
            y=self._y, o_motion=self._o_motion, o_model=self._o_model, S=win.S, F=win.F, f_held=self._f_held,
            ctl=self._ctl, pt_base=win._pt_base, corr_ops=win._corr_ops, corr_z=win._corr_z, corr=win._corr,
            update=win._update, herm=win._hermite_coef, a_indptr=A.indptr, a_indices=A.indices, a_data=A.data,
            fac=win.hht.solver._fac.T, inv_diag=1.0 / win.hht.solver._fac[-1], nv=win.nv, tab=win._tab_dyn, irr=np.zeros(32) if irr is None else irr[0])

    # --- window ---------------------------------------------------------------------------------------------
    def _place_window(self, x_front: float) -> None:
        """Station ``origin`` such that ``window_lead_m`` of track lies ahead of ``x_front`` (within the track)."""
        if self.n_win >= self.n_total:
            return
        lead = float(self.values["window_lead_m"])
        want = int(math.ceil((x_front + lead) / self.spacing)) - (self.n_win - 1)
        want = min(max(want, 0), self.n_total - self.n_win)
        if want > self.origin:
            self._shift_window(want - self.origin)
            self.origin = want

    def _make_stepper(self, params, window) -> None:
        """The window's time stepper: both planes stacked in one banded system (:class:`TrackWindow`)."""
        from .track_dynamics import PLANES, PlaneOperators, TrackWindow

        self.win = TrackWindow(window, self.h, self.alpha,
                               [PlaneOperators(params, pl, self.h, self.alpha) for pl in PLANES])

    def _shift_window(self, stations: int) -> None:
        """Move the stepper's window ``stations`` sleeper bays forward."""
        self.win.shift(stations)

    def _axles(self, h: float, sets: int):
        """Axle positions [sets, n_axles] at T, T + h, ... (the inputs at T extrapolated with the speeds, as
        x(T + h) = x(T) + vx·h) [m] and the speeds [m/s]."""
        u, xs = self._u, self._xs[:sets]
        vx = u[self._i_vx]
        vh = vx * h
        np.take(u, self._i_x, out=xs[0])
        for j in range(1, sets):
            np.add(xs[j - 1], vh, out=xs[j])
        return xs, vx

    def save_state(self):
        st = super().save_state()
        st["window"] = self.win.save()
        return st

    def restore_state(self, state):
        super().restore_state(state)
        self.win.restore(state["window"])

    # --- life cycle -------------------------------------------------------------------------------------------
    def initialize(self) -> None:
        """Static deflection under the wheel loads at t0, at rest; outputs and the rail model for t0 + h."""
        xs, vxs = self._axles(self.h, 2)
        self._check_on_track(xs[0])
        self.origin = 0
        self._place_window(float(xs[0].max() + 2.0 * vxs.max() * self.h))
        f = self._u[self._i_Fp]
        e, w = self.win.points(xs - self.origin * self.spacing)
        self.win.initialize_static(e[0], w[0], e[1], w[1], f)
        self.f_held = f
        self.first = True
        self._outputs(xs, vxs, e, w, static=True)

    def _outputs(self, xs, vxs, e, w, static: bool = False, bounds=None) -> None:
        """Rail motion at the axles ``xs[0]`` (state S1) and the rail model for ``xs[1]`` (S2); ``e``, ``w``
        their elements and weights in the window (:meth:`TrackWindow.values`); ``bounds``: the smallest and
        the largest of ``xs``, when known."""
        win, y = self.win, self._y
        if not self.predictive:
            vals = win.values(e[:1].repeat(2, axis=0), w[:1].repeat(2, axis=0))
            irr = self._irregularity_axles(xs[:1], vxs)
            y[self._o_motion] = vals[0] + irr[0]
            y[self._o_model] = 0.0
            return
        # rail-head values plus irregularities [set (S1 at T + h, S2 at T + 2h), (X, V), plane, axle, side]
        rail = win.values(e, w)
        rail += self._irregularity_axles(xs, vxs, bounds)
        y[self._o_motion] = rail[0]
        C = win.compliance(e, w, static_first=static)
        y[self._o_model[2:]] = C[:4]  # dF1, dF2, dF1v, dF2v
        # the constant terms: rail(T + 2h) less the response to the forces held, (dF1 + dF2)·f
        const = rail[1]
        const -= C[4:] * self.f_held
        y[self._o_model[:2]] = const

    def do_step(self, t: float, h: float) -> None:
        self._check_step(h)
        f = self._u[self._i_Fp]
        win = self.win
        if not self.predictive:
            # the paper's iterated scheme: the forces are the end-of-step values; one HHT step
            xs, vxs = self._axles(h, 2)
            self._check_on_track(xs[1])
            self._place_window(float(xs[1].max()))
            e, w = win.points(xs[1:] - self.origin * self.spacing)
            win.step_held(e[0], w[0], f)
            self.t = t + h
            return self._outputs(xs[1:], vxs, e, w)
        if self._kernel is not None and self._kernel.step() == 0:  # the compiled step, where it applies
            self.t = t + h
            return
        xs, vxs = self._axles(h, 3)
        (lo0, lo1, lo2), (hi0, hi1, hi2) = xs.min(axis=1).tolist(), xs.max(axis=1).tolist()
        if lo1 < 0.0 or hi1 > self.length_m:
            self._check_on_track(xs[1])
        self._place_window(hi2)
        x0, sp = self.origin * self.spacing, self.spacing
        inside = min(lo0, lo1, lo2) >= x0 and max(hi0, hi1, hi2) < x0 + sp * (self.n_win - 2)
        e, w = win.points(xs - x0, inside)
        # the axles at T and T + h far enough from the window's ends for the local columns (the test of
        # TrackWindow._local_ok on the elements, from the extreme positions: the floor is monotonic)
        local = (math.floor((min(lo0, lo1) - x0) / sp) >= win.m
                 and math.floor((max(hi0, hi1) - x0) / sp) + win.m + 1 <= win.n_st - 1)
        win.step_predictive(e, w, f, f - self.f_held, first=self.first, local=local)
        self.first = False
        self.f_held = f
        self.t = t + h
        self._outputs(xs[1:], vxs, e[1:], w[1:], bounds=(min(lo1, lo2), max(hi1, hi2)))


class RigidTrackSubsystem(_TrackBase):
    """The rigid track of the paper's Fig. 13: every track spring infinitely stiff, so the rail heads
    follow the irregularities exactly; same ports as :class:`TrackSubsystem` (its rail model: the
    irregularity at the end of the coming step, zero compliance)."""

    name = "track"

    @classmethod
    def specs(cls):
        return []

    SETTINGS = (
        Setting("track_length_m", float, 1090.0, "m", "track length (paper §5.1: 1090 m)", 1.0),
    ) + _TRACK_SETTINGS + _IRREGULARITY_SETTINGS

    _STATE = ("t",)

    def setup(self, start_time: float = 0.0) -> None:
        self.length_m = float(self.values["track_length_m"])
        self._setup_irregularities(self.length_m)
        self.t = float(start_time)
        self._xs = np.empty((2, self.n_axles))  # the axles now and at the end of the coming step
        self._kernel = self._make_kernel()

    def _outputs(self, x: np.ndarray, vx: np.ndarray, h: float) -> None:
        """Rail motion at the axles ``x`` [m] (the irregularities) and the rail model for the end of the coming
        step (the irregularity at x + vx·h, within the track; zero compliance), from the irregularities' cubic
        coefficients (:meth:`_irregularity_axles`, the values of ``Irregularities.evaluate``)."""
        self._check_on_track(x)
        xs = self._xs
        xs[0] = x
        np.minimum(x + vx * h, self.length_m, out=xs[1])
        r = self._irregularity_axles(xs, vx)  # [set, (value, velocity), plane, axle, side]
        y = self._y
        y[self._o_motion] = r[0]
        y[self._o_model[:2]] = r[1]
        y[self._o_model[2:]] = 0.0

    def _make_kernel(self):
        """The compiled step (:class:`railcosim.models.kernels.RigidKernel`), or None (the numpy reference)."""
        from . import kernels

        lib = kernels.library()
        if lib is None:
            return None
        irr = self._irr_table
        return kernels.RigidKernel(
            lib, k=self.n_axles, has_irr=int(irr is not None), n_int=0 if irr is None else irr[0].shape[0], h=self.h,
            length_m=self.length_m, irr_x0=0.0 if irr is None else irr[1], irr_x_end=0.0 if irr is None else irr[2],
            irr_dx=1.0 if irr is None else irr[3], u=self._u, i_x=self._i_x, i_vx=self._i_vx, y=self._y,
            o_motion=self._o_motion, o_model=self._o_model, irr=np.zeros(32) if irr is None else irr[0])

    def initialize(self) -> None:
        u = self._u
        if self._kernel is None or self._kernel.step(False) != 0:
            self._outputs(u[self._i_x], u[self._i_vx], self.h)

    def do_step(self, t: float, h: float) -> None:
        self._check_step(h)
        self.t = t + h
        if self._kernel is not None and self._kernel.step(True) == 0:
            return
        u = self._u
        vx = u[self._i_vx]
        self._outputs(u[self._i_x] + vx * h, vx, h)


# ----------------------------------------------------------------------------------------------------------
class WindSubsystem(_Base):
    """Steady and buffeting aerodynamic loads on the car body (paper §3, Eqs. 10–19, §5.2), or the EN 14067-6 gust.

    ``wind_model = "turbulent"`` (the paper, default): at setup the turbulent field u, w is simulated along
    the track (Eq. 19 by FFT); at each step the car body's position selects the turbulence by Taylor's
    frozen-turbulence hypothesis and Eqs. 16–17 give the loads at the end of the step.
    ``wind_model = "en14067-gust"``: the wind is the mean wind plus the deterministic gust of
    :mod:`railcosim.models.gust` (Eq. G1) at the car body's position and time, and the loads are the
    steady ones of the instantaneous relative wind (Eq. 13 with ū + gust); ``wind_u`` is the gust's part
    of the wind, ``wind_w`` is 0. Its inputs are the car body's position and speed at the communication
    point t (FMI): the position at t + h is x(t) + vx·h."""

    name = "wind"

    @classmethod
    def specs(cls):
        from .wind import WIND_SPECS

        return list(WIND_SPECS)

    SETTINGS = (
        Setting("mean_speed_m_s", float, 20.0, "m/s", "mean wind speed at the car body's mass centre, from the "
                "direction wind_angle_deg (paper §5.4: 20 m/s, normal to the track)", 0.0, 80.0),
        Setting("wind_angle_deg", float, 90.0, "deg", "angle between the direction of travel and the direction the "
                "wind comes from (90: normal to the track, the paper's; 0 head wind, 180 tail wind; the wind blows "
                "toward +z); sets the relative wind and yaw (railcosim.models.aero) and the turbulence's Taylor lag "
                "along the track (railcosim.models.wind)", 0.0, 180.0),
        WIND_MODEL,
        Setting("turbulence", bool, True, "-", "simulate the fluctuating wind (false: steady loads only; "
                "wind_model = 'turbulent' only)"),
        Setting("wind_seed", int, 1, "1", "seed of the random phases of Eq. 19", 0),
        Setting("coefficient_file", str, "", "-", "CSV table of aerodynamic coefficients vs yaw; empty: built-in default"),
        Setting("ramp_time_s", float, 2.0, "s",
                "the aerodynamic loads rise from zero over this time (half-cosine) so that the run starts from the "
                "static equilibrium without wind; 0 applies them at once (the vehicle then starts from the static "
                "equilibrium under the initial loads)", 0.0),
        Setting("load_interval_s", float, 0.0, "s",
                "interval at which the loads are computed, linearly interpolated in between (0: at every step, the "
                "default). 0.02 s computes them at the wind field's own 50 Hz (wind_sample_rate_Hz; its spectrum "
                "ends at 25 Hz): benchmarks/bench_comm_step.py measures what that changes in the indices", 0.0, 1.0),
        *GUST_SETTINGS,
        ALIGNMENT,
        Setting("wind_angle_reference", str, "track", "-",
                "on a curved alignment: 'track', wind_angle_deg is the angle to the local track everywhere (the "
                "convention of EN 14067-6's characteristic wind curves); 'ground', the wind's direction is fixed in "
                "the ground at wind_angle_deg to the track at the alignment's first station, so its angle to the "
                "track follows the heading along a curve (models.wind.local_wind_angle; the turbulence's Taylor lag "
                "keeps the first station's angle)", choices=("track", "ground")),
    )

    _STATE = ("t", "t0", "gust", "_gust_placed", "_held")

    @classmethod
    def check(cls, values, origin):
        from .aero import load_coefficients
        from .errors import InputError
        from .gust import gust_problems

        problems = gust_problems(values, origin)
        try:
            load_coefficients(values["coefficient_file"] or None)
        except InputError as exc:
            problems += [f"{origin}: coefficient_file: {p}" for p in exc.problems]
        al, found = _read_alignment(values, origin)
        problems += found
        if not problems and al is not None:
            from .wind import wind_angle_range_problem

            msg = wind_angle_range_problem(float(values["wind_angle_deg"]), values["wind_angle_reference"], al,
                                           al.start_m, al.end_m, origin)
            problems += [msg] if msg else []
        return problems

    def make_ports(self):
        return P.wind_ports()

    def setup(self, start_time: float = 0.0) -> None:
        from .aero import AeroModel, load_coefficients
        from .alignment import alignment_from_setting
        from .wind import simulate_wind_field

        v = self.values
        self.aero = AeroModel(v, load_coefficients(v["coefficient_file"] or None), float(v["wind_angle_deg"]))
        al = alignment_from_setting(v.get("alignment", ""), self.name)
        # a ground-fixed wind direction on a curved alignment: the angle to the local track follows the heading
        self._ground = al if v.get("wind_angle_reference") == "ground" and al is not None and not al.straight else None
        self.mean = float(v["mean_speed_m_s"])
        self.field = None
        self.gust = None
        self._gust_placed = True
        self.t = float(start_time)
        self.t0 = float(start_time)
        self._gust_model = v["wind_model"] == "en14067-gust"
        if self._gust_model:
            from .errors import InputError
            from .gust import gust_from_values, gust_run_problems

            problems = gust_run_problems(v, self.t0, None, self.name)
            if problems:
                raise InputError(problems)
            fixed = v["gust_centre"] == "fixed"
            # the car-body centred gust is placed at the first step, from the inputs then (see _place_gust)
            self.gust = gust_from_values(v, self.mean, float(v["gust_peak_position_m"]) if fixed else math.nan,
                                         self.name)
            self._gust_placed = fixed
        elif v["turbulence"] and self.mean > 0.0:
            # computed as the car body reaches its points (models.wind.LazyWindField: the same values)
            self.field = simulate_wind_field(self.mean, None, None, None, int(v["wind_seed"]), v,
                                             origin=self.name, wind_angle_deg=float(v["wind_angle_deg"]), lazy=True)
        self._i_x, self._i_vx = self._in_pos["x_carbody"], self._in_pos["vx_carbody"]
        self._o_loads = self.output_index(["aero_side_force", "aero_lift_force", "aero_roll_moment", "wind_u",
                                           "wind_w"])
        self._o_loads_at = tuple(self._o_loads.tolist())  # the same positions, for scalar stores (_update)
        self._ramp_s = float(v["ramp_time_s"])
        self._interval = float(v["load_interval_s"])
        self._held = None  # (interval index, loads at its start, at its end) with load_interval_s > 0

    @property
    def input_time(self) -> str:
        return "start"

    def _update(self, t: float, dt: float = 0.0) -> None:
        """Loads at time ``t``; the car body's position input is its value ``dt`` earlier (prescribed motion).
        With ``load_interval_s`` = T > 0 the loads at the multiples of T around ``t`` (from the same prescribed
        motion), linearly interpolated."""
        T = self._interval
        if T <= 0.0:
            y, (i0, i1, i2, i3, i4) = self._y, self._o_loads_at
            y[i0], y[i1], y[i2], y[i3], y[i4] = self._loads(t, dt)
            return
        k = math.floor((t - self.t0) / T + 1e-9)
        ta = self.t0 + k * T
        held = self._held
        if held is None or held[0] != k:  # the loads at the interval's ends, from the inputs now
            lag = dt - (t - ta)  # from the inputs' time to ta
            try:
                end = np.array(self._loads(ta + T, lag + T))
            except ValueError:  # the interval's end lies beyond the simulated wind field: loads at t itself
                self._y[self._o_loads] = self._loads(t, dt)
                return
            held = self._held = (k, np.array(self._loads(ta, lag)), end)
        w = (t - ta) / T
        self._y[self._o_loads] = held[1] + w * (held[2] - held[1])

    def _loads(self, t: float, dt: float) -> tuple[float, ...]:
        """(side force, lift, roll moment, u, w) at time ``t``, the position input being its value ``dt`` earlier."""
        u_in = self._u
        vx = u_in.item(self._i_vx)  # float(u_in[i]), in less time
        x = u_in.item(self._i_x) + vx * dt
        if self._ground is not None:
            self._follow_heading(x)
        u = w = 0.0
        if self.gust is not None:
            gust = self.gust if self._gust_placed else self._place_gust(t - dt, x - vx * dt, vx)
            u = gust.excess(x, t)
            fs, fl, m = self.aero.steady_forces(self.mean + u, vx)
        else:
            if self.field is not None:
                u, w = self.field.sample(t, x)
            fs, fl, m = self.aero.forces(u, w, self.mean, vx)
        ramp = self.ramp_factor(t)
        return fs * ramp, fl * ramp, m * ramp, u, w

    def _follow_heading(self, x: float) -> None:
        """The aerodynamic model at the ground-fixed wind's angle to the track at ``x`` (models.wind.local_wind_angle)."""
        from .aero import AeroModel
        from .errors import InputError
        from .wind import local_wind_angle

        beta = float(local_wind_angle(float(self.values["wind_angle_deg"]), "ground", self._ground, x))
        if not 0.0 <= beta <= 180.0:
            raise InputError(f"{self.name}: the ground-fixed wind comes from {beta:.1f} deg to the track at x = "
                             f"{x:.1f} m, outside 0..180 deg (the model's wind comes from the right)")
        if beta != self.aero.wind_angle_deg:
            self.aero = AeroModel(self.values, self.aero.coefficients, beta)

    def _place_gust(self, t: float, x: float, vx: float):
        """The car-body centred gust: ``x_p = x(t) + vx·(t_p − t)``, the car body's position at ``t_p``.

        Placed for good at the first step, from the inputs at its start (the vehicle's position and speed
        at ``t0``); before that (initialisation, when the inputs may still be start values) a provisional
        placement from the current inputs is used and not kept."""
        return dataclasses.replace(self.gust, peak_position_m=x + vx * (self.gust.peak_time_s - t))

    def ramp_factor(self, t: float) -> float:
        """Load factor at time ``t``: 0.5·(1 − cos(π (t − t0)/T)) during the ramp of length T, then 1."""
        T = self._ramp_s  # ramp_time_s, read at setup
        tau = t - self.t0
        if T <= 0.0 or tau >= T:
            return 1.0
        return 0.5 * (1.0 - np.cos(np.pi * max(tau, 0.0) / T))

    def initialize(self) -> None:
        self._update(self.t)

    def do_step(self, t: float, h: float) -> None:
        if self.gust is not None and not self._gust_placed:
            vx = float(self._u[self._i_vx])
            self.gust = self._place_gust(t, float(self._u[self._i_x]), vx)
            self._gust_placed = True
        self.t = t + h
        self._update(self.t, h)


SUBSYSTEMS: dict[str, type[_Base]] = {
    "vehicle": VehicleSubsystem,
    "track": TrackSubsystem,
    "rigid-track": RigidTrackSubsystem,
    "wind": WindSubsystem,
}
"""Built-in component types a scenario can name (``"coupler"``: :mod:`railcosim.models.coupler` adds itself)."""

from . import coupler as _coupler  # noqa: E402, F401  (registers "coupler" in SUBSYSTEMS)
