"""Per-run metrics: convergence, tracking, attitude, rotor effort, disturbance vs bounds.

All metrics are computed from the logged columns of one run (a :class:`~quadwind.sim.Result`
or the raw log array), so they can be recomputed from any ``timeseries.parquet``.

Definitions
-----------
``t_enter``
    First time the position error is below ``tol`` (default 1 m); NaN if never.
``t_converge``
    First time after which the position error stays below ``tol`` for the rest of the
    run; NaN if it never does (strict: one late excursion moves it).
``*_after_conv`` / ``*_after20``
    Statistics over ``t >= t_converge`` / ``t >= 20 s`` (NaN if that window is empty).
``effort``
    ``integral of sum_i Omega_i^3 dt`` (rad^3/s^2): proportional to rotor power for a
    quadratic drag torque (``P_i = kR Omega_i^3``).  ``power_ratio`` is its mean over the
    run divided by the hover value ``4 Omega_h^3``.
``rms_rate_after20``
    RMS body-rate magnitude after 20 s; on the paper's circle the ideal value is
    ``omega0 = 0.1745 rad/s``, so excess over it measures oscillation.
``max_D_i`` / ``max_T_i``
    Peak disturbance acceleration (E, Eq. 27) and angular acceleration (B, Eq. 37) per axis,
    next to the RSMC bounds ``delta_p`` and ``delta_a`` (Table 3); ``frac_D_over`` is the
    fraction of samples in which any ``|D_i| > delta_p_i``.
"""

from __future__ import annotations

import math

import numpy as np

from .sim import COLUMN_NAMES

_IDX = {n: i for i, n in enumerate(COLUMN_NAMES)}

#: Bumped whenever a definition below changes, so cached metrics are recomputed.
METRICS_VERSION = 2

METRIC_COLUMNS = (
    "status",
    "diverged_at",
    "t_enter",
    "t_converge",
    "rms_pos_after_conv",
    "max_pos_after_conv",
    "rms_pos_after20",
    "max_pos_after20",
    "final_pos_err",
    "rms_att_after20",
    "max_att_after20",
    "rms_rate_after20",
    "peak_rotor",
    "peak_rotor_after_conv",
    "peak_rotor_after20",
    "mean_rotor",
    "effort",
    "power_ratio",
    "max_D_x",
    "max_D_y",
    "max_D_z",
    "max_T_x",
    "max_T_y",
    "max_T_z",
    "delta_p",
    "delta_a",
    "frac_D_over",
    "frac_T_over",
)

NUMERIC_METRICS = tuple(m for m in METRIC_COLUMNS if m != "status")


def _col(data, name):
    return data[:, _IDX[name]]


def _stat(x, fn):
    return float(fn(x)) if x.size else math.nan


def _rms(x):
    return math.sqrt(float(np.mean(x * x))) if x.size else math.nan


def time_to_converge(t, err, tol=1.0):
    """First time after which ``err`` stays below ``tol``; NaN if it never settles."""
    bad = np.nonzero(err >= tol)[0]
    if bad.size == 0:
        return float(t[0])
    last = bad[-1]
    if last + 1 >= t.size:
        return math.nan
    return float(t[last + 1])


def compute(data, status_state, diverged_at, duration, hover_speed, delta_p, delta_a, tol=1.0):
    """Metrics of one run from its log array ``data`` (rows x COLUMNS).

    A diverged run gets its metrics over the data it has, and ``status`` says so.
    """
    t = _col(data, "t")
    pe = _col(data, "pos_err")
    ae = _col(data, "att_err")
    rot = data[:, _IDX["rotor_1"] : _IDX["rotor_1"] + 4]
    rates = data[:, _IDX["p"] : _IDX["p"] + 3]
    D = data[:, _IDX["D_x"] : _IDX["D_x"] + 3]
    T = data[:, _IDX["T_x"] : _IDX["T_x"] + 3]
    ok = status_state == "ok"
    tc = time_to_converge(t, pe, tol) if ok else math.nan
    inside = np.nonzero(pe < tol)[0]
    t_enter = float(t[inside[0]]) if inside.size else math.nan
    conv = t >= tc if math.isfinite(tc) else np.zeros(t.size, bool)
    a20 = t >= 20.0
    rmax = rot.max(axis=1) if rot.size else rot
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    p3 = np.sum(rot**3, axis=1)
    effort = float(np.sum(p3[:-1]) * dt) if t.size > 1 else 0.0
    span = float(t[-1] - t[0]) if t.size > 1 else math.nan
    dp = np.asarray(delta_p, float)
    da = np.asarray(delta_a, float)
    absD = np.abs(D)
    absT = np.abs(T)
    w = np.sqrt(np.sum(rates * rates, axis=1))
    m = {
        "status": status_state,
        "diverged_at": float(diverged_at) if not ok else math.nan,
        "t_enter": t_enter,
        "t_converge": tc,
        "rms_pos_after_conv": _rms(pe[conv]),
        "max_pos_after_conv": _stat(pe[conv], np.max),
        "rms_pos_after20": _rms(pe[a20]),
        "max_pos_after20": _stat(pe[a20], np.max),
        "final_pos_err": float(pe[-1]) if pe.size else math.nan,
        "rms_att_after20": _rms(ae[a20]),
        "max_att_after20": _stat(ae[a20], np.max),
        "rms_rate_after20": _rms(w[a20]),
        "peak_rotor": _stat(rmax, np.max),
        "peak_rotor_after_conv": _stat(rmax[conv], np.max),
        "peak_rotor_after20": _stat(rmax[a20], np.max),
        "mean_rotor": float(np.mean(rot)) if rot.size else math.nan,
        "effort": effort,
        "power_ratio": (effort / span) / (4.0 * hover_speed**3) if span and span > 0 else math.nan,
        "max_D_x": _stat(absD[:, 0], np.max),
        "max_D_y": _stat(absD[:, 1], np.max),
        "max_D_z": _stat(absD[:, 2], np.max),
        "max_T_x": _stat(absT[:, 0], np.max),
        "max_T_y": _stat(absT[:, 1], np.max),
        "max_T_z": _stat(absT[:, 2], np.max),
        "delta_p": float(dp.max()),
        "delta_a": float(da.max()),
        "frac_D_over": float(np.mean(np.any(absD > dp, axis=1))) if t.size else math.nan,
        "frac_T_over": float(np.mean(np.any(absT > da, axis=1))) if t.size else math.nan,
    }
    return m


def of_result(res, tol=1.0):
    """Metrics of a :class:`~quadwind.sim.Result`."""
    cfg = res.config
    return compute(
        res.data,
        res.status.state,
        res.status.time,
        cfg.simulation.duration,
        cfg.vehicle.hover_speed,
        cfg.rsmc.delta_p,
        cfg.rsmc.delta_a,
        tol,
    )
