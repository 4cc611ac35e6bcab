"""The wind field (Eqs. 38-50, 56-61): shear, intensities, schedules, Dryden statistics.

The turbulence tests check the discretised filters against their specification, the
MIL-HDBK-1797 Dryden spectra (docs/turbulence.md), with tolerances set from the standard
error of each estimator for the record length used (stated next to each check).  Every
random record has a fixed seed, so the tests are deterministic.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from numba import njit
from scipy import integrate, signal

from quadwind.cli import main
from quadwind.config import ConfigError
from quadwind.kernels import turbulence as codes
from quadwind.kernels.turbulence import intensities, scale_lengths
from quadwind.kernels.wind import cos_sin, schedule_eval, shear_speed
from quadwind.models.turbulence import dryden
from quadwind.models.wind import power_law
from quadwind.runs.wind import wind_columns, wind_record
from quadwind.sim import build_model, load, simulate, turbulence_noise

# any Dryden bundle: init, output and advance read only their state and step parameters
_P = dryden.Dryden(True, 0, 0, 10.0, 1.0, 1.0, 0.1)


def build_wind(cfg):
    return build_model(cfg, "wind")


def mean_wind_E(w, t, z):
    return power_law.at_height(w, power_law.at_time(w, t), z)


@njit(cache=True)
def dryden_init(P, n5):
    """The model's initial state from five normals."""
    return dryden.init(P, n5.reshape(1, 5))


@njit(cache=True)
def dryden_output(P, s, su, sv, sw):
    return dryden.output(P, s, (su, sv, sw, 1.0, 1.0, 1.0, 1.0))


@njit(cache=True)
def dryden_step(P, s, V, Lu, Lv, Lw, h, n5):
    """The model's exact step over ``h`` with five normals."""
    return dryden.advance(P, s, (1.0, 1.0, 1.0, Lu, Lv, Lw, V), h, n5.reshape(1, 5), 0)


D2R = math.pi / 180.0
W5 = 12.0 * 5.0**0.143  # Scenario 1 mean speed at 5 m (Eq. 41 with z0 = 1 m)


# --------------------------------------------------------------------------------------
# record generators (noise drawn inside numba so long records need no big noise array)


@njit(cache=True)
def _dryden_record(P, rng, V, Lu, Lv, Lw, h, n, every):
    """``n`` outputs (unit intensities) spaced ``every`` steps of ``h``, stationary start."""
    n5 = np.empty(5)
    for i in range(5):
        n5[i] = rng.standard_normal()
    s = dryden_init(P, n5)
    out = np.empty((n, 3))
    for k in range(n):
        o = dryden_output(P, s, 1.0, 1.0, 1.0)
        for i in range(3):
            out[k, i] = o[i]
        for _ in range(every):
            for i in range(5):
                n5[i] = rng.standard_normal()
            s = dryden_step(P, s, V, Lu, Lv, Lw, h, n5)
    return out


@njit(cache=True)
def _ensemble_switch(P, rng, m, h, n1, p1, n2, p2):
    """``m`` independent filters: ``n1`` steps with ``p1 = (V, Lu, Lv, Lw)``, then ``n2``
    with ``p2``.  Returns the unit-intensity outputs at every step, ``(n1 + n2 + 1, m, 3)``."""
    out = np.empty((n1 + n2 + 1, m, 3))
    n5 = np.empty(5)
    for j in range(m):
        for i in range(5):
            n5[i] = rng.standard_normal()
        s = dryden_init(P, n5)
        o = dryden_output(P, s, 1.0, 1.0, 1.0)
        for i in range(3):
            out[0, j, i] = o[i]
        for k in range(n1 + n2):
            p = p1 if k < n1 else p2
            for i in range(5):
                n5[i] = rng.standard_normal()
            s = dryden_step(P, s, p[0], p[1], p[2], p[3], h, n5)
            o = dryden_output(P, s, 1.0, 1.0, 1.0)
            for i in range(3):
                out[k + 1, j, i] = o[i]
    return out


