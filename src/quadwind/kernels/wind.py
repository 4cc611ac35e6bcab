"""Mean-wind numerics shared by the mean-wind models (Eqs. 39-41), and discrete gusts.

``v_wind = R_gamma [W(z), 0, 0]`` in E with ``W(z) = W_z0(t) (z / z0)^alpha``; the speed and
direction are piecewise-linear schedules.  Heights below ``min_height`` are clamped
(``W``, the intensities and ``L_w`` are degenerate at ``z = 0``).  Discrete 1-cosine gusts
(``[[gusts]]``) add to whatever mean-wind model flies (:func:`gust_velocity`).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def schedule_eval(t, ends, v0, rate):
    """Value of a piecewise-linear schedule at time ``t``.

    Piece ``k`` covers ``[ends[k-1], ends[k])`` (``ends[-1]`` := 0) with value
    ``v0[k] + rate[k] (t - start_k)``.  Times past the last end use the last piece (the
    Python layer checks that the schedule covers the run).
    """
    k, start = schedule_piece(t, ends)
    return v0[k] + rate[k] * (t - start)


@njit(cache=True, inline="always")
def schedule_piece(t, ends):
    """``(k, start_k)``: the piece of a schedule (see :func:`schedule_eval`) that holds ``t``."""
    n = len(ends)
    start = 0.0
    for k in range(n):
        if t < ends[k] or k == n - 1:
            return k, start
        start = ends[k]
    return n - 1, start


@njit(cache=True)
def cos_sin(a):
    """``(cos a, sin a)``, compiled as the kernels compile them (one ``sincos`` call)."""
    return math.cos(a), math.sin(a)


@njit(cache=True, inline="always")
def shear_speed(W_z0, z, z0, alpha, min_height):
    """Eq. (41): ``W(z) = W_z0 (z / z0)^alpha`` with ``z`` clamped to ``min_height``."""
    zc = z if z > min_height else min_height
    return W_z0 * (zc / z0) ** alpha  # Eq. (41)


@njit(cache=True, inline="always")
def gust_velocity(gusts, t):
    """The discrete gusts' wind at time ``t`` (E, m/s), summed: the 1-cosine shape.

    ``gusts`` has one row ``(t0, T, v_m, dx, dy, dz, full)`` per gust: start time, rise time
    (the gust length over the airspeed, ``d_m / V``), amplitude, unit direction in E, and
    whether it is the full 1-cosine.  With ``tau = t - t0`` the speed is
    ``v_m / 2 (1 - cos(pi tau / T))``: over ``0 <= tau <= T`` then held at ``v_m`` (the
    MIL-F-8785C / MathWorks discrete gust), or over ``0 <= tau <= 2 T`` and back to 0 (the
    full 1-cosine).
    """
    gx = gy = gz = 0.0
    for j in range(gusts.shape[0]):
        tau = t - gusts[j, 0]
        if tau <= 0.0:
            continue
        T = gusts[j, 1]
        if gusts[j, 6] != 0.0:  # full: up and back down over 2 T
            v = 0.5 * gusts[j, 2] * (1.0 - math.cos(math.pi * tau / T)) if tau < 2.0 * T else 0.0
        else:  # rise, then hold
            v = 0.5 * gusts[j, 2] * (1.0 - math.cos(math.pi * tau / T)) if tau < T else gusts[j, 2]
        gx += v * gusts[j, 3]
        gy += v * gusts[j, 4]
        gz += v * gusts[j, 5]
    return gx, gy, gz
