"""Wind field: von Kármán spectra (Eq. 26), coherence (Eq. 27), Shinozuka–Deodatis simulation (Eq. 19)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.signal import csd, welch

from railcosim.models.errors import InputError
from railcosim.models.params import load_parameters
from railcosim.models.wind import (
    WIND_SPECS,
    WindField,
    cholesky_factors,
    draw_phases,
    load_wind_field,
    make_grid,
    resolved_variance_fraction,
    root_coherence,
    simulate_direct,
    simulate_wind_field,
    von_karman_u,
    von_karman_w,
    wind_points,
)

PARAMS_FILE = Path(__file__).resolve().parents[1] / "scenarios" / "params" / "wind_xu2006.toml"
UBAR = 20.0


@pytest.fixture(scope="module")
def params():
    return load_parameters(PARAMS_FILE, WIND_SPECS)


@pytest.fixture(scope="module")
def small(params):
    """A reduced grid for statistics: 10 Hz sampling, cut-off 5 Hz, N = 2048 (period 409.6 s)."""
    p = dict(params.values)
    p.update(wind_cutoff_frequency_Hz=5.0, wind_frequency_count_1=2048)
    return p


def test_parameter_file_is_complete_and_paper_values(params):
    assert params["sigma_u_per_mean_1"] == 0.15 and params["sigma_w_per_mean_1"] == 0.075
    assert params["length_scale_u_m"] == 45.0 and params["length_scale_w_m"] == 15.0
    x = wind_points(params)
    assert x.size == 219 and x[1] - x[0] == 5.0
    g = make_grid(
        params["wind_duration_s"],
        params["wind_sample_rate_Hz"],
        params["wind_cutoff_frequency_Hz"],
        params["wind_frequency_count_1"],
    )
    assert g.n_times == 8201 and g.period_s >= 164.0 and g.fft_len == 16384


@pytest.mark.parametrize("spectrum,length", [(von_karman_u, 45.0), (von_karman_w, 15.0)])
def test_spectra_integrate_to_variance(spectrum, length):
    # Eq. 26 is normalised: ∫_0^∞ S dn = σ² (closed form for u: (4/√70.8)·√π Γ(1/3)/(2Γ(5/6)) = 1.0000);
    # quadrature in log n, tolerance 2e-3 covers the 4-digit constants 70.8, 283, 755 of the formula.
    val = quad(lambda s: float(spectrum(math.exp(s), UBAR, 2.0, length)) * math.exp(s), -30, 12, limit=400)[0]
    assert val == pytest.approx(4.0, rel=2e-3)


def test_resolved_fraction_closed_form_matches_quadrature():
    for n_up in (0.5, 5.0, 25.0):
        q = quad(
            lambda s: float(von_karman_u(math.exp(s), UBAR, 1.0, 45.0)) * math.exp(s), -40, math.log(n_up), limit=400
        )[0]
        assert resolved_variance_fraction("u", n_up, UBAR, 45.0) == pytest.approx(q, rel=1e-8)
    # the tail above the paper's Nyquist 25 Hz against the inertial-range asymptotes of Eq. 26
    # (S/σ² → c·a·(a n)^(−5/3), tail = c·(3/2)(a n_up)^(−2/3)); at a·n_up ≥ 18 the neglected terms are
    # O(1/(70.8 (a n)²)) < 1e-4 relative, so 1 % is ample. (1.2 % of var(u), 2.0 % of var(w) at 20 m/s.)
    # Eq. 26's 3-4 digit constants make the total 1 - 1.3e-4 (u), so the tail is taken from the total.
    for comp, fn, length, c in (
        ("u", von_karman_u, 45.0, 4 / 70.8 ** (5 / 6)),
        ("w", von_karman_w, 15.0, 4 * 755 / 283 ** (11 / 6)),
    ):
        a = length / UBAR
        tail = c * 1.5 * (a * 25.0) ** (-2 / 3)
        total = quad(
            lambda s, fn=fn, length=length: float(fn(math.exp(s), UBAR, 1.0, length)) * math.exp(s), -40, 15, limit=400
        )[0]
        assert total - resolved_variance_fraction(comp, 25.0, UBAR, length) == pytest.approx(tail, rel=0.01)


def test_markov_factor_equals_numerical_cholesky(small):
    # the closed-form factor for exponential coherence on a line (irregular spacing on purpose)
    x = np.array([0.0, 3.0, 11.0, 12.5, 30.0])
    omega = np.array([0.05, 0.7, 3.0, 20.0])
    h = cholesky_factors("u", omega, x, UBAR, small)
    s0 = h[:, 0, 0] ** 2
    k = 10.0 * omega / (2 * math.pi) / UBAR
    rho = np.exp(-k[:, None] * np.diff(x)[None, :])
    for li in range(omega.size):
        L = np.zeros((x.size, x.size))
        for j in range(x.size):
            for m in range(j + 1):
                s_m = 1.0 if m == 0 else math.sqrt(1 - rho[li, m - 1] ** 2)
                L[j, m] = np.prod(rho[li, m:j]) * s_m
        np.testing.assert_allclose(h[li], math.sqrt(s0[li]) * L, rtol=1e-9, atol=1e-12 * math.sqrt(s0[li]))


def test_fft_equals_direct_double_sum(small):
    # same phases, 6 unevenly spaced points, N = 256, cut-off 5 Hz, 10 Hz, 25.5 s: rounding only
    p = dict(small)
    p.update(wind_frequency_count_1=256)
    x = np.array([0.0, 5.0, 10.0, 20.0, 35.0, 36.0])
    g = make_grid(25.5, 10.0, 5.0, 256)
    markov = simulate_wind_field(UBAR, x, 25.5, 10.0, 3, p)
    chol = simulate_wind_field(UBAR, x, 25.5, 10.0, 3, p, method="cholesky")
    ph = draw_phases(3, x.size, 256)
    for comp, arr_m, arr_c in (("u", markov.u_m_s, chol.u_m_s), ("w", markov.w_m_s, chol.w_m_s)):
        direct = simulate_direct(comp, UBAR, x, g.time_s, ph[comp], p, 5.0, 256)
        scale = np.abs(direct).max()
        np.testing.assert_allclose(arr_m, direct, atol=1e-10 * scale)
        np.testing.assert_allclose(arr_c, direct, atol=1e-10 * scale)


@pytest.fixture(scope="module")
def stats(small):
    """24 seeds x 40 points at 5 m, 400 s at 10 Hz."""
    x = np.arange(40) * 5.0
    ms = {"u": [], "w": []}
    psd = {"u": 0.0, "w": 0.0}
    co = {"u": 0.0, "w": 0.0}
    co2 = {"u": 0.0, "w": 0.0}
    n_seeds = 24
    for s in range(n_seeds):
        f = simulate_wind_field(UBAR, x, 400.0, 10.0, s, small)
        for c, a in (("u", f.u_m_s), ("w", f.w_m_s)):
            ms[c].append(np.mean(a * a))
            fr, p = welch(a, fs=10.0, nperseg=512, axis=1)
            psd[c] = psd[c] + p.mean(0) / n_seeds
            _, q = csd(a[:-1], a[1:], fs=10.0, nperseg=512, axis=1)  # D = 5 m pairs
            co[c] = co[c] + q.real.mean(0) / n_seeds
            _, q = csd(a[:-2], a[2:], fs=10.0, nperseg=512, axis=1)  # D = 10 m pairs
            co2[c] = co2[c] + q.real.mean(0) / n_seeds
    return fr, ms, psd, co, co2


def test_standard_deviations(stats, small):
    # Target: σ = 0.15ū (u), 0.075ū (w) times √(fraction of σ² below the 5 Hz cut-off), the closed-form
    # resolved fraction (0.957 for u, 0.944 for w): the tail above n_up is not simulated, by design.
    # The mean square (no mean removal; the process is zero-mean) averaged over 24 seeds x 40 points:
    # the seed-to-seed scatter of σ is ~1 % (measured), so the mean has a standard error of ~0.25 %;
    # 2 % is ~8 standard errors and still detects a wrong normalisation (factor √2 or 2π) by far.
    _, ms, *_ = stats
    for c, ratio, length in (("u", 0.15, 45.0), ("w", 0.075, 15.0)):
        target = (
            ratio * UBAR * math.sqrt(resolved_variance_fraction(c, small["wind_cutoff_frequency_Hz"], UBAR, length))
        )
        assert math.sqrt(np.mean(ms[c])) == pytest.approx(target, rel=0.02)


def test_auto_spectra_match_von_karman(stats):
    # Welch (512-point Hann, 0.02 Hz resolution) over 24 seeds x 40 points; neighbouring points are strongly
    # coherent at low frequency, so the effective number of averages is ~24 x 14 x (a few); measured
    # scatter ≤ 4 %; 10 % over 0.05-4 Hz (below the 5 Hz cut-off; above 0.05 Hz the window's leakage
    # from the spectral peak is negligible).
    fr, _, psd, *_ = stats
    m = (fr >= 0.05) & (fr <= 4.0)
    ru = psd["u"][m] / von_karman_u(fr[m], UBAR, 0.15 * UBAR, 45.0)
    rw = psd["w"][m] / von_karman_w(fr[m], UBAR, 0.075 * UBAR, 15.0)
    assert np.all(np.abs(ru - 1) < 0.10), (ru.min(), ru.max())
    assert np.all(np.abs(rw - 1) < 0.10), (rw.min(), rw.max())


def test_coherence_matches_eq27(stats):
    # Real part of the normalised cross-spectrum (the root-coherence of Eq. 27, which has no phase) at
    # D = 5 m and 10 m vs exp(−C D n/ū), 0.02-1 Hz. An absolute tolerance of 0.05: the estimator's
    # scatter is ~0.01-0.02 (measured over seed batches); a wrong decay (e.g. coh instead of √coh,
    # i.e. exp(−2CDn/ū)) misses by up to 0.25.
    fr, _, psd, co, co2 = stats
    m = (fr >= 0.02) & (fr <= 1.0)
    for c, decay in (("u", 10.0), ("w", 8.0)):
        for cross, dist in ((co[c], 5.0), (co2[c], 10.0)):
            err = cross[m] / psd[c][m] - root_coherence(fr[m], dist, UBAR, decay)
            assert np.max(np.abs(err)) < 0.05, (c, dist, np.max(np.abs(err)))


def test_zero_mean_wind_gives_zero_field(params):
    f = simulate_wind_field(0.0, [0.0, 5.0, 10.0], 10.0, 50.0, 1, params)
    assert f.u_m_s.shape == (3, 501)
    assert not np.any(f.u_m_s) and not np.any(f.w_m_s)
    assert f.sample(3.0, 7.0) == (0.0, 0.0)


def test_sample_is_bilinear_and_checks_range(tmp_path):
    # a field linear in x and t plus an x·t term is reproduced exactly by bilinear interpolation
    t = np.arange(0, 10.01, 0.5)
    x = np.array([0.0, 5.0, 10.0, 15.0])
    X, T = np.meshgrid(x, t, indexing="ij")
    field = WindField(t, x, 1 + 0.3 * X - 0.2 * T + 0.01 * X * T, 2 - X + T, 20.0)
    xs = np.array([0.0, 2.5, 7.3, 14.99, 15.0])
    ts = np.array([0.0, 0.25, 3.3, 9.99, 10.0])
    u, w = field.sample(ts, xs)
    np.testing.assert_allclose(u, 1 + 0.3 * xs - 0.2 * ts + 0.01 * xs * ts, rtol=1e-12)
    np.testing.assert_allclose(w, 2 - xs + ts, rtol=1e-12, atol=1e-12)
    for a, b, uu, ww in zip(ts, xs, u, w):  # the scalar fast path agrees
        assert field.sample(a, b) == pytest.approx((uu, ww), rel=1e-12, abs=1e-12)
    with pytest.raises(ValueError):
        field.sample(10.5, 3.0)
    with pytest.raises(ValueError):
        field.sample(np.array([1.0]), np.array([16.0]))
    # non-uniform points use the bisection path
    xn = np.array([0.0, 1.0, 4.0, 9.0])
    Xn, Tn = np.meshgrid(xn, t, indexing="ij")
    fn = WindField(t, xn, 3 * Xn + Tn, 0 * Xn, 20.0)
    assert fn.sample(2.0, 6.5)[0] == pytest.approx(3 * 6.5 + 2.0, rel=1e-12)
    path = tmp_path / "wind.npz"
    field.save_npz(path)
    g = load_wind_field(path)
    np.testing.assert_array_equal(g.u_m_s, field.u_m_s)
    assert g.mean_speed_m_s == 20.0


def test_reproducible_and_u_w_independent_streams(small):
    x = np.arange(5) * 5.0
    a = simulate_wind_field(UBAR, x, 50.0, 10.0, 9, small)
    b = simulate_wind_field(UBAR, x, 50.0, 10.0, 9, small)
    c = simulate_wind_field(UBAR, x, 50.0, 10.0, 10, small)
    np.testing.assert_array_equal(a.u_m_s, b.u_m_s)
    assert not np.allclose(a.u_m_s, c.u_m_s)
    ph = draw_phases(9, 5, 2048)
    assert not np.allclose(ph["u"], ph["w"])


def test_bad_inputs(params, tmp_path):
    with pytest.raises(InputError, match="mean_speed_m_s: expected a value >= 0"):
        simulate_wind_field(-1.0, None, None, None, 1, params)
    with pytest.raises(InputError, match="wind_cutoff_frequency_Hz: expected <= half the sample rate"):
        make_grid(10.0, 10.0, 6.0, 1200)
    with pytest.raises(InputError, match="repeats after"):
        make_grid(164.0, 50.0, 25.0, 2048)
    with pytest.raises(InputError, match="integer"):
        make_grid(10.0, 50.0, 25.0, 1001.5)
    bad = PARAMS_FILE.read_text().replace("length_scale_u_m", "length_scale_uu_m")
    p = tmp_path / "bad_wind.toml"
    p.write_text(bad)
    with pytest.raises(InputError) as exc:
        load_parameters(p, WIND_SPECS)
    text = str(exc.value)
    assert "length_scale_uu_m: unknown parameter" in text and "length_scale_u_m: missing" in text


@pytest.mark.parametrize("angle", [60.0, 135.0])
def test_oblique_wind_fft_markov_cholesky_and_direct_sum_agree(small, angle):
    """An oblique wind (β ≠ 90°): complex coherence; the Markov recursion, the numerical Cholesky of the
    Hermitian matrices and the literal double sum of Eq. 19 (θ_jm = −arg H_jm) give the same field."""
    p = dict(small)
    p.update(wind_frequency_count_1=256)
    x = np.array([0.0, 5.0, 10.0, 20.0, 35.0, 36.0])
    g = make_grid(25.5, 10.0, 5.0, 256)
    markov = simulate_wind_field(UBAR, x, 25.5, 10.0, 3, p, wind_angle_deg=angle)
    chol = simulate_wind_field(UBAR, x, 25.5, 10.0, 3, p, method="cholesky", wind_angle_deg=angle)
    ph = draw_phases(3, x.size, 256)
    direct = simulate_direct("u", UBAR, x, g.time_s, ph["u"], p, 5.0, 256, wind_angle_deg=angle)
    scale = np.abs(direct).max()
    np.testing.assert_allclose(markov.u_m_s, direct, atol=1e-10 * scale)
    np.testing.assert_allclose(chol.u_m_s, direct, atol=1e-10 * scale)
    straight = simulate_wind_field(UBAR, x, 25.5, 10.0, 3, p)
    np.testing.assert_array_equal(markov.u_m_s[0], straight.u_m_s[0])  # the first point's own history stands


def test_oblique_wind_cross_spectrum_has_the_taylor_lag(small):
    """β = 45°: the normalised cross-spectrum of points 5 m apart is exp(−C D n/ū)·exp(−iωτ) with the frozen-
    turbulence lag τ = −D cos β/ū = −0.177 s (the point ahead sees the head-wind component's eddies first).
    16 seeds x 20 points, 400 s at 10 Hz, 0.02-1 Hz; tolerance 0.06 on the complex value (scatter ~0.02;
    no lag, or the opposite sign, misses by up to 0.9 at 1 Hz)."""
    x = np.arange(20) * 5.0
    beta = 45.0
    co, psd = 0.0, 0.0
    for s in range(16):
        a = simulate_wind_field(UBAR, x, 400.0, 10.0, s, small, wind_angle_deg=beta).u_m_s
        fr, q = csd(a[:-1], a[1:], fs=10.0, nperseg=512, axis=1)  # E[X_j* X_{j+1}]
        _, p = welch(a, fs=10.0, nperseg=512, axis=1)
        co, psd = co + q.mean(0), psd + p.mean(0)
    m = (fr >= 0.02) & (fr <= 1.0)
    tau = -5.0 * math.cos(math.radians(beta)) / UBAR
    want = root_coherence(fr[m], 5.0, UBAR, 10.0) * np.exp(-2j * math.pi * fr[m] * tau)
    err = np.abs(co[m] / psd[m] - want)
    assert err.max() < 0.06, err.max()


@pytest.mark.parametrize("angle", [90.0, 60.0])
@pytest.mark.parametrize("points", ["uniform", "scattered"])
def test_lazy_rows_are_the_whole_fields_bit_for_bit(params, angle, points):
    """The lazy field's recursion (phases drawn for many rows at once, in chunks, the factors of a row distance
    kept) and its time histories are those of the whole field computed at once, to the last bit: computed all at
    once (more rows than a chunk) and a few rows at a time, on a uniform grid and on scattered points."""
    from railcosim.models.wind import LazyWindField, _combine_markov

    p = dict(params.values)
    p.update(wind_duration_s=20.0, wind_frequency_count_1=1024.0)
    n = LazyWindField._CHUNK + 30
    x = wind_points(p)[:n] if points == "uniform" else np.sort(np.random.default_rng(3).uniform(0.0, 500.0, n))
    whole = simulate_wind_field(UBAR, x, None, None, 7, p, wind_angle_deg=angle)
    at_once = simulate_wind_field(UBAR, x, None, None, 7, p, wind_angle_deg=angle, lazy=True)
    at_once._cover(0, n - 1)
    by_rows = simulate_wind_field(UBAR, x, None, None, 7, p, wind_angle_deg=angle, lazy=True)
    for i in range(0, n, 5):
        by_rows._cover(i, i)
    grid = make_grid(20.0, p["wind_sample_rate_Hz"], p["wind_cutoff_frequency_Hz"], 1024)
    phases = draw_phases(7, n, grid.n_freq)
    for c, comp in enumerate(("u", "w")):
        b = _combine_markov(comp, grid, x, UBAR, p, phases[comp], None, angle)
        assert np.array_equal(at_once._b[c], b) and np.array_equal(by_rows._b[c], b)
    for lazy in (at_once, by_rows):
        assert np.array_equal(lazy.u_m_s, whole.u_m_s) and np.array_equal(lazy.w_m_s, whole.w_m_s)


@pytest.mark.parametrize("angle", [90.0, 60.0])
def test_lazy_field_equals_the_whole_field(params, angle):
    """The field computed row by row as it is sampled (the run's default) against the whole field computed
    at once (the reference): the same values at every point, sampled forwards, backwards and as arrays, and
    the same phase draws (a generator's (n, N) draw against n draws of N)."""
    x = wind_points(params)
    whole = simulate_wind_field(UBAR, x, None, None, 7, params, wind_angle_deg=angle)
    lazy = simulate_wind_field(UBAR, x, None, None, 7, params, wind_angle_deg=angle, lazy=True)
    assert type(lazy).__name__ == "LazyWindField"
    rng = np.random.default_rng(0)
    scale = float(np.std(whole.u_m_s))
    # a car body moving along 80 m of the field, then one behind it and a jump to the far end
    for xs in (np.linspace(300.0, 380.0, 200), np.linspace(120.0, 100.0, 50), [1089.0, 0.0, 537.3]):
        for xv in xs:
            t = float(rng.uniform(0.0, 100.0))
            a, b = whole.sample(t, xv), lazy.sample(t, xv)
            assert abs(a[0] - b[0]) <= 1e-12 * scale and abs(a[1] - b[1]) <= 1e-12 * scale, (t, xv)
        if xs[0] == 300.0:  # rows 60..76 read, at most _AHEAD more computed: not the whole field
            assert lazy._lo == 60 and 77 <= lazy._hi <= 77 + type(lazy)._AHEAD
    tt, xx = rng.uniform(0.0, 160.0, 500), rng.uniform(0.0, 1090.0, 500)
    np.testing.assert_allclose(lazy.sample(tt, xx)[0], whole.sample(tt, xx)[0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(lazy.u_m_s, whole.u_m_s, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(lazy.w_m_s, whole.w_m_s, rtol=0, atol=1e-12 * scale)
    with pytest.raises(ValueError, match="outside"):
        lazy.sample(1.0, 2000.0)
