"""Turbulent cross-wind along the track: von Kármán spectra, coherence and the Shinozuka–Deodatis simulation.

The fluctuations ``u`` (along the mean wind, horizontal, toward +z: normal to the track at the paper's 90°) and ``w``
(vertical, **positive upward**, as in the paper's Eq. 10) are simulated at points ``x_j`` on a line along
the track through the car body's mass centre (paper §3 and §5.2):

* auto-spectra (Eq. 26, von Kármán after Simiu & Scanlan 1996), one-sided in ``n`` [Hz], m²/s²/Hz;
  each integrates to ``σ²`` over ``0 < n < ∞``;
* coherence (Eq. 27): ``√coh = exp(−C D n/ū)``, real (no phase), so the cross-spectrum of points
  ``j, k`` is ``S(n)·exp(−C|x_j − x_k| n/ū)``;
* u and w independent (zero co-spectrum, paper §5.2);
* simulation by Eq. (19): ``v_j(t) = 2√Δω Σ_{m≤j} Σ_l |H_jm(ω_l)| cos(ω_l t − θ_jm(ω_l) + φ_ml)``,
  ``ω_l = (l − ½)Δω``, ``Δω = ω_up/N``, ``H`` the Cholesky factor of the two-sided cross-spectral matrix
  ``S⁰(ω) = S(n)/(4π)`` (so that ``∫_{−∞}^{∞} S⁰ dω = ∫_0^∞ S dn``).

FFT form (Deodatis 1996): for each point the sum over ``l`` is an inverse FFT of
``B_j(ω_l) = 2√Δω Σ_m H_jm(ω_l) e^{iφ_ml}`` (``θ_jm = 0`` here since the coherence is real): with
``Δt = 2π/(MΔω)`` and ``ω_l t_p = 2π(l−1)p/M + πp/M``, ``v_j(t_p) = Re{e^{iπp/M}·M·ifft(B_j)_p}``. The
period of the simulated field is ``T₀ = 2π/Δω = N/n_up``; it must cover the duration.

The Cholesky factor. Points on a line with the exponential coherence of Eq. (27) form a Markov chain in
``x``: for sorted points, ``R_jk = Π_{i=k+1}^{j} ρ_i`` with ``ρ_i = exp(−C n (x_i − x_{i−1})/ū)``, whose
Cholesky factor is known in closed form, ``L_jm = (Π_{i=m+1}^{j} ρ_i)·√(1 − ρ_m²)`` (with ``√(1−ρ_1²) ≡ 1``).
So ``Σ_m L_jm e^{iφ_ml}`` is the recursion ``y_j = ρ_j y_{j−1} + √(1−ρ_j²) e^{iφ_jl}``, O(n N) in all
(``method="markov"``, the default). ``method="cholesky"`` factorises every ``S⁰(ω_l)`` numerically
(O(n³ N)); :func:`simulate_direct` evaluates the double sum of Eq. (19) literally. The three agree to
rounding for the same phases (tests).

Aerodynamic admittance: unity by default (paper §5.2). A callable ``|χ(n)|`` per component can be given;
it is applied as an *equivalent wind spectrum* ``|χ|²S`` (paper §3, last paragraph).

Taylor's frozen turbulence: the car body at ``(t, x(t))`` sees the field interpolated **bilinearly** in
``x`` (between the simulated points) and ``t`` (between the samples): :meth:`WindField.sample`.

Wind angle β (an extension, :mod:`railcosim.models.aero`; the paper's wind is normal to the track, β = 90°):
a wind coming from β to the direction of travel has a component ``−ū cos β`` along the track (toward +x for
β > 90°). Two points ``Δx`` apart on the track are then ``Δx·|cos β|`` apart along the wind, and by Taylor's
hypothesis the downwind one sees the upwind one's fluctuation a time ``|Δx cos β|/ū`` later: the coherence
gains the phase of that lag, ``√coh = exp(−C D n/ū)·exp(−iωτ_jk)`` with ``τ_jk = −(x_j − x_k) cos β/ū``
(``v_j(t) ≈ v_k(t − τ_jk)`` where the field is coherent). The decay keeps Eq. (27) with ``D = |x_j − x_k|``,
the points' distance (an assumption: the paper's decay factors C are for separations across the wind; no
separate along-wind decay is modelled). The Markov structure survives with a complex factor,
``ρ_i = exp(−C n Δx_i/ū − iωτ_i)``, ``y_j = ρ_j y_{j−1} + √(1 − |ρ_j|²) e^{iφ_jl}``, and the numerical Cholesky
factorises the Hermitian matrices ``S⁰(ω_l)``. At β = 90° the phase is zero and the field is the paper's.
"""

from __future__ import annotations

import functools
import math
from bisect import bisect_right
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .params import Spec