# --------------------------------------------------------------------------------------
# analytic Dryden spectra (docs/turbulence.md), one-sided per Hz in temporal frequency


def psd_u(f, sigma, L, V):
    """``S(f) = 2 pi Phi_t(2 pi f)``, ``Phi_t(omega) = Phi(omega / V) / V`` (Eq. 42)."""
    x = 2.0 * np.pi * np.asarray(f) * L / V
    return sigma**2 * (4.0 * L / V) / (1.0 + x * x)


def psd_vw(f, sigma, L, V):
    """As :func:`psd_u` for the lateral / vertical form (Eqs. 43-44)."""
    x = 2.0 * np.pi * np.asarray(f) * L / V
    return sigma**2 * (4.0 * L / V) * (1.0 + 12.0 * x * x) / (1.0 + 4.0 * x * x) ** 2


def aliased(psd, f, fs, kmax=4000):
    """PSD of the process sampled at ``fs``: ``sum_k S(|f + k fs|)`` for ``0 <= f <= fs/2``.

    An exact discretisation samples the continuous process, so its record has exactly
    this spectrum; the tail beyond ``kmax`` is below 1e-6 of the value here.
    """
    k = np.arange(-kmax, kmax + 1)[:, None]
    return psd(np.abs(f[None, :] + k * fs)).sum(axis=0)


def welch(x, fs, nperseg):
    return signal.welch(
        x, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, detrend="constant"
    )


