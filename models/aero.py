"""Steady and buffeting aerodynamic loads on the car body (paper §3, Eqs. 10–17; §5.2).

Relative wind (Eq. 13): ``V̄_R² = V_T² + ū²``, yaw ``φ̄ = arctan(ū/V_T)``. Loads (Eqs. 16–17, linearised in the
fluctuations, aerodynamic admittance unity — a non-unity admittance is applied to the wind field as an
equivalent spectrum, see :mod:`railcosim.models.wind`)::

    F_S = q A [C_FS(φ̄) + C_FS(φ̄)·2ū u/V̄_R² + C'_FS(φ̄)·w/ū]
    F_L = q A [C_FL(φ̄) + C_FL(φ̄)·2ū u/V̄_R² + C'_FL(φ̄)·w/ū]
    M   = q A H [C_M(φ̄) + C_M(φ̄)·2ū u/V̄_R² + C'_M(φ̄)·w/ū],    q = ρ V̄_R²/2

Wind angle (an extension; the paper's wind is normal to the track, β = 90°): ``β`` is the angle between the
direction of travel and the direction the wind comes from (0° head wind, 90° from the side, 180° tail wind;
the wind always blows toward +z). The relative wind is the vector difference of the wind and the vehicle's
velocity, with ``V_T + ū cos β`` along the track and ``ū sin β`` across it::

    V̄_R² = (V_T + ū cos β)² + (ū sin β)²,    φ̄ = arctan2(ū sin β, V_T + ū cos β)

and the fluctuation u along the wind changes ``V̄_R²`` by ``2u (ū + V_T cos β)`` to first order, so the
factor ``2ū u/V̄_R²`` above becomes ``2u (ū + V_T cos β)/V̄_R²``. At β = 90° both are the paper's. As in
the paper's Eqs. 16–17, the change of the yaw angle with u (``V_T sin β·u/V̄_R²``) is not carried, and the
incidence is ``w/ū``.

The paper's Eq. (17b) prints ``C_FS`` and ``C'_FS`` in the lift; that is a misprint (Eq. 16b has ``C_FL``,
``C'_FL``): this module uses ``C_FL`` and ``C'_FL``. With ū = 0 there is no cross-wind and the buffeting
terms are zero (the ``w/ū`` term is defined as 0).

Signs (coordinate with the vehicle model, :mod:`railcosim.models.conventions`): side force positive toward
**+z** (leeward; the wind blows toward +z); lift positive **upward** (i.e. −y); rolling moment positive when
it overturns the car body toward the **leeward** side (roof toward +z), which is a *negative* roll ``θ``
about +x in the vehicle's axes (``Δz = θ·y`` and the roof has ``y < 0``). u is the fluctuation along the
mean wind, w the vertical fluctuation, positive upward.

Coefficients: a CSV table versus yaw angle, header ``yaw_deg, C_FS, C_FL, C_M, dC_FS_dalpha`` (optional
``dC_FL_dalpha, dC_M_dalpha``; missing derivatives are 0), lines starting with ``#`` are comments; values
are interpolated linearly in yaw and held constant beyond the table's ends. The default table
(``models/data/aero_coefficients_default.csv``) is a documented assumption; see its header.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .params import DATA_DIR

DEFAULT_COEFFICIENT_FILE = DATA_DIR / "aero_coefficients_default.csv"
REQUIRED_COLUMNS = ("yaw_deg", "C_FS", "C_FL", "C_M", "dC_FS_dalpha")
OPTIONAL_COLUMNS = ("dC_FL_dalpha", "dC_M_dalpha")


@dataclass(frozen=True)
class AeroCoefficients:
    """Steady coefficients and their incidence derivatives [1/rad] versus yaw angle [deg]."""

    yaw_deg: np.ndarray
    C_FS: np.ndarray
    C_FL: np.ndarray
    C_M: np.ndarray
    dC_FS_dalpha: np.ndarray
    dC_FL_dalpha: np.ndarray
    dC_M_dalpha: np.ndarray
    source: str = ""

    def at(self, yaw_deg: np.ndarray | float) -> tuple[np.ndarray, ...]:
        """``(C_FS, C_FL, C_M, dC_FS/dα, dC_FL/dα, dC_M/dα)`` at ``yaw_deg`` (linear interpolation)."""
        y = self.yaw_deg
        return tuple(
            np.interp(yaw_deg, y, c)
            for c in (self.C_FS, self.C_FL, self.C_M, self.dC_FS_dalpha, self.dC_FL_dalpha, self.dC_M_dalpha)
        )


def load_coefficients(path: str | Path | None = None) -> AeroCoefficients:
    """Read a coefficient table (``None``: the shipped default).

    Raises
    ------
    InputError
        Missing file, missing columns, non-numbers, or a yaw column that is not strictly increasing from
        at most 0° to at least 90°; every message names the file.
    """
    path = Path(path) if path is not None else DEFAULT_COEFFICIENT_FILE
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found (aerodynamic coefficient table)") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    rows = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{path}: empty table (expected a header {', '.join(REQUIRED_COLUMNS)} and rows)")
    header = [h.strip() for h in rows[0].split(",")]
    problems = []
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        problems.append(
            f"{path}: header: missing column(s) {', '.join(missing)} "
            f"(expected {', '.join(REQUIRED_COLUMNS)}[, {', '.join(OPTIONAL_COLUMNS)}])"
        )
    unknown = [c for c in header if c not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS]
    if unknown:
        problems.append(f"{path}: header: unknown column(s) {', '.join(unknown)}")
    if problems:
        raise InputError(problems)
    data = []
    for k, ln in enumerate(rows[1:], start=2):
        cells = [c.strip() for c in ln.split(",")]
        if len(cells) != len(header):
            problems.append(f"{path}: data row {k}: expected {len(header)} values, got {len(cells)}")
            continue
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            problems.append(f"{path}: data row {k}: expected numbers, got {ln.strip()!r}")
            continue
        if not all(math.isfinite(v) for v in vals):
            problems.append(f"{path}: data row {k}: expected finite numbers, got {ln.strip()!r}")
            continue
        data.append(vals)
    if problems:
        raise InputError(problems)
    if len(data) < 2:
        raise InputError(f"{path}: expected at least two rows of coefficients")
    arr = np.array(data)
    col = {h: arr[:, i] for i, h in enumerate(header)}
    yaw = col["yaw_deg"]
    if np.any(np.diff(yaw) <= 0):
        problems.append(f"{path}: yaw_deg: expected strictly increasing values")
    if yaw[0] > 0.0 or yaw[-1] < 90.0:
        problems.append(f"{path}: yaw_deg: expected the table to cover 0..90 deg, got {yaw[0]}..{yaw[-1]}")
    if problems:
        raise InputError(problems)
    zeros = np.zeros_like(yaw)
    return AeroCoefficients(
        yaw,
        col["C_FS"],
        col["C_FL"],
        col["C_M"],
        col["dC_FS_dalpha"],
        col.get("dC_FL_dalpha", zeros),
        col.get("dC_M_dalpha", zeros),
        str(path),
    )


_REAL = (float, int)
"""Types :meth:`AeroModel.forces` takes its scalar path for (numpy's float64 is a float)."""


class AeroModel:
    """Quasi-steady aerodynamic loads on the car body (Eqs. 13, 16, 17 with unit admittance).

    Parameters
    ----------
    params
        Mapping (or ParameterSet) with ``air_density_kg_per_m3``, ``reference_area_m2``, ``reference_height_m``.
    coefficients
        Coefficient table; ``None``: the shipped default.
    """

    def __init__(self, params: Mapping[str, Any], coefficients: AeroCoefficients | None = None,
                 wind_angle_deg: float = 90.0):
        self.wind_angle_deg = float(wind_angle_deg)
        """β [deg], the angle between the direction of travel and where the wind comes from (module docstring)."""
        b = math.radians(self.wind_angle_deg)
        self._cos_b = 0.0 if self.wind_angle_deg == 90.0 else math.cos(b)  # exact 0 at the paper's 90°
        self._sin_b = 1.0 if self.wind_angle_deg == 90.0 else math.sin(b)
        try:
            self.rho = float(params["air_density_kg_per_m3"])
            self.area = float(params["reference_area_m2"])
            self.height = float(params["reference_height_m"])
        except KeyError as exc:
            raise InputError(f"{getattr(params, 'origin', 'aero parameters')}: {exc.args[0]}: missing") from None
        self.coefficients = coefficients if coefficients is not None else load_coefficients(None)

    def relative_wind(self, mean_speed, vehicle_speed):
        """Mean relative wind (Eq. 13, at the wind angle β of the module docstring).

        Parameters
        ----------
        mean_speed
            Mean wind speed ū [m/s], at the angle :attr:`wind_angle_deg` to the direction of travel.
        vehicle_speed
            Vehicle speed V_T [m/s].

        Returns
        -------
        V_R, yaw_deg
            ``√((V_T + ū cos β)² + (ū sin β)²)`` [m/s] and ``arctan2(ū sin β, V_T + ū cos β)`` [deg]; at β = 90°
            ``√(V_T² + ū²)`` and ``arctan(ū/V_T)`` (90° for V_T = 0).
        """
        u = np.asarray(mean_speed, dtype=float)
        along = np.asarray(vehicle_speed, dtype=float) + u * self._cos_b
        across = u * self._sin_b
        return np.hypot(along, across), np.degrees(np.arctan2(across, along))

    def _gust_gain(self, ubar, vehicle_speed):
        """``2(ū + V_T cos β)``: the first-order change of ``V̄_R²`` per unit u [m/s] (``2ū`` at 90°)."""
        return 2.0 * (ubar + vehicle_speed * self._cos_b)

    def steady_forces(self, mean_speed, vehicle_speed):
        """Steady part of Eq. (16): ``(F_S [N], F_L [N], M [N·m])``."""
        return self.forces(0.0, 0.0, mean_speed, vehicle_speed)

    def forces(self, u, w, mean_speed, vehicle_speed):
        """Steady plus buffeting loads (Eqs. 16–17), vectorised over all arguments.

        Parameters
        ----------
        u, w
            Fluctuations at the car body [m/s]: u along the mean wind, w upward.
        mean_speed, vehicle_speed
            ū and V_T [m/s].

        Returns
        -------
        side_force_N, lift_force_N, roll_moment_Nm
            Toward +z (leeward); upward; overturning toward leeward.
        """
        if (isinstance(u, _REAL) and isinstance(w, _REAL) and isinstance(mean_speed, _REAL)
                and isinstance(vehicle_speed, _REAL)):
            return self._forces_scalar(float(u), float(w), float(mean_speed), float(vehicle_speed))
        ubar = np.asarray(mean_speed, dtype=float)
        vr, yaw = self.relative_wind(ubar, vehicle_speed)
        vr2 = vr * vr
        cs, cl, cm, dcs, dcl, dcm = self.coefficients.at(yaw)
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = self._gust_gain(ubar, np.asarray(vehicle_speed, dtype=float))
            gust_u = np.where((vr2 > 0) & (ubar > 0), gain * np.asarray(u, dtype=float) / np.where(vr2 > 0, vr2, 1.0),
                              0.0)
            incid = np.where(ubar > 0, np.asarray(w, dtype=float) / np.where(ubar > 0, ubar, 1.0), 0.0)
        q = 0.5 * self.rho * self.area * vr2
        fs, fl, m = self._eq16(q, (cs, cl, cm, dcs, dcl, dcm), gust_u, incid)
        if np.ndim(fs) == 0:
            return float(fs), float(fl), float(m)
        return fs, fl, m

    def _forces_scalar(self, u: float, w: float, ubar: float, v: float) -> tuple[float, float, float]:
        """:meth:`forces` for one instant in plain floats (the wind component's step): the same formulas, the
        mean-wind part (relative wind, coefficients, dynamic pressure) kept for the last (ū, V_T)."""
        key = (ubar, v)
        steady = getattr(self, "_steady", None)
        if steady is None or steady[0] != key:
            vr, yaw = self.relative_wind(ubar, v)
            vr2 = float(vr) ** 2
            coef = tuple(float(c) for c in self.coefficients.at(float(yaw)))
            steady = (key, vr2, 0.5 * self.rho * self.area * vr2, coef, self._gust_gain(ubar, v))
            self._steady = steady
        _, vr2, q, coef, gain = steady
        gust_u = gain * u / vr2 if vr2 > 0.0 and ubar > 0.0 else 0.0
        incid = w / ubar if ubar > 0.0 else 0.0
        return self._eq16(q, coef, gust_u, incid)

    def _eq16(self, q, coefficients, gust_u, incid):
        """Eq. 16 linearised in the fluctuations: dynamic pressure ``q`` [Pa], the coefficients and their
        incidence derivatives at the mean yaw, ``gust_u`` = 2ū u / V_R² and ``incid`` = w/ū [1] (floats or
        arrays)."""
        cs, cl, cm, dcs, dcl, dcm = coefficients
        return (q * (cs + cs * gust_u + dcs * incid), q * (cl + cl * gust_u + dcl * incid),
                q * self.height * (cm + cm * gust_u + dcm * incid))


@dataclass
class AeroForceHistory:
    """Loads on a car body crossing a wind field: arrays over time (SI units, signs as in :class:`AeroModel`)."""

    time_s: np.ndarray
    x_m: np.ndarray
    u_m_s: np.ndarray
    w_m_s: np.ndarray
    side_force_N: np.ndarray
    lift_force_N: np.ndarray
    roll_moment_Nm: np.ndarray

    def to_csv(self, path: str | Path) -> None:
        """Columns ``time_s, side_force_N, lift_force_N, roll_moment_Nm`` and then the car body's position and
        the turbulence it meets, ``x_m, u_m_s, w_m_s``."""
        names = ("time_s", "side_force_N", "lift_force_N", "roll_moment_Nm", "x_m", "u_m_s", "w_m_s")
        data = np.column_stack([getattr(self, n) for n in names])
        np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.9e")


def aero_force_history(
    field, aero: AeroModel, vehicle_speed: float, x0: float, t, origin: str = "aero"
) -> AeroForceHistory:
    """Loads on a car body moving at ``vehicle_speed`` [m/s] from ``x0`` [m] at the times ``t`` [s].

    The car body is at ``x(t) = x0 + V_T·t``; u, w come from ``field.sample`` (frozen turbulence,
    bilinear); ``field`` may be ``None`` (steady loads only).

    Raises
    ------
    InputError
        If the car body leaves the simulated field during ``t``.
    """
    t = np.asarray(t, dtype=float)
    x = x0 + vehicle_speed * t
    if field is None:
        u = np.zeros_like(t)
        w = np.zeros_like(t)
        mean = 0.0
    else:
        mean = field.mean_speed_m_s
        lo, hi = float(field.x_m[0]), float(field.x_m[-1])
        if t.size and (np.min(t) < field.time_s[0] or np.max(t) > field.t_end or np.min(x) < lo or np.max(x) > hi):
            raise InputError(
                f"{origin}: x0/vehicle_speed/t: the car body runs x = {np.min(x):.1f}..{np.max(x):.1f} m "
                f"over t = {np.min(t):.1f}..{np.max(t):.1f} s, outside the wind field "
                f"(x = {lo}..{hi} m, t = {field.time_s[0]}..{field.t_end} s)"
            )
        u, w = field.sample(t, x)
    fs, fl, m = aero.forces(u, w, mean, vehicle_speed)
    return AeroForceHistory(
        t,
        x,
        np.asarray(u),
        np.asarray(w),
        np.broadcast_to(fs, t.shape).copy(),
        np.broadcast_to(fl, t.shape).copy(),
        np.broadcast_to(m, t.shape).copy(),
    )


def plot_aero_forces(history: AeroForceHistory, path: str | Path, title: str | None = None) -> None:
    """Side force, lift and rolling moment against time (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, y, label in (
        (axes[0], history.side_force_N / 1e3, "side force, leeward + (kN)"),
        (axes[1], history.lift_force_N / 1e3, "lift, up + (kN)"),
        (axes[2], history.roll_moment_Nm / 1e3, "roll moment, to leeward + (kN·m)"),
    ):
        ax.plot(history.time_s, y, lw=0.7)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title or "Aerodynamic loads on the car body", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_aero_coefficients(coefficients: AeroCoefficients, path: str | Path) -> None:
    """The coefficient curves versus yaw (the analogue of the paper's Fig. 5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    c = coefficients
    for y, label in ((c.C_FS, "C_FS"), (c.C_FL, "C_FL"), (c.C_M, "C_M"), (c.dC_FS_dalpha, "dC_FS/dα (1/rad)")):
        ax.plot(c.yaw_deg, y, marker=".", label=label)
    ax.set_xlabel("yaw angle (deg)")
    ax.set_ylabel("coefficient")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"Aerodynamic coefficients ({Path(c.source).name})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