WIND_SPECS: tuple[Spec, ...] = (
    Spec("sigma_u_per_mean_1", "standard deviation of u over the mean wind speed, sigma_u/u_mean", positive=True),
    Spec("sigma_w_per_mean_1", "standard deviation of w over the mean wind speed, sigma_w/u_mean", positive=True),
    Spec("length_scale_u_m", "integral length scale of u (Eq. 26a)", positive=True),
    Spec("length_scale_w_m", "integral length scale of w (Eq. 26b)", positive=True),
    Spec("coherence_decay_u_1", "decay factor C of the coherence of u (Eq. 27)", lower=0.0),
    Spec("coherence_decay_w_1", "decay factor C of the coherence of w (Eq. 27)", lower=0.0),
    Spec("wind_first_point_m", "x of the first simulation point along the track"),
    Spec("wind_point_spacing_m", "distance between simulation points along the track", positive=True),
    Spec("wind_point_count_1", "number of simulation points along the track", lower=1.0),
    Spec("wind_duration_s", "duration of each simulated time history", positive=True),
    Spec("wind_sample_rate_Hz", "sampling frequency of the simulated time histories", positive=True),
    Spec("wind_cutoff_frequency_Hz", "upper cut-off frequency n_up = omega_up/(2 pi) of Eq. 19", positive=True),
    Spec("wind_frequency_count_1", "number N of frequencies of Eq. 19", lower=1.0),
    Spec("air_density_kg_per_m3", "air density rho (Eq. 14)", positive=True),
    Spec("reference_area_m2", "reference area A of the aerodynamic coefficients (Eq. 14)", positive=True),
    Spec("reference_height_m", "reference height H of the rolling-moment coefficient (Eq. 14c)", positive=True),
)
"""Parameters of the wind field and of the aerodynamic loads (``scenarios/params/wind_xu2006.toml``)."""

_U, _W = "u", "w"


# --- spectra and coherence ---------------------------------------------------------------------------------
def von_karman_u(
    n_hz: np.ndarray | float, mean_speed_m_s: float, sigma_m_s: float, length_scale_m: float
) -> np.ndarray:
    """One-sided von Kármán spectrum of u, Eq. (26a), in m²/s² per Hz at frequency ``n_hz`` [Hz]."""
    n = np.asarray(n_hz, dtype=float)
    a = length_scale_m / mean_speed_m_s
    return sigma_m_s**2 * 4.0 * a / (1.0 + 70.8 * (a * n) ** 2) ** (5.0 / 6.0)


def von_karman_w(
    n_hz: np.ndarray | float, mean_speed_m_s: float, sigma_m_s: float, length_scale_m: float
) -> np.ndarray:
    """One-sided von Kármán spectrum of w, Eq. (26b), in m²/s² per Hz at frequency ``n_hz`` [Hz]."""
    n = np.asarray(n_hz, dtype=float)
    a = length_scale_m / mean_speed_m_s
    r = (a * n) ** 2
    return sigma_m_s**2 * 4.0 * a * (1.0 + 755.0 * r) / (1.0 + 283.0 * r) ** (11.0 / 6.0)


def root_coherence(
    n_hz: np.ndarray | float, distance_m: np.ndarray | float, mean_speed_m_s: float, decay: float
) -> np.ndarray:
    """Square-root coherence of Eq. (27), ``exp(−C D n/ū)`` [-] (the normalised, real cross-spectrum)."""
    return np.exp(-decay * np.abs(distance_m) * np.asarray(n_hz, dtype=float) / mean_speed_m_s)


def resolved_variance_fraction(component: str, cutoff_hz: float, mean_speed_m_s: float, length_scale_m: float) -> float:
    """Fraction of ``σ²`` that lies below ``cutoff_hz``: ``∫_0^{n_up} S dn / σ²`` [-].

    For u it is closed-form, ``(4/√70.8)·t·₂F₁(½, 5/6; 3/2; −t²)`` with ``t = √70.8·L n_up/ū``; for w it is
    integrated numerically in the variable ``log n``.
    """
    a = length_scale_m / mean_speed_m_s
    if component == _U:
        from scipy.special import hyp2f1

        t = math.sqrt(70.8) * a * cutoff_hz
        return float(4.0 / math.sqrt(70.8) * t * hyp2f1(0.5, 5.0 / 6.0, 1.5, -t * t))
    from scipy.integrate import quad

    val, _ = quad(
        lambda s: float(von_karman_w(math.exp(s), mean_speed_m_s, 1.0, length_scale_m)) * math.exp(s),
        math.log(cutoff_hz) - 40.0,
        math.log(cutoff_hz),
        limit=400,
    )
    return float(val)


# --- parameters ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WindGrid:
    """Frequency and time grids of Eq. (19). ``n_up`` [Hz], ``N`` frequencies, FFT length ``M``."""

    cutoff_hz: float
    n_freq: int
    sample_rate_hz: float
    n_times: int
    fft_len: int

    @property
    def d_omega(self) -> float:
        """Δω [rad/s]."""
        return 2.0 * math.pi * self.cutoff_hz / self.n_freq

    @property
    def omega(self) -> np.ndarray:
        """ω_l = (l − ½)Δω [rad/s], l = 1..N (Eq. 19b)."""
        return (np.arange(self.n_freq) + 0.5) * self.d_omega

    @property
    def period_s(self) -> float:
        """T₀ = 2π/Δω [s], the period of the simulated field."""
        return self.n_freq / self.cutoff_hz

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.n_times) / self.sample_rate_hz