def autocorr(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_analytic_spectra_integrate_to_the_variance():
    # the reference itself: one-sided, integral over f >= 0 equals sigma^2
    for psd in (psd_u, psd_vw):
        val, err = integrate.quad(lambda f, p=psd: p(f, 1.7, 3.0, 9.0), 0, np.inf, limit=400)
        assert val == pytest.approx(1.7**2, rel=1e-6)


# --------------------------------------------------------------------------------------
# shear, intensities, scale lengths


def test_shear_power_law_at_chosen_heights():
    for z, W in ((1.0, 12.0), (5.0, 12.0 * 5.0**0.143), (20.0, 12.0 * 20.0**0.143)):
        assert shear_speed(12.0, z, 1.0, 0.143, 0.1) == pytest.approx(W, rel=1e-14)
    assert 12.0 * 5.0**0.143 == pytest.approx(15.105, abs=5e-4)
    # z0 = 10 m: W(10) = W_z0
    assert shear_speed(7.0, 10.0, 10.0, 0.2, 0.1) == pytest.approx(7.0, rel=1e-14)
    assert shear_speed(7.0, 2.5, 10.0, 0.2, 0.1) == pytest.approx(7.0 * 0.25**0.2, rel=1e-14)


def test_shear_and_turbulence_laws_clamp_below_min_height():
    Wmin = 12.0 * 0.1**0.143
    for z in (0.0, 0.05, -1.0):
        assert shear_speed(12.0, z, 1.0, 0.143, 0.1) == pytest.approx(Wmin, rel=1e-14)
        assert intensities(10.0, z, codes.LAW_NOTES, 0.1) == intensities(
            10.0, 0.1, codes.LAW_NOTES, 0.1
        )
        assert scale_lengths(z, 1.0, 0.1) == scale_lengths(0.1, 1.0, 0.1)
    assert scale_lengths(0.0, 1.0, 0.1)[2] == pytest.approx(0.035)
    # above min_height the clamp is inactive
    assert shear_speed(12.0, 0.2, 1.0, 0.143, 0.1) > Wmin


def test_intensities_at_5m_match_notes():
    W = W5
    f = (1.0 / 5.0) ** 0.01
    hand = (3.51 * f - 3.23, 2.13 * f - 1.95, 1.17 * f - 1.06)  # Eqs. (45)-(47)
    got = intensities(W, 5.0, codes.LAW_NOTES, 0.1)
    for g, r, notes in zip(got, hand, (0.224, 0.146, 0.091), strict=True):
        assert g == pytest.approx(r * W, rel=1e-12)
        assert g / W == pytest.approx(notes, abs=6e-4)  # the reading rounds to 3 decimals
    # proportional to W, decreasing with height
    assert intensities(2 * W, 5.0, codes.LAW_NOTES, 0.1)[0] == pytest.approx(2 * got[0])
    assert intensities(W, 50.0, codes.LAW_NOTES, 0.1)[0] < got[0]


def test_log_law_intensities():
    su, sv, sw = intensities(10.0, 5.0, codes.LAW_LOG, 0.1)
    assert su == pytest.approx(10.0 / math.log(5.0 / 0.01), rel=1e-12)
    assert (sv, sw) == pytest.approx((0.8 * su, 0.5 * su), rel=1e-12)


def test_scale_lengths_at_5m_match_notes():
    Lu, Lv, Lw = scale_lengths(5.0, 1.0, 0.1)
    assert Lu == pytest.approx(280.0 * 5.0**0.35, rel=1e-12)  # Eq. (48)
    assert Lv == pytest.approx(140.0 * 5.0**0.48, rel=1e-12)  # Eq. (49)
    assert Lw == pytest.approx(0.35 * 5.0, rel=1e-12)  # Eq. (50)
    assert (Lu, Lv, Lw) == pytest.approx((491.8, 303.1, 1.75), abs=0.06)


# --------------------------------------------------------------------------------------
# schedules (Eqs. 56-61)


def gamma_s1(t):
    """Eq. (59) as read in docs/interpretations.md, rad."""
    if t < 30:
        return 0.0
    if t < 50:
        return D2R * (t - 30)
    if t < 60:
        return math.pi / 9
    if t < 90:
        return D2R * (80 - t)
    return -math.pi / 18


def gamma_s2(t, continuous=False):
    """Eq. (61): the printed ``pi/180 (90 - t)`` after 60 s, or the continuous reading."""
    if t < 30:
        return 0.0
    if t < 50:
        return math.pi / 90 * (t - 30)
    if t < 60:
        return 2 * math.pi / 9
    return D2R * ((100 if continuous else 90) - t)


def speed_s2(t):
    """Eq. (60), m/s."""
    return 3.0 if t < 30 else 10.0 if t < 50 else 5.0 if t < 60 else 6.0


TIMES = [0.0, 10.0, 29.9, 30.0, 35.5, 40.0, 49.99, 50.0, 55.0, 60.0, 61.0, 75.0, 89.5, 90.0]
TIMES += [95.0, 99.999, 100.0]


def _gam(w, t):
    return schedule_eval(t, w.dir_end, w.dir_v0, w.dir_rate)


def _spd(w, t):
    return schedule_eval(t, w.sp_end, w.sp_v0, w.sp_rate)


@pytest.mark.parametrize(
    "name, gamma, speed",
    [
        ("paper-s1", gamma_s1, lambda t: 12.0),
        ("paper-s2", gamma_s2, speed_s2),
        ("paper-s2-continuous", lambda t: gamma_s2(t, True), speed_s2),
    ],
)
def test_schedules_match_the_paper_formulas(name, gamma, speed):
    w = build_wind(load(name))
    for t in TIMES:
        assert _gam(w, t) == pytest.approx(gamma(t), abs=1e-12), t
        assert _spd(w, t) == pytest.approx(speed(t), abs=1e-12), t
    # mean wind vector: R_gamma [W(z), 0, 0] (Eqs. 39-41)
    for t in (10.0, 40.0, 75.0):
        vw = mean_wind_E(w, t, 5.0)
        W = speed(t) * 5.0**0.143
        g = gamma(t)
        assert vw == pytest.approx([W * math.cos(g), W * math.sin(g), 0.0], abs=1e-12)


def _bits(x):
    return np.float64(x).view(np.int64)


def _direction_bundle(pieces):
    """A power-law bundle with the direction pieces ``(until, start_deg, rate_deg_s)``."""
    from types import SimpleNamespace as Piece

    sched = [Piece(until=u, start=v, rate=r) for u, v, r in pieces]
    de, dv, dr = power_law.schedule_tuples("d", sched, math.pi / 180.0)
    se, sv, sr = power_law.schedule_tuples("s", [Piece(until=math.inf, start=5.0, rate=0.0)])
    return power_law.PowerLaw(True, 1.0, 0.143, 0.1, se, sv, sr, de, dv, dr, power_law._cs(dv, dr))


@pytest.mark.parametrize("n", [5, 40])  # tuples (up to 16 pieces) and arrays (longer)
def test_constant_direction_pieces_give_the_bits_of_the_angle_formula(n):
    # at_time takes a constant piece's cos and sin from a table built once; they must be
    # those of the angle v0 + rate (t - start), sign of zero included (sin(-0.0) = -0.0)
    pieces = []
    for i in range(n):
        until = 10.0 * (i + 1) if i < n - 1 else math.inf
        start = (-0.0, 0.0, 17.0, -33.5)[i % 4]
        rate = (0.0, -0.0, 1.5, 0.0, -2.0)[i % 5]
        pieces.append((until, start, rate))
    w = _direction_bundle(pieces)
    assert (len(w.dir_end) > 16) == (n > 16)
    times = np.concatenate([np.linspace(0.0, 10.0 * n + 5.0, 4001), 10.0 * np.arange(n)])
    for t in times:
        _, c, s = power_law.at_time(w, float(t))
        gam = schedule_eval(float(t), w.dir_end, w.dir_v0, w.dir_rate)
        c0, s0 = cos_sin(gam)
        assert (_bits(c), _bits(s)) == (_bits(c0), _bits(s0)), (t, gam)


def _jump(f, tb, eps=1e-9):
    return f(tb + eps) - f(tb - eps)


def test_scenario1_direction_is_continuous():
    w = build_wind(load("paper-s1"))
    for tb in (30.0, 50.0, 60.0, 90.0):
        # slopes are at most 1 deg/s: a continuous schedule moves < 2 eps deg across tb
        assert abs(_jump(lambda t: _gam(w, t), tb)) < 3e-9 * D2R
    assert _gam(w, 60.0) == pytest.approx(20 * D2R) and _gam(w, 90.0) == pytest.approx(-10 * D2R)


def test_scenario2_direction_jumps_at_60s_as_printed_and_continuous_reading_does_not():
    w = build_wind(load("paper-s2"))
    wc = build_wind(load("paper-s2-continuous"))
    assert _gam(w, 60.0 - 1e-9) == pytest.approx(40 * D2R, abs=1e-9)
    assert _gam(w, 60.0) == pytest.approx(30 * D2R, abs=1e-12)
    assert _jump(lambda t: _gam(w, t), 60.0) == pytest.approx(-10 * D2R, abs=1e-8)
    for tb in (30.0, 50.0, 60.0):
        assert abs(_jump(lambda t: _gam(wc, t), tb)) < 5e-9 * D2R
        if tb < 60:
            assert abs(_jump(lambda t: _gam(w, t), tb)) < 5e-9 * D2R


def test_scenario2_speed_steps():
    w = build_wind(load("paper-s2"))
    for tb, before, after in ((30.0, 3.0, 10.0), (50.0, 10.0, 5.0), (60.0, 5.0, 6.0)):
        assert _spd(w, tb - 1e-9) == before and _spd(w, tb) == after


# --------------------------------------------------------------------------------------
# Dryden statistics


# Test filter: V = 10 m/s and L = (2, 1, 0.5) m, so tau = L / V = 0.2, 0.1, 0.05 s, sampled
# at 0.02 s (h V / L up to 0.4: a coarse step, where an inexact scheme would show).  The
# record is n = 1e6 samples = 2e4 s = 1e5 tau_u.
V_T, L_T, H_T, N_T = 10.0, (2.0, 1.0, 0.5), 0.02, 1_000_000


@pytest.fixture(scope="module", params=[(H_T, 1), (H_T / 10, 10)], ids=["dt", "dt/10"])
def record(request):
    """The test filter stepped at dt, or at dt/10 and decimated: both sample at 0.02 s."""
    h, every = request.param
    return _dryden_record(_P, np.random.default_rng(12345), V_T, *L_T, h, N_T, every)


def test_dryden_variance(record):
    # rel. s.e. of a sample variance, sqrt((2 / T) int rho^2): sqrt(2 tau / T) for u
    # (0.45 %), sqrt(2.5 tau / T) for v, w (<= 0.36 %); 5 % is > 10 s.e.
    var = record.var(axis=0)
    assert var == pytest.approx([1.0, 1.0, 1.0], rel=0.05)


def test_dryden_autocorrelation(record):
    # u: exp(-V tau / L_u).  Bartlett's s.e. of r_k for this AR(1) (phi = e^-0.1):
    # <= 0.003, and 10 % of the smallest value tested (e^-2 = 0.135) is 0.0135 (4.5 s.e.)
    tau_u = L_T[0] / V_T
    for lag in (5, 10, 20):
        expected = math.exp(-lag * H_T / tau_u)
        assert autocorr(record[:, 0], lag) == pytest.approx(expected, rel=0.10), lag
    # v, w: (1 - tau / (4 tau_c)) exp(-tau / (2 tau_c)), tau_c = L / V, the inverse
    # transform of Eq. (43) (MIL-HDBK-1797 form: the double pole is at V / (2 L)).  s.e.
    # <= 0.004 at these lags, where rho >= 0.18: 10 % is > 4.5 s.e.
    for j in (1, 2):
        tc = L_T[j] / V_T
        for x in (1.0, 2.0):
            lag = int(round(x * tc / H_T))
            tau = lag * H_T
            expected = (1 - tau / (4 * tc)) * math.exp(-tau / (2 * tc))
            assert autocorr(record[:, j], lag) == pytest.approx(expected, rel=0.10), (j, lag)


def test_dryden_psd(record):
    fs, nper = 1.0 / H_T, 500  # df = 0.1 Hz; 3999 half-overlapping Hann segments
    # per-bin rel. s.e. of the Welch average: sqrt(1.06 / 3999) = 1.6 %, so 10 % is 6 s.e.
    for j, psd in ((0, psd_u), (1, psd_vw), (2, psd_vw)):
        f, P = welch(record[:, j], fs, nper)
        L = L_T[j]
        ref = aliased(lambda x, L=L, p=psd: p(x, 1.0, L, V_T), f, fs)
        fc = V_T / (2 * math.pi * L) if j == 0 else V_T / (4 * math.pi * L)  # corner
        band = (f >= max(0.5 * fc, 0.4)) & (f <= 0.8 * fs / 2)  # > 1.3 decades
        assert f[band][-1] / f[band][0] > 10
        np.testing.assert_allclose(P[band], ref[band], rtol=0.10, err_msg=f"component {j}")
        # and on average over the band (~190 bins, s.e. of the mean < 0.2 %): no bias
        assert abs(np.mean(P[band] / ref[band]) - 1.0) < 0.015
        # the plain analytic spectrum over a decade below fs / 20, where aliasing adds
        # < 3.3 (f / fs)^2 < 1 %
        low = (f >= 0.25) & (f <= 2.5)
        np.testing.assert_allclose(P[low], psd(f[low], 1.0, L, V_T), rtol=0.10)
        # total variance: the one-sided PSD integrates to sigma^2
        assert P.sum() * (f[1] - f[0]) == pytest.approx(1.0, rel=0.05)


def test_dryden_w_with_paper_scale_length_at_5m():
    # L_w = 0.35 * 5 = 1.75 m and V = W(5) = 15.1 m/s (Scenario 1): tau_w = 0.116 s.
    Lw = 0.35 * 5.0
    h, n, nper = 0.01, 2_000_000, 1024  # df = 0.098 Hz; 3905 segments, s.e. 1.6 % per bin
    x = _dryden_record(_P, np.random.default_rng(777), W5, 491.8, 303.1, Lw, h, n, 1)[:, 2]
    assert x.var() == pytest.approx(1.0, rel=0.05)  # s.e. sqrt(2.5 tau / T) = 0.12 %
    f, P = welch(x, 1.0 / h, nper)
    fc = W5 / (4 * math.pi * Lw)  # 0.69 Hz
    band = (f >= 0.5 * fc) & (f <= 10.0 * fc)
    np.testing.assert_allclose(P[band], psd_vw(f[band], 1.0, Lw, W5), rtol=0.10)


def test_dryden_initial_state_is_stationary_across_seeds():
    # row 0 of each seed's noise draws the initial state: its output variance over 20000
    # seeds is sigma^2 (rel. s.e. sqrt(2 / 20000) = 1 %; 5 % is 5 s.e.)
    cfg = load("paper-s1", ["simulation.duration=0.002"])
    out = np.array(
        [
            dryden_output(
                _P,
                dryden_init(_P, turbulence_noise(cfg, np.random.SeedSequence(s))[0]),
                2.0,
                3.0,
                0.5,
            )
            for s in range(20000)
        ]
    )
    assert out.var(axis=0) == pytest.approx([4.0, 9.0, 0.25], rel=0.05)
    assert np.abs(out.mean(axis=0) / [2.0, 3.0, 0.5]).max() < 0.03  # s.e. 0.7 %


def test_dryden_parameter_change_keeps_unit_variance():
    # a climb (L grows) then a drop with a faster airspeed; 40000 independent filters:
    # rel. s.e. of each ensemble variance sqrt(2 / 40000) = 0.7 %, so 3.5 % is 5 s.e.
    p1 = np.array([5.0, 2.0, 1.0, 0.5])  # V, Lu, Lv, Lw
    p2 = np.array([20.0, 0.2, 0.1, 0.05])  # h V / L up to 4: nearly independent steps
    out = _ensemble_switch(_P, np.random.default_rng(99), 40000, 0.01, 30, p1, 30, p2)
    for k in (0, 1, 29, 30, 31, 32, 45, 60):
        assert out[k].var(axis=0) == pytest.approx([1.0, 1.0, 1.0], rel=0.035), k
    # the change is real: one step of p2 decorrelates w much more than one step of p1
    r1 = np.corrcoef(out[29, :, 2], out[30, :, 2])[0, 1]
    r2 = np.corrcoef(out[30, :, 2], out[31, :, 2])[0, 1]
    assert r1 > 0.9 and r2 < 0.2


def test_wind_speed_step_keeps_normalised_turbulence_stationary():
    # Scenario 2 with a fixed small L/V: across the 30 s speed step (3 -> 10 m/s) the
    # turbulence divided by its intensity has unit variance on either side
    cfg = load("paper-s2", ["simulation.duration=60.0", "simulation.dt=0.01"])
    d = wind_record(cfg, 5.0)
    z = d[:, 6:9] / d[:, 9:12]
    before, after = z[500:3000], z[3000:6000]
    # 2 L_w / V < 1.2 s: each ~25 s window holds > 20 correlation times of w; only w is
    # decorrelated enough for a sample test (rel. s.e. of its variance < 0.2 there)
    assert 0.5 < before[:, 2].var() < 1.6 and 0.5 < after[:, 2].var() < 1.6
    assert d[2999, 9] == pytest.approx(d[3001, 9] * 3.0 / 10.0, rel=1e-12)


# --------------------------------------------------------------------------------------
# determinism and consistency with a flight


def _hover_cfg(seed=7, extra=()):
    sets = [
        "wind.enabled=true",
        "wind.speed=12.0",
        "wind.direction_deg=20.0",
        "simulation.duration=2.0",
        f"simulation.seed={seed}",
        *extra,
    ]
    return load("hover", sets)


def test_same_seed_same_wind_bit_for_bit_and_different_seeds_differ():
    a = wind_record(_hover_cfg(7), 5.0)
    b = wind_record(_hover_cfg(7), 5.0)
    c = wind_record(_hover_cfg(8), 5.0)
    assert np.array_equal(a, b)
    sig = a[0, 9:12]
    assert np.all(np.abs(a[:, 6:9] - c[:, 6:9]).max(axis=0) > 0.1 * sig)


def test_flight_turbulence_independent_of_log_every_and_equal_to_sampler():
    r1 = simulate(_hover_cfg(7))
    r10 = simulate(_hover_cfg(7, ["simulation.log_every=10"]))
    names = ["turb_u", "turb_v", "turb_w", "wind_bx", "wind_by", "wind_bz"]
    for name in names:
        assert np.array_equal(r1[name][::10], r10[name]), name
    # the hover vehicle stays at 5 m at rest with body axes = E axes: its turbulence is the
    # fixed-point sampler's, from the same seed, up to its rounding-level drift
    d = wind_record(_hover_cfg(7), 5.0)
    assert abs(r1["z"] - 5.0).max() < 1e-9
    for j, name in enumerate(names[:3]):
        np.testing.assert_allclose(r1[name], d[:, 6 + j], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r1["wind_speed"], d[:, 1], rtol=1e-12)


# --------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    "sets, field",
    [
        (["wind.speed=-1.0"], "wind.speed"),
        (["wind.speed=[{until=inf, start=5.0, rate=-1.0}]"], "wind.speed[0]"),
        (["wind.speed=[{until=10.0, value=3.0}, {until=5.0, value=4.0}]"], "wind.speed[1].until"),
        (["turbulence.intensity_law=karman"], "turbulence.intensity_law"),
        (["wind.direction_deg=[{until=50.0, value=0.0}]"], "wind.direction_deg"),
        (["wind.speed=[{until=inf, valu=3.0}]"], "wind.speed[0]"),
        (["wind.alpha=-0.1"], "wind.alpha"),
        (["wind.min_height=0.0"], "wind.min_height"),
    ],
)
def test_bad_wind_config_names_the_field(sets, field):
    with pytest.raises(ConfigError) as exc:
        load("paper-s1", sets)
    assert field in str(exc.value)
    if "valu=" in sets[0]:
        assert "'valu'" in str(exc.value)
    if "karman" in sets[0]:
        assert "notes" in str(exc.value) and "log" in str(exc.value)


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--height", "-1"], "--height"),
        (["--duration", "-5"], "--duration"),
        (["--duration", "10", "--dt", "0.5"], "--dt"),
        (["--duration", "10.0005", "--dt", "0.001"], "--duration"),
        (["--duration", "200", "--set", "wind.speed=[{until=150.0, value=3.0}]"], "wind.speed"),
    ],
)
def test_wind_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, option):
    out = tmp_path / "w"
    assert main(["wind", "paper-s1", "--out", str(out), "--no-figure", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadwind: error: ") and option in err
    assert not out.exists()


def test_wind_cli_refuses_a_users_folder_before_it_samples(tmp_path, capsys, monkeypatch):
    import quadwind.runs.wind as wind_run

    def sampled(*a, **k):
        raise AssertionError("sampled before --out was checked")

    monkeypatch.setattr(wind_run, "wind_record", sampled)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert main(["wind", "paper-s1", "--out", str(mine), "--no-figure"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "internal error" not in err
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


# --------------------------------------------------------------------------------------
# the CLI


def test_wind_cli_writes_table_meta_and_figure(tmp_path):
    out = tmp_path / "wind"
    argv = ["wind", "paper-s1", "--height", "5", "--duration", "60", "--out", str(out)]
    assert main(argv) == 0
    tab = pq.read_table(out / "wind.parquet")
    assert tuple(tab.column_names) == tuple(c[0] for c in wind_columns(load("paper-s1")))
    for name in ("u", "v", "w", "turb_u", "sigma_w", "wind_speed"):
        assert tab.schema.field(name).metadata[b"unit"] == b"m/s"
    assert tab.schema.field("t").metadata[b"unit"] == b"s"
    assert tab.schema.field("wind_dir").metadata[b"unit"] == b"rad"
    d = {n: tab[n].to_numpy() for n in tab.column_names}
    assert len(d["t"]) == 60001 and d["t"][-1] == pytest.approx(60.0)
    # mean + turbulence, against the formulas of Eqs. 39-47 (q = identity)
    np.testing.assert_allclose(d["wind_speed"], W5, rtol=1e-12)
    gam = np.array([gamma_s1(t) for t in d["t"][::100]])
    np.testing.assert_allclose(d["wind_dir"][::100], gam, atol=1e-12)
    np.testing.assert_allclose(d["u"] - d["turb_u"], W5 * np.cos(d["wind_dir"]), atol=1e-9)
    np.testing.assert_allclose(d["v"] - d["turb_v"], W5 * np.sin(d["wind_dir"]), atol=1e-9)
    np.testing.assert_array_equal(d["w"], d["turb_w"])
    f = 0.2**0.01
    np.testing.assert_allclose(d["sigma_u"], (3.51 * f - 3.23) * W5, rtol=1e-12)
    np.testing.assert_allclose(d["sigma_w"], (1.17 * f - 1.06) * W5, rtol=1e-12)
    assert d["turb_u"].std() > 0.1 and d["turb_w"].std() > 0.5
    png = (out / "wind.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert (out / "wind.svg").stat().st_size > 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scenario"] == "paper-s1" and meta["height"] == 5.0 and meta["rows"] == 60001
    # an existing directory needs --force; --no-figure skips the plot; same seed, same data
    assert main(argv + ["--no-figure"]) == 2
    assert main(argv + ["--no-figure", "--force"]) == 0
    assert not (out / "wind.png").exists()
    assert np.array_equal(pq.read_table(out / "wind.parquet")["turb_v"].to_numpy(), d["turb_v"])
    assert main(argv + ["--no-figure", "--force", "--seed", "2"]) == 0
    assert not np.array_equal(pq.read_table(out / "wind.parquet")["turb_v"].to_numpy(), d["turb_v"])


def test_open_loop_flight_feels_the_scenario_wind(tmp_path):
    out = tmp_path / "run"
    # open loop: the path does not enter the flight; hover's kernel is the one other tests use
    argv = ["run", "paper-s1", "--set", "controller.kind=none", "--set", "trajectory.kind=hover"]
    argv += ["--set", "simulation.duration=2"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    tab = pq.read_table(out / "timeseries.parquet")
    c = {n: tab[n].to_numpy() for n in tab.column_names}
    z = np.maximum(c["z"], 0.1)  # wind.min_height
    np.testing.assert_allclose(c["wind_speed"], 12.0 * z**0.143, rtol=1e-12)
    assert np.all(c["wind_dir"] == 0.0)  # t < 30 s
    # Eq. (38): W = R^T (v_wind - v) + w_turb, from the logged state
    q = np.stack([c["qw"], c["qx"], c["qy"], c["qz"]], axis=1)
    rel = np.empty((len(q), 3))
    for k in range(len(q)):
        w, x, y, zq = q[k]
        R = np.array(
            [
                [1 - 2 * (y * y + zq * zq), 2 * (x * y - w * zq), 2 * (x * zq + w * y)],
                [2 * (x * y + w * zq), 1 - 2 * (x * x + zq * zq), 2 * (y * zq - w * x)],
                [2 * (x * zq - w * y), 2 * (y * zq + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        vw = np.array([c["wind_speed"][k], 0.0, 0.0])
        d = vw - np.array([c["vx"][k], c["vy"][k], c["vz"][k]])
        rel[k] = R.T @ d + [c["turb_u"][k], c["turb_v"][k], c["turb_w"][k]]
    got = np.stack([c["rel_u"], c["rel_v"], c["rel_w"]], axis=1)
    np.testing.assert_allclose(got, rel, rtol=0, atol=1e-9)
    assert np.abs(got).max() > 1.0
    # Eq. (14): f_a = 1/2 rho C_D |W| W with the paper's rho and C_D
    fa = 0.5 * 1.225 * 1.35 * np.linalg.norm(rel, axis=1)[:, None] * rel
    got_fa = np.stack([c["fa_x"], c["fa_y"], c["fa_z"]], axis=1)
    np.testing.assert_allclose(got_fa, fa, rtol=1e-9, atol=1e-9)
    assert np.abs(got_fa[:, 0]).max() > 10.0  # N: a 12 m/s-class wind on the paper drag
