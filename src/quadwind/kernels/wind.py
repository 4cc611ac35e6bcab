"""Wind field: power-law shear, schedules, Dryden turbulence (Eqs. 38-50, 56-61).

Mean wind (Eqs. 39-41)
    ``v_wind = R_gamma [W(z), 0, 0]`` in E, ``W(z) = W_z0(t) (z / z0)^alpha`` with the speed
    ``W_z0(t)`` and direction ``gamma(t)`` (about E z) given as piecewise-linear schedules.
    Heights below ``min_height`` are clamped (``W``, the intensities and ``L_w`` are
    degenerate at ``z = 0``).

Turbulence (Eqs. 42-50)
    Dryden components along the body axes (Eq. 38).  The shaping filters are discretised
    exactly on a normalised state: ``u`` is AR(1) with ``a = exp(-V dt / L_u)``; ``v`` and
    ``w`` are the double-pole filters ``(1 + 2 sqrt(3) tau s) / (1 + 2 tau s)^2`` with
    ``tau = L / V``, in coordinates whose stationary covariance ``P = [[1, 1], [1, 2]]`` is
    independent of ``V`` and ``L``; the step noise covariance is ``Q = P - Phi P Phi^T``
    (exact for any ``dt``), and the output ``(sigma / 2) ((1 - sqrt 3) z1 + sqrt 3 z2)`` has
    variance ``sigma^2`` and the PSD of Eq. (43).  Because ``P`` does not depend on the
    parameters, a height or airspeed change keeps the process stationary.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..codes import AIRSPEED_FIXED, AIRSPEED_MEAN_WIND, LAW_LOG
from .quat import _a3

SQRT3 = math.sqrt(3.0)


@njit(cache=True, inline="always")
def schedule_eval(t, ends, v0, rate):
    """Value of a piecewise-linear schedule at time ``t``.

    Piece ``k`` covers ``[ends[k-1], ends[k])`` (``ends[-1]`` := 0) with value
    ``v0[k] + rate[k] (t - start_k)``.  Times past the last end use the last piece (the
    Python layer checks that the schedule covers the run).
    """
    n = len(ends)
    start = 0.0
    for k in range(n):
        if t < ends[k] or k == n - 1:
            return v0[k] + rate[k] * (t - start)
        start = ends[k]
    return v0[n - 1]


@njit(cache=True, inline="always")
def shear_speed(W_z0, z, z0, alpha, min_height):
    """Eq. (41): ``W(z) = W_z0 (z / z0)^alpha`` with ``z`` clamped to ``min_height``."""
    zc = z if z > min_height else min_height
    return W_z0 * (zc / z0) ** alpha  # Eq. (41)


@njit(cache=True, inline="always")
def _wind_at_time(wind, t):
    """Time part of the mean wind: ``(W_z0(t), cos gamma(t), sin gamma(t))``."""
    if not wind.enabled:
        return 0.0, 1.0, 0.0
    W0 = schedule_eval(t, wind.sp_end, wind.sp_v0, wind.sp_rate)
    gam = schedule_eval(t, wind.dir_end, wind.dir_v0, wind.dir_rate)
    return W0, math.cos(gam), math.sin(gam)


@njit(cache=True, inline="always")
def _wind_at_height(wind, tw, z):
    """Mean wind in E from its time part ``tw`` and the height ``z`` (Eqs. 39-41)."""
    W = shear_speed(tw[0], z, wind.z0, wind.alpha, wind.min_height)
    return (W * tw[1], W * tw[2], 0.0)  # Eqs. (39)-(40): R_gamma [W, 0, 0]


@njit(cache=True, inline="always")
def _mean_wind(wind, t, z):
    """Tuple form of :func:`mean_wind_E`."""
    return _wind_at_height(wind, _wind_at_time(wind, t), z)


@njit(cache=True)
def mean_wind_E(wind, t, z):
    """Mean wind vector in E at time ``t`` and height ``z`` (Eqs. 39-41)."""
    return _a3(_mean_wind(wind, t, z))


@njit(cache=True)
def intensities(W, z, law, min_height):
    """Turbulence intensities ``sigma_u, sigma_v, sigma_w`` (m/s) at height ``z``.

    ``LAW_NOTES`` (default, NOTES.md reading of Eqs. 45-47):
    ``sigma/W = c1 (1/z)^0.01 - c2`` with (3.51, 3.23), (2.13, 1.95), (1.17, 1.06).
    ``LAW_LOG``: ``sigma_u/W = 1/ln(z/0.01)``, ``sigma_v = 0.8 sigma_u``,
    ``sigma_w = 0.5 sigma_u``.  ``W`` is the local mean speed ``W(z)``; negative values
    (only above ~4 km for the notes law) are clipped to 0.
    """
    zc = z if z > min_height else min_height
    if law == LAW_LOG:
        zl = zc if zc > 0.02 else 0.02
        su = W / math.log(zl / 0.01)
        return su, 0.8 * su, 0.5 * su
    f = (1.0 / zc) ** 0.01
    su = W * (3.51 * f - 3.23)  # Eq. (45)
    sv = W * (2.13 * f - 1.95)  # Eq. (46)
    sw = W * (1.17 * f - 1.06)  # Eq. (47)
    return max(su, 0.0), max(sv, 0.0), max(sw, 0.0)


@njit(cache=True)
def scale_lengths(z, z0, min_height):
    """Eqs. (48)-(50): ``L_u = 280 (z/z0)^0.35``, ``L_v = 140 (z/z0)^0.48``, ``L_w = 0.35 z``."""
    zc = z if z > min_height else min_height
    Lu = 280.0 * (zc / z0) ** 0.35  # Eq. (48)
    Lv = 140.0 * (zc / z0) ** 0.48  # Eq. (49)
    Lw = 0.35 * zc  # Eq. (50)
    return Lu, Lv, Lw


@njit(cache=True, inline="always")
def _gamma_tail(x, ex, k0):
    """``1 - exp(-x) sum_{k<k0} x^k/k!`` without cancellation (regularised P(k0, x)).

    ``ex`` is ``exp(-x)``, passed in because the caller has it.
    """
    if x > 1.0:
        s = 0.0
        term = 1.0
        for k in range(k0):
            if k > 0:
                term *= x / k
            s += term
        return 1.0 - ex * s
    # series: exp(-x) sum_{k>=k0} x^k / k!
    term = 1.0
    for k in range(1, k0 + 1):
        term *= x / k
    s = term
    k = k0
    while term > 1e-18 * s:
        k += 1
        term *= x / k
        s += term
    return ex * s


@njit(cache=True)
def dryden_init(n5):
    """Draw the normalised filter state from its stationary law (no start-up transient).

    ``u ~ N(0, 1)``; ``(z1, z2) ~ N(0, [[1, 1], [1, 2]])`` for v and for w.
    State order: ``[u, v1, v2, w1, w2]``.
    """
    s = np.empty(5)
    s[0] = n5[0]
    s[1] = n5[1]
    s[2] = n5[1] + n5[2]  # Cholesky of [[1,1],[1,2]] is [[1,0],[1,1]]
    s[3] = n5[3]
    s[4] = n5[3] + n5[4]
    return s


@njit(cache=True, inline="always")
def _second_order_step(z1, z2, beta_h, na, nb):
    """Exact step of the normalised double-pole filter over ``beta h``."""
    x = 2.0 * beta_h
    e = math.exp(-beta_h)
    ex = e * e  # exp(-x)
    # Phi = e [[1, beta h], [0, 1]]
    z1n = e * (z1 + beta_h * z2)
    z2n = e * z2
    # Q = P - Phi P Phi^T, P = [[1, 1], [1, 2]]:
    # Q11 = 1 - e^-x (1 + x + x^2/2), Q12 = 1 - e^-x (1 + x), Q22 = 2 (1 - e^-x)
    q11 = _gamma_tail(x, ex, 3)
    q12 = _gamma_tail(x, ex, 2)
    q22 = -2.0 * math.expm1(-x)
    l11 = math.sqrt(q11)
    l21 = q12 / l11 if l11 > 0.0 else 0.0
    d = q22 - l21 * l21
    l22 = math.sqrt(d) if d > 0.0 else 0.0
    z1n += l11 * na
    z2n += l21 * na + l22 * nb
    return z1n, z2n


@njit(cache=True, inline="always")
def _dryden_core(s, V, Lu, Lv, Lw, h, n0, n1, n2, n3, n4):
    a = math.exp(-V * h / Lu)  # Eq. (42), AR(1)
    s[0] = a * s[0] + math.sqrt(-math.expm1(-2.0 * V * h / Lu)) * n0
    s[1], s[2] = _second_order_step(s[1], s[2], V * h / (2.0 * Lv), n1, n2)  # Eq. (43)
    s[3], s[4] = _second_order_step(s[3], s[4], V * h / (2.0 * Lw), n3, n4)  # Eq. (44)


@njit(cache=True)
def dryden_step(s, V, Lu, Lv, Lw, h, n5):
    """Advance the normalised Dryden state ``s`` by ``h`` seconds, exactly, in place.

    Temporal frequency is ``V Omega`` (frozen turbulence), so the filter time constants are
    ``L / V``: ``u`` (Eq. 42) has pole ``V / L_u``; ``v`` and ``w`` (Eqs. 43-44) a double
    pole at ``V / (2 L)``.  ``n5`` are five independent standard normals.
    """
    _dryden_core(s, V, Lu, Lv, Lw, h, n5[0], n5[1], n5[2], n5[3], n5[4])


@njit(cache=True)
def dryden_step_row(s, V, Lu, Lv, Lw, h, noise, k):
    """:func:`dryden_step` driven by row ``k`` of a noise table (no slice is made)."""
    n = noise
    _dryden_core(s, V, Lu, Lv, Lw, h, n[k, 0], n[k, 1], n[k, 2], n[k, 3], n[k, 4])


@njit(cache=True, inline="always")
def _dryden_output(s, su, sv, sw):
    """Tuple form of :func:`dryden_output`."""
    c1 = 0.5 * (1.0 - SQRT3)
    c2 = 0.5 * SQRT3
    return (su * s[0], sv * (c1 * s[1] + c2 * s[2]), sw * (c1 * s[3] + c2 * s[4]))


@njit(cache=True)
def dryden_output(s, su, sv, sw):
    """Turbulence velocity ``[u, v, w]`` (m/s) from the normalised state and intensities."""
    return _a3(_dryden_output(s, su, sv, sw))


@njit(cache=True)
def turbulence_airspeed(wind, vmean_E, v_E, W_local):
    """Airspeed ``V`` of the frozen-turbulence hypothesis, floored at ``wind.v_floor``."""
    if wind.v_mode == AIRSPEED_FIXED:
        V = wind.v_fixed
    elif wind.v_mode == AIRSPEED_MEAN_WIND:
        V = W_local
    else:
        dx = vmean_E[0] - v_E[0]
        dy = vmean_E[1] - v_E[1]
        dz = vmean_E[2] - v_E[2]
        V = math.sqrt(dx * dx + dy * dy + dz * dz)
    if V < wind.v_floor:
        V = wind.v_floor
    return V