def make_grid(
    duration_s: float, sample_rate_hz: float, cutoff_hz: float, n_freq: int, origin: str = "wind"
) -> WindGrid:
    """Check and build the grids of Eq. (19).

    Raises
    ------
    InputError
        If the cut-off exceeds the Nyquist frequency, ``N·f_s/n_up`` is not an integer (the FFT needs
        ``Δt·Δω·M = 2π``), or the period ``N/n_up`` is shorter than the duration.
    """
    problems = []
    if n_freq != int(n_freq) or n_freq < 1:
        problems.append(f"{origin}: wind_frequency_count_1: expected a positive integer, got {n_freq!r}")
    n_freq = int(n_freq)
    for key, val in (
        ("wind_duration_s", duration_s),
        ("wind_sample_rate_Hz", sample_rate_hz),
        ("wind_cutoff_frequency_Hz", cutoff_hz),
    ):
        if not (math.isfinite(val) and val > 0):
            problems.append(f"{origin}: {key}: expected a value > 0, got {val!r}")
    if problems:
        raise InputError(problems)
    if cutoff_hz > 0.5 * sample_rate_hz * (1 + 1e-12):
        problems.append(
            f"{origin}: wind_cutoff_frequency_Hz: expected <= half the sample rate "
            f"({0.5 * sample_rate_hz} Hz), got {cutoff_hz!r}"
        )
    m_real = n_freq * sample_rate_hz / cutoff_hz
    if abs(m_real - round(m_real)) > 1e-9 * m_real:
        problems.append(
            f"{origin}: wind_frequency_count_1: expected N with N*sample_rate/cutoff an integer "
            f"(FFT grid), got N*f_s/n_up = {m_real!r}"
        )
    period = n_freq / cutoff_hz
    n_times = int(math.floor(duration_s * sample_rate_hz + 1e-9)) + 1
    if n_times > round(m_real):
        problems.append(
            f"{origin}: wind_frequency_count_1: the simulated field repeats after N/n_up = {period} s, "
            f"not longer than wind_duration_s = {duration_s}; expected N > {duration_s * cutoff_hz}"
        )
    if problems:
        raise InputError(problems)
    return WindGrid(float(cutoff_hz), n_freq, float(sample_rate_hz), n_times, int(round(m_real)))


def _value(params: Mapping[str, Any] | Any, key: str) -> float:
    try:
        return float(params[key])
    except KeyError:
        raise InputError(f"{getattr(params, 'origin', 'wind parameters')}: {key}: missing") from None


def wind_points(params: Mapping[str, Any]) -> np.ndarray:
    """Simulation points ``x_j = x_0 + j·Δx`` [m] from the parameters."""
    n = int(_value(params, "wind_point_count_1"))
    return _value(params, "wind_first_point_m") + _value(params, "wind_point_spacing_m") * np.arange(n)


# --- the simulation -------------------------------------------------------------------------------------------
def _component_spectrum(
    component: str,
    omega: np.ndarray,
    mean_speed: float,
    params: Mapping[str, Any],
    admittance: Callable[[np.ndarray], np.ndarray] | None,
) -> np.ndarray:
    """Two-sided S⁰(ω) = S(n)/(4π) [m²/s² per rad/s] of one component at ω [rad/s]."""
    n = omega / (2.0 * math.pi)
    if component == _U:
        s = von_karman_u(
            n, mean_speed, _value(params, "sigma_u_per_mean_1") * mean_speed, _value(params, "length_scale_u_m")
        )
    else:
        s = von_karman_w(
            n, mean_speed, _value(params, "sigma_w_per_mean_1") * mean_speed, _value(params, "length_scale_w_m")
        )
    if admittance is not None:
        s = s * np.abs(np.asarray(admittance(n))) ** 2
    return s / (4.0 * math.pi)


def _lag_per_m(wind_angle_deg: float, mean_speed: float) -> float:
    """``−cos β/ū`` [s/m]: the Taylor lag ``τ_jk`` per metre of ``x_j − x_k`` (0 at the paper's 90°)."""
    return 0.0 if wind_angle_deg == 90.0 else -math.cos(math.radians(wind_angle_deg)) / mean_speed


def cross_spectral_matrix(
    component: str, omega: np.ndarray, x_m: np.ndarray, mean_speed: float, params: Mapping[str, Any], admittance=None,
    wind_angle_deg: float = 90.0,
) -> np.ndarray:
    """The two-sided cross-spectral matrices S⁰(ω_l) of Eq. (18), shape ``(len(omega), n, n)``; real at β = 90°,
    Hermitian with the Taylor phase ``exp(−iωτ_jk)`` otherwise (module docstring)."""
    s0 = _component_spectrum(component, omega, mean_speed, params, admittance)
    decay = _value(params, f"coherence_decay_{component}_1")
    sep = x_m[:, None] - x_m[None, :]
    coh = np.exp(-decay * np.abs(sep)[None, :, :] * (omega / (2.0 * math.pi))[:, None, None] / mean_speed)
    lag = _lag_per_m(wind_angle_deg, mean_speed)
    if lag:
        coh = coh * np.exp(-1j * omega[:, None, None] * (lag * sep)[None, :, :])
    return s0[:, None, None] * coh


def _combine_markov(component, grid, x_sorted, mean_speed, params, phases, admittance, wind_angle_deg=90.0):
    """B_j(ω_l) = 2√Δω Σ_m H_jm e^{iφ_ml} by the Markov recursion; shape (n, N)."""
    omega = grid.omega
    s0 = _component_spectrum(component, omega, mean_speed, params, admittance)
    decay = _value(params, f"coherence_decay_{component}_1")
    n_pts = x_sorted.size
    out = np.empty((n_pts, grid.n_freq), dtype=complex)
    e = np.exp(1j * phases)
    y = e[0].copy()
    out[0] = y
    k = decay * (omega / (2.0 * math.pi)) / mean_speed
    lag = _lag_per_m(wind_angle_deg, mean_speed)
    for j in range(1, n_pts):
        dx = x_sorted[j] - x_sorted[j - 1]
        mag = np.exp(-k * dx)
        rho = mag * np.exp(-1j * omega * (lag * dx)) if lag else mag
        y = rho * y + np.sqrt(1.0 - mag * mag) * e[j]
        out[j] = y
    out *= (2.0 * math.sqrt(grid.d_omega) * np.sqrt(s0))[None, :]
    return out


