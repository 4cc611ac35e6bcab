"""The paper's mean wind: power-law shear with scheduled speed and direction (Eqs. 39-41).

``v_wind = R_gamma [W(z), 0, 0]`` in E, ``W(z) = W_z0(t) (z / z0)^alpha``; ``W_z0(t)`` and the
direction ``gamma(t)`` (about E z) are piecewise-linear schedules (``wind.speed``,
``wind.direction_deg``).  Reads the ``[wind]`` keys.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...kernels.wind import cos_sin, schedule_eval, schedule_piece, shear_speed
from .. import MeanWind, register

MAX_PIECES = 16  # schedules up to this long are padded tuples; longer ones arrays


class PowerLaw(NamedTuple):
    enabled: bool
    z0: float  # reference height of the power law, m
    alpha: float  # shear exponent
    min_height: float  # heights below this are clamped, m
    sp_end: tuple  # speed schedule: end time of each piece, s
    sp_v0: tuple  # speed at the start of each piece, m/s
    sp_rate: tuple  # slope of each piece, m/s^2
    dir_end: tuple  # direction schedule: end times, s
    dir_v0: tuple  # direction at piece start, rad
    dir_rate: tuple  # slope, rad/s
    dir_cs: tuple  # (cos, sin) of each constant piece's direction; NaNs for a ramp


def schedule_tuples(name, pieces, factor=1.0):
    """A schedule's ``(ends, starts, rates)``; the last piece extends to t = inf.

    Up to :data:`MAX_PIECES` pieces they are tuples padded to that length (a tuple's length
    is part of its numba type, so every short schedule shares one compiled kernel, and tuples
    of floats live in registers); a longer schedule is three arrays (any length; its own
    compiled kernel).  The config layer has checked that the schedule covers the run, so
    extending its last piece changes no value inside the run and the padding is never reached.
    """
    n = len(pieces)
    ends = [float(p.until) for p in pieces]
    ends[-1] = math.inf
    v0 = [p.start * factor for p in pieces]
    rate = [p.rate * factor for p in pieces]
    if n > MAX_PIECES:
        return tuple(np.ascontiguousarray(a, dtype=float) for a in (ends, v0, rate))
    pad = MAX_PIECES - n
    return (
        tuple(ends + [math.inf] * pad),
        tuple(float(v) for v in v0 + [v0[-1]] * pad),
        tuple(float(v) for v in rate + [0.0] * pad),
    )


def build(ctx, section) -> PowerLaw:
    w = ctx.config.wind
    se, sv, sr = schedule_tuples("wind.speed", w.speed, w.speed_factor)
    de, dv, dr = schedule_tuples("wind.direction_deg", w.direction_deg, math.pi / 180.0)
    return PowerLaw(
        bool(w.enabled), w.z0, w.alpha, w.min_height, se, sv, sr, de, dv, dr, _cs(dv, dr)
    )


def _cs(v0, rate):
    """``dir_cs``: ``(cos, sin)`` of each constant piece, computed once instead of each call.

    A constant piece's angle in :func:`at_time` is ``v0 + rate (t - start)`` with
    ``rate = +-0`` and ``t - start >= 0``, which is ``v0 + rate`` to the bit (the sign of the
    zero included), and :func:`~quadwind.kernels.wind.cos_sin` computes its cosine and sine
    with the compiled code's own ``sincos``: the flight's numbers do not change.
    """
    nan = (math.nan, math.nan)
    cs = [cos_sin(v + r) if r == 0.0 else nan for v, r in zip(v0, rate, strict=True)]
    if isinstance(v0, np.ndarray):  # a long schedule: arrays (schedule_tuples)
        return np.array(cs, dtype=float).reshape(len(cs), 2)
    return tuple(cs)


@njit(cache=True)
def at_time(p, t):
    """Time part of the mean wind: ``(W_z0(t), cos gamma(t), sin gamma(t))``."""
    if not p.enabled:
        return 0.0, 1.0, 0.0
    W0 = schedule_eval(t, p.sp_end, p.sp_v0, p.sp_rate)
    k, start = schedule_piece(t, p.dir_end)
    if p.dir_rate[k] == 0.0:  # a constant direction: three sincos calls a step fewer
        cs = p.dir_cs[k]
        return W0, cs[0], cs[1]
    gam = p.dir_v0[k] + p.dir_rate[k] * (t - start)
    return W0, math.cos(gam), math.sin(gam)


@njit(cache=True)
def at_height(p, tw, z):
    """Mean wind in E from its time part ``tw`` and the height ``z`` (Eqs. 39-41)."""
    W = shear_speed(tw[0], z, p.z0, p.alpha, p.min_height)
    return (W * tw[1], W * tw[2], 0.0)  # Eqs. (39)-(40): R_gamma [W, 0, 0]


@njit(cache=True)
def diagnostics(p, t, vw):
    """``(W(z), gamma)``: the mean speed at the vehicle and the direction."""
    if not p.enabled:
        return 0.0, 0.0
    speed = math.sqrt(vw[0] * vw[0] + vw[1] * vw[1])  # W(z): the mean wind is horizontal
    return speed, schedule_eval(t, p.dir_end, p.dir_v0, p.dir_rate)


MODEL = register(
    MeanWind(
        name="power-law",
        at_time=at_time,
        at_height=at_height,
        diagnostics=diagnostics,
        build=build,
        columns=(
            ("wind_speed", "m/s", "mean wind speed W(z) at the vehicle (Eq. 41)"),
            ("wind_dir", "rad", "mean wind direction gamma (Eqs. 39-40)"),
        ),
        doc="power-law shear, scheduled speed and direction (Eqs. 39-41)",
    )
)