def cholesky_factors(component, omega, x_m, mean_speed, params, admittance=None, chunk: int = 256,
                     wind_angle_deg: float = 90.0) -> np.ndarray:
    """H(ω_l) by numerical Cholesky of S⁰(ω_l), shape ``(len(omega), n, n)`` (lower triangular; complex when
    ``wind_angle_deg`` ≠ 90)."""
    real = _lag_per_m(wind_angle_deg, mean_speed) == 0.0
    out = np.empty((omega.size, x_m.size, x_m.size), dtype=float if real else complex)
    for a in range(0, omega.size, chunk):
        s = cross_spectral_matrix(component, omega[a : a + chunk], x_m, mean_speed, params, admittance,
                                  wind_angle_deg)
        # a tiny relative jitter guards against round-off at frequencies where the coherence is ~1
        s += np.eye(x_m.size)[None] * (1e-13 * s[:, 0, 0])[:, None, None]
        out[a : a + chunk] = np.linalg.cholesky(s)
    return out


def _combine_cholesky(component, grid, x_sorted, mean_speed, params, phases, admittance, wind_angle_deg=90.0):
    h = cholesky_factors(component, grid.omega, x_sorted, mean_speed, params, admittance,
                         wind_angle_deg=wind_angle_deg)
    # B_j(l) = 2√Δω Σ_m H_jm(l) e^{iφ_ml}
    b = np.einsum("ljm,ml->jl", h, np.exp(1j * phases))
    return 2.0 * math.sqrt(grid.d_omega) * b


def _fft_sum(b: np.ndarray, grid: WindGrid) -> np.ndarray:
    """Re{e^{iπp/M} M ifft(B_j)_p} for p < n_times; shape (n, n_times)."""
    from scipy.fft import ifft

    m = grid.fft_len
    full = np.zeros((b.shape[0], m), dtype=complex)
    full[:, : grid.n_freq] = b
    v = ifft(full, axis=1, overwrite_x=True, workers=1)[:, : grid.n_times]
    return m * np.real(v * _fft_shift(grid.n_times, m)[None, :])


@functools.lru_cache(maxsize=8)
def _fft_shift(n_times: int, m: int) -> np.ndarray:
    """e^{iπp/M}, p < n_times, of :func:`_fft_sum` (computed once per grid; read-only)."""
    shift = np.exp(1j * math.pi * np.arange(n_times) / m)
    shift.flags.writeable = False
    return shift


def draw_phases(seed: int, n_points: int, n_freq: int) -> dict[str, np.ndarray]:
    """Independent phases φ_ml ∈ [0, 2π) for u and w, shape ``(n_points, n_freq)`` each.

    u and w use two independent child streams of ``numpy.random.SeedSequence(seed)``.
    """
    su, sw = np.random.SeedSequence(seed).spawn(2)
    return {
        _U: np.random.default_rng(su).uniform(0.0, 2.0 * math.pi, (n_points, n_freq)),
        _W: np.random.default_rng(sw).uniform(0.0, 2.0 * math.pi, (n_points, n_freq)),
    }


_SCALARS = (float, int, np.float64)
"""Types :meth:`WindField.sample` takes its scalar path for without asking numpy."""


@dataclass
class WindField:
    """Simulated turbulence on a grid of points along the track and sample times.

    Attributes
    ----------
    time_s
        Sample times [s], uniform from 0, shape ``(T,)``.
    x_m
        Simulation points along the track [m], increasing, shape ``(n,)``.
    u_m_s, w_m_s
        Fluctuations u (along the mean wind, toward +z) and w (upward) [m/s], shape ``(n, T)``.
    mean_speed_m_s
        Mean wind speed ū [m/s].
    """

    time_s: np.ndarray
    x_m: np.ndarray
    u_m_s: np.ndarray
    w_m_s: np.ndarray
    mean_speed_m_s: float
    seed: int | None = None

    def __post_init__(self) -> None:
        self.time_s = np.asarray(self.time_s, dtype=float)
        self.x_m = np.asarray(self.x_m, dtype=float)
        self._index_grid()
        # rows stacked so one lookup serves both components
        self._uw = np.stack([self.u_m_s, self.w_m_s])

    def _index_grid(self) -> None:
        """The lookups :meth:`sample` uses, from :attr:`time_s` and :attr:`x_m`."""
        self._t0 = float(self.time_s[0])
        self._dt = float(self.time_s[1] - self.time_s[0]) if self.time_s.size > 1 else 1.0
        self._nt = self.time_s.size
        self._nx = self.x_m.size
        self._xlist = [float(v) for v in self.x_m]
        dxs = np.diff(self.x_m)
        self._uniform = self._nx > 1 and bool(np.ptp(dxs) <= 1e-9 * max(abs(dxs[0]), 1.0))
        self._dx = float(dxs[0]) if self._nx > 1 else 1.0
        self._t_end = float(self.time_s[-1])
        self._t_lo, self._t_hi = self._t0 - 1e-9, self._t_end + 1e-9
        self._x_lo, self._x_hi = self._xlist[0] - 1e-9, self._xlist[-1] + 1e-9
        self._corners: tuple | None = None  # (i, k, the 8 values around it) of the last scalar sample

    @property
    def t_end(self) -> float:
        return float(self.time_s[-1])

    def covers(self, t: float, x: float) -> bool:
        """Whether ``(t, x)`` lies inside the simulated grid."""
        return (self._t0 - 1e-9 <= t <= self.t_end + 1e-9) and (self._xlist[0] - 1e-9 <= x <= self._xlist[-1] + 1e-9)

    def _index_x(self, x: float) -> tuple[int, float]:
        if self._nx == 1:
            return 0, 0.0
        if self._uniform:
            s = (x - self._xlist[0]) / self._dx
            i = min(max(int(math.floor(s)), 0), self._nx - 2)
            return i, s - i
        i = min(max(bisect_right(self._xlist, x) - 1, 0), self._nx - 2)
        return i, (x - self._xlist[i]) / (self._xlist[i + 1] - self._xlist[i])

    def _sample_scalar(self, t: float, x: float) -> tuple[float, float]:
        """:meth:`sample` at one instant, ``t`` and ``x`` floats: in plain floats (the same double arithmetic as
        on numpy scalars, in less time), the grid values around the last cell sampled kept for the next sample
        in it (a car body at 1 ms steps stays 20 steps in a 50 Hz cell)."""
        if not (self._t_lo <= t <= self._t_hi and self._x_lo <= x <= self._x_hi):
            raise ValueError(
                f"wind field sampled at t = {t:.3f} s, x = {x:.3f} m, outside "
                f"t = {self._t0}..{self.t_end} s, x = {self._xlist[0]}..{self._xlist[-1]} m"
            )
        i, a = self._index_x(x)
        nx, nt = self._nx, self._nt
        s = (t - self._t0) / self._dt
        if nt > 1:
            k = math.floor(s)
            if k < 0:
                k = 0
            elif k > nt - 2:
                k = nt - 2
            b = s - k
        else:
            k, b = 0, 0.0
        c = self._corners
        if c is None or c[0] != i or c[1] != k:
            i1, k1 = min(i + 1, nx - 1), min(k + 1, nt - 1)
            g = self._uw.item
            c = self._corners = (i, k, g(0, i, k), g(0, i, k1), g(0, i1, k), g(0, i1, k1),
                                 g(1, i, k), g(1, i, k1), g(1, i1, k), g(1, i1, k1))
        _, _, u00, u01, u10, u11, w00, w01, w10, w11 = c
        a1, b1 = 1 - a, 1 - b
        return (a1 * (b1 * u00 + b * u01) + a * (b1 * u10 + b * u11),
                a1 * (b1 * w00 + b * w01) + a * (b1 * w10 + b * w11))

    def sample(self, t, x):
        """Turbulence seen by the car body at time ``t`` [s] and position ``x`` [m] (frozen turbulence).

        Bilinear interpolation in ``x`` between simulation points and in ``t`` between samples. Scalars
        take a pure-Python fast path; arrays (broadcast together) are vectorised.

        Returns
        -------
        u, w
            [m/s]; floats for scalar input, arrays otherwise.

        Raises
        ------
        ValueError
            If ``(t, x)`` is outside the simulated grid.
        """
        if type(t) in _SCALARS and type(x) in _SCALARS or np.ndim(t) == 0 and np.ndim(x) == 0:
            return self._sample_scalar(float(t), float(x))
        t, x = np.broadcast_arrays(np.asarray(t, dtype=float), np.asarray(x, dtype=float))
        if (
            np.any(t < self._t0 - 1e-9)
            or np.any(t > self.t_end + 1e-9)
            or np.any(x < self._xlist[0] - 1e-9)
            or np.any(x > self._xlist[-1] + 1e-9)
        ):
            raise ValueError(
                f"wind field sampled outside t = {self._t0}..{self.t_end} s, x = {self._xlist[0]}..{self._xlist[-1]} m"
            )
        if self._nx > 1:
            i = np.clip(np.searchsorted(self.x_m, x, side="right") - 1, 0, self._nx - 2)
            a = (x - self.x_m[i]) / (self.x_m[i + 1] - self.x_m[i])
            i1 = i + 1
        else:
            i = i1 = np.zeros(x.shape, dtype=np.intp)
            a = np.zeros(x.shape)
        s = (t - self._t0) / self._dt
        k = np.clip(np.floor(s).astype(np.intp), 0, max(self._nt - 2, 0))
        k1 = np.minimum(k + 1, self._nt - 1)
        b = s - k
        res = []
        for c in (0, 1):
            g = self._uw[c]
            res.append((1 - a) * ((1 - b) * g[i, k] + b * g[i, k1]) + a * ((1 - b) * g[i1, k] + b * g[i1, k1]))
        return res[0], res[1]

    def save_npz(self, path: str | Path) -> None:
        """Write ``time_s, x_m, u_m_s, w_m_s, mean_speed_m_s`` (and ``seed``) to a compressed .npz."""
        np.savez_compressed(
            path,
            time_s=self.time_s,
            x_m=self.x_m,
            u_m_s=self.u_m_s,
            w_m_s=self.w_m_s,
            mean_speed_m_s=self.mean_speed_m_s,
            seed=-1 if self.seed is None else self.seed,
        )


def load_wind_field(path: str | Path) -> WindField:
    """Read a field written by :meth:`WindField.save_npz`; bad or missing arrays → InputError."""
    try:
        with np.load(path) as d:
            keys = ("time_s", "x_m", "u_m_s", "w_m_s", "mean_speed_m_s")
            missing = [k for k in keys if k not in d]
            if missing:
                raise InputError(f"{path}: missing array(s) {missing}")
            seed = int(d["seed"]) if "seed" in d else -1
            return WindField(
                d["time_s"], d["x_m"], d["u_m_s"], d["w_m_s"], float(d["mean_speed_m_s"]), None if seed < 0 else seed
            )
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a wind-field .npz: {exc}") from None


class LazyWindField(WindField):
    """The field of :func:`simulate_wind_field` (``method="markov"``) computed row by row as it is sampled.

    The Markov recursion over the sorted points (module docstring) runs only as far as the farthest point
    sampled so far, and a point's time history (its inverse FFT) is computed only when a sample needs it: a
    run that crosses 250 m of a 1 090 m field pays for about a quarter of it. The values are those of the
    whole field computed at once, with the same random phases: the phases are drawn row by row from the same
    two streams (:func:`draw_phases`; a generator's draws of ``(n, N)`` and of ``n`` rows of ``N`` are the
    same numbers) and each row goes through the same operations (tests compare the two).

    :attr:`u_m_s` and :attr:`w_m_s` compute every row when read.
    """

    _AHEAD = 8
    """Rows computed beyond the one a sample needs (fewer, larger batches of inverse FFTs), 1."""

    def __init__(self, grid: WindGrid, x_sorted: np.ndarray, mean_speed_m_s: float, params: Mapping[str, Any],
                 seed: int, admittance_u=None, admittance_w=None, wind_angle_deg: float = 90.0) -> None:
        self.time_s = np.asarray(grid.time_s, dtype=float)
        self.x_m = np.asarray(x_sorted, dtype=float)
        self.mean_speed_m_s = float(mean_speed_m_s)
        self.seed = seed
        self._index_grid()
        self._grid = grid
        omega = grid.omega
        self._omega = omega
        self._lag = _lag_per_m(wind_angle_deg, mean_speed_m_s)
        self._rng = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
        self._k, self._factor = [], []
        for comp, adm in ((_U, admittance_u), (_W, admittance_w)):
            s0 = _component_spectrum(comp, omega, mean_speed_m_s, params, adm)
            self._k.append(_value(params, f"coherence_decay_{comp}_1") * (omega / (2.0 * math.pi)) / mean_speed_m_s)
            self._factor.append(2.0 * math.sqrt(grid.d_omega) * np.sqrt(s0))
        n = self._nx
        self._b = np.empty((2, n, grid.n_freq), dtype=complex)  # B_j(ω_l) of the rows the recursion passed
        self._y: list[np.ndarray | None] = [None, None]
        self._steps: list[tuple | None] = [None, None]  # per component (dx, ρ, √(1 − |ρ|²)) of the last row distance
        self._front = 0  # rows of the recursion done
        self._uw = np.zeros((2, n, self._nt))
        self._lo = self._hi = -1  # rows lo..hi have their time histories
        self._xa, self._xb = math.inf, -math.inf  # x in [xa, xb] needs no new row

    _CHUNK = 64
    """Rows whose phases :meth:`_recurse_to` draws at once, at most (the temporary arrays' size), 1."""

    def _recurse_to(self, j: int) -> None:
        """B of rows ``_front..j`` by the recursion of :func:`_combine_markov`, in its operations: the phases of
        up to :attr:`_CHUNK` rows drawn and turned into ``e^{iφ}`` at once (a stream's draws of ``(n, N)`` are its
        draws of ``n`` rows of ``N``, per component stream in the same order), the recursion's factors of a row
        distance kept for the next rows at that distance (every row of a uniform grid), the rows' scaling at once."""
        xs, n_freq = self._xlist, self._grid.n_freq
        for a in range(self._front, j + 1, self._CHUNK):
            z = min(j, a + self._CHUNK - 1)  # rows a..z
            for c in (0, 1):
                rng, k, y, step = self._rng[c], self._k[c], self._y[c], self._steps[c]
                e = np.exp(1j * rng.uniform(0.0, 2.0 * math.pi, (z + 1 - a, n_freq)))
                b = self._b[c]
                for r in range(a, z + 1):
                    if r == 0:
                        y = e[0].copy()
                    else:
                        dx = xs[r] - xs[r - 1]
                        if step is None or step[0] != dx:
                            mag = np.exp(-k * dx)
                            rho = mag * np.exp(-1j * self._omega * (self._lag * dx)) if self._lag else mag
                            step = (dx, rho, np.sqrt(1.0 - mag * mag))
                        y = step[1] * y + step[2] * e[r - a]
                    b[r] = y
                b[a : z + 1] *= self._factor[c]
                self._y[c], self._steps[c] = y, step
            self._front = z + 1

    def _cover(self, i_lo: int, i_hi: int) -> None:
        """Time histories of rows ``i_lo..i_hi`` (clipped to the grid), and :attr:`_xa`, :attr:`_xb` updated."""
        n = self._nx
        lo = max(0, min(i_lo, self._lo if self._lo >= 0 else i_lo))
        hi = min(n - 1, max(i_hi + self._AHEAD, self._hi))
        if hi >= self._front:
            self._recurse_to(hi)
        new = [r for r in range(lo, hi + 1) if not (self._lo <= r <= self._hi)]
        if new:
            a, b = new[0], new[-1]  # contiguous: the covered range only grows at its ends
            for part in ((a, self._lo - 1), (self._hi + 1, b)) if self._lo >= 0 else ((a, b),):
                if part[0] <= part[1]:
                    for c in (0, 1):
                        self._uw[c, part[0] : part[1] + 1] = _fft_sum(self._b[c, part[0] : part[1] + 1], self._grid)
        self._lo, self._hi = lo, hi
        self._xa = self._xlist[lo]
        # a sample at x <= x_{hi-1} reads rows up to hi; the last row closes the grid
        self._xb = self._xlist[hi] if hi == n - 1 else self._xlist[hi - 1] if hi > lo else -math.inf

    def _row(self, x: float) -> int:
        if self._nx == 1:
            return 0
        return self._index_x(x)[0]

    def sample(self, t, x):
        """:meth:`WindField.sample`, the rows it reads computed first."""
        if type(x) in _SCALARS or np.ndim(x) == 0:
            xf = float(x)
            if not (self._xa <= xf <= self._xb) and self.covers(self._t0, xf):
                i = self._row(xf)
                self._cover(i, i + 1)
            if type(t) in _SCALARS or np.ndim(t) == 0:  # WindField.sample's scalar path, x scalar already
                return self._sample_scalar(float(t), xf)
        else:
            xa = np.asarray(x, dtype=float)
            if xa.size and np.all(np.isfinite(xa)):
                lo, hi = float(np.min(xa)), float(np.max(xa))
                if not (self._xa <= lo and hi <= self._xb):
                    clip = min(max(lo, self._xlist[0]), self._xlist[-1]), min(max(hi, self._xlist[0]), self._xlist[-1])
                    self._cover(self._row(clip[0]), self._row(clip[1]) + 1)
        return WindField.sample(self, t, x)

    def _all(self) -> np.ndarray:
        if not (self._lo == 0 and self._hi == self._nx - 1):
            self._cover(0, self._nx - 1)
        return self._uw

    @property
    def u_m_s(self) -> np.ndarray:  # type: ignore[override]
        return self._all()[0]

    @property
    def w_m_s(self) -> np.ndarray:  # type: ignore[override]
        return self._all()[1]


def simulate_wind_field(
    mean_speed_m_s: float,
    x_points_m: Sequence[float] | np.ndarray | None,
    duration_s: float | None,
    sample_rate_hz: float | None,
    seed: int,
    params: Mapping[str, Any],
    method: str = "markov",
    admittance_u: Callable[[np.ndarray], np.ndarray] | None = None,
    admittance_w: Callable[[np.ndarray], np.ndarray] | None = None,
    origin: str = "wind",
    wind_angle_deg: float = 90.0,
    lazy: bool = False,
) -> WindField:
    """Simulate u and w along the track by Eq. (19) with the FFT.

    Parameters
    ----------
    mean_speed_m_s
        Mean wind speed ū [m/s] (≥ 0); ū = 0 gives a zero field.
    x_points_m
        Points along the track [m]; ``None``: ``wind_first_point_m + wind_point_spacing_m·j``,
        ``j < wind_point_count_1``.
    duration_s, sample_rate_hz
        Length [s] and sampling frequency [Hz]; ``None``: ``wind_duration_s``, ``wind_sample_rate_Hz``.
    seed
        Seed of the random phases (see :func:`draw_phases`).
    params
        Values of :data:`WIND_SPECS` (a dict or a :class:`~railcosim.models.params.ParameterSet`).
    method
        ``"markov"`` (closed-form Cholesky factor, default) or ``"cholesky"`` (numerical, per frequency).
    admittance_u, admittance_w
        Optional ``|χ(n)|`` callables applied as equivalent spectra; unity when ``None``.
    wind_angle_deg
        β [deg], the angle between the direction of travel and where the wind comes from (0 ≤ β ≤ 180; the
        paper's 90 = normal to the track): the Taylor lag of the module docstring.
    lazy
        ``True``: a :class:`LazyWindField`, the same values computed for the points as they are sampled
        (``method="markov"`` only; the other method computes the whole field).

    Returns
    -------
    WindField
        ``u_m_s``, ``w_m_s`` of shape ``(points, times)``.

    Raises
    ------
    InputError
        Negative mean speed, bad grid parameters (see :func:`make_grid`), unknown method.
    """
    if not (math.isfinite(mean_speed_m_s) and mean_speed_m_s >= 0.0):
        raise InputError(f"{origin}: mean_speed_m_s: expected a value >= 0, got {mean_speed_m_s!r}")
    if method not in ("markov", "cholesky"):
        raise InputError(f"{origin}: method: expected markov or cholesky, got {method!r}")
    if not (math.isfinite(wind_angle_deg) and 0.0 <= wind_angle_deg <= 180.0):
        raise InputError(f"{origin}: wind_angle_deg: expected 0 <= angle <= 180 deg, got {wind_angle_deg!r}")
    x = wind_points(params) if x_points_m is None else np.asarray(x_points_m, dtype=float).ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise InputError(f"{origin}: x_points_m: expected at least one finite position")
    duration = _value(params, "wind_duration_s") if duration_s is None else float(duration_s)
    rate = _value(params, "wind_sample_rate_Hz") if sample_rate_hz is None else float(sample_rate_hz)
    grid = make_grid(
        duration, rate, _value(params, "wind_cutoff_frequency_Hz"), _value(params, "wind_frequency_count_1"), origin
    )
    order = np.argsort(x, kind="stable")
    xs = x[order]
    if mean_speed_m_s == 0.0:
        zeros = np.zeros((x.size, grid.n_times))
        return WindField(grid.time_s, xs, zeros, zeros.copy(), 0.0, seed)
    if lazy and method == "markov":
        return LazyWindField(grid, xs, mean_speed_m_s, params, seed, admittance_u, admittance_w, wind_angle_deg)
    phases = draw_phases(seed, x.size, grid.n_freq)
    combine = _combine_markov if method == "markov" else _combine_cholesky
    out = {}
    for comp, adm in ((_U, admittance_u), (_W, admittance_w)):
        b = combine(comp, grid, xs, mean_speed_m_s, params, phases[comp], adm, wind_angle_deg)
        out[comp] = _fft_sum(b, grid)
    return WindField(grid.time_s, xs, out[_U], out[_W], float(mean_speed_m_s), seed)


def simulate_direct(
    component: str,
    mean_speed_m_s: float,
    x_points_m: np.ndarray,
    time_s: np.ndarray,
    phases: np.ndarray,
    params: Mapping[str, Any],
    cutoff_hz: float,
    n_freq: int,
    admittance=None,
    wind_angle_deg: float = 90.0,
) -> np.ndarray:
    """The double sum of Eq. (19) evaluated literally (for verification and the benchmark).

    ``v_j(t) = 2√Δω Σ_{m≤j} Σ_l |H_jm(ω_l)| cos(ω_l t − θ_jm(ω_l) + φ_ml)`` with ``H`` from a numerical
    Cholesky factorisation of each ``S⁰(ω_l)``; cost O(n² N T). Points must be sorted. ``θ_jm = −arg H_jm``,
    so that the sum is ``Re Σ_l B_j(ω_l) e^{iω_l t}`` of the FFT form with the cross-spectrum
    ``S⁰_jk = E[B_j B_k*]`` (zero at β = 90°, where H is real).

    Returns
    -------
    numpy.ndarray
        Shape ``(n, len(time_s))``, m/s.
    """
    x = np.asarray(x_points_m, dtype=float)
    t = np.asarray(time_s, dtype=float)
    d_omega = 2.0 * math.pi * cutoff_hz / n_freq
    omega = (np.arange(n_freq) + 0.5) * d_omega
    h = cholesky_factors(component, omega, x, mean_speed_m_s, params, admittance,
                         wind_angle_deg=wind_angle_deg)  # (N, n, n), real at 90°
    mag = np.abs(h)
    theta = -np.angle(h)
    n = x.size
    v = np.zeros((n, t.size))
    for m in range(n):
        arg = omega[:, None] * t[None, :] + phases[m][:, None]  # (N, T)
        c, s = np.cos(arg), np.sin(arg)
        for j in range(m, n):
            # cos(a − θ) = cos a cos θ + sin a sin θ
            v[j] += (mag[:, j, m] * np.cos(theta[:, j, m])) @ c + (mag[:, j, m] * np.sin(theta[:, j, m])) @ s
    return 2.0 * math.sqrt(d_omega) * v


def plot_wind_field(field: WindField, path: str | Path, points: Sequence[int] = (0,)) -> None:
    """Time histories of u and w at the given point indices (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for j in points:
        axes[0].plot(field.time_s, field.u_m_s[j], lw=0.6, label=f"x = {field.x_m[j]:.0f} m")
        axes[1].plot(field.time_s, field.w_m_s[j], lw=0.6)
    axes[0].set_ylabel("u (m/s)")
    axes[1].set_ylabel("w, up (m/s)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"Turbulent wind, mean speed {field.mean_speed_m_s} m/s", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- the wind on the track alignment (issue 20) ------------------------------------------------------------
WIND_ANGLE_REFERENCES = ("track", "ground")
"""How ``wind_angle_deg`` is read on a curved alignment (:func:`local_wind_angle`)."""

DEFAULT_WIND_ANGLE_REFERENCE = "track"
"""The characteristic-wind-curve convention of EN 14067-6: the wind angle is relative to the local track."""


def local_wind_angle(beta_deg: float, reference: str, alignment, x_m):
    """The wind angle β [deg] to the local track at the stations ``x_m`` [m].

    ``reference = "track"`` (the CWC convention, default): ``wind_angle_deg`` is the angle to the local track
    everywhere, β(x) = β. ``"ground"``: the wind's direction is fixed in the ground and ``wind_angle_deg`` is its
    angle to the track at the alignment's first station; where the track has turned by the heading ψ(x)
    (:meth:`railcosim.models.alignment.Alignment.heading`, positive toward +z, the left) the wind that came from
    β comes from β(x) = β + ψ(x) (a left turn brings a wind from the right round toward the rear). Straight track
    (``alignment`` None) gives β everywhere."""
    x = np.asarray(x_m, dtype=float)
    if reference == "track" or alignment is None:
        return np.full(x.shape, float(beta_deg)) if x.ndim else float(beta_deg)
    return beta_deg + np.degrees(alignment.heading(x))


def wind_angle_range_problem(beta_deg: float, reference: str, alignment, x_lo: float, x_hi: float,
                             origin: str) -> str | None:
    """A problem when the ground-fixed wind's angle to the track leaves 0..180 deg between ``x_lo`` and ``x_hi``
    (the model's wind comes from the right, blowing toward +z); None otherwise."""
    if reference == "track" or alignment is None:
        return None
    beta = local_wind_angle(beta_deg, reference, alignment, np.linspace(x_lo, x_hi, 2001))
    lo, hi = float(np.min(beta)), float(np.max(beta))
    if lo < 0.0 or hi > 180.0:
        return (f"{origin}: wind_angle_reference: the ground-fixed wind at wind_angle_deg = {beta_deg:g} deg reaches "
                f"{lo:.1f}..{hi:.1f} deg to the track along the alignment ({x_lo:g}..{x_hi:g} m); the model's wind "
                f"comes from the right (0..180 deg): use wind_angle_reference = \"track\" or another angle")
    return None
