"""``se3``: geometric tracking control on SE(3) (Lee, Leok and McClamroch, CDC 2010).

Written in quadwind's conventions: E z **up** (gravity ``-m g e3``; Lee et al. put e3 down,
which flips the signs of gravity and thrust below), ``R = R(q)`` body-to-earth with ``q``
scalar-first Hamilton, ``W`` the body rate in B, ``hat(x) y = x cross y``, ``vee`` its
inverse, ``e3 = [0, 0, 1]``.

Position::

    e_x = r - r_d,   e_v = v - r_d'
    F_d = limit(-kx e_x - kv e_v + m g e3 + m r_d'')      desired force, E
    f   = max(F_d . R e3, 0)                             thrust on the body z axis

Desired attitude (Lee's construction) from ``F_d`` and the heading ``c1 = [cos psi_d,
sin psi_d, 0]``: ``b3d = F_d / |F_d|``, ``b2d = (b3d x c1) / |b3d x c1|``, ``b1d = b2d x
b3d``, ``R_d = [b1d b2d b3d]``; ``W_d = vee(R_d^T R_d')``, ``W_d' = vee(skew(R_d^T R_d''))``
from the derivatives of the frame (:func:`lee_frame_rates`: unit-vector jets of ``F`` and
``b3d x c1``).  The force history the rates are taken of (``[se3] w_d``):

- ``command`` (default): ``R_d`` of ``F_d`` with the path's ``F' = m r_d'''``,
  ``F'' = m r_d''''`` (exact when the feedback part of ``F_d`` is constant);
- ``closed-loop`` (the theorem's ``W_d``, the true rate of the commanded ``R_d``):
  ``F_d' = -kx e_v - kv e_a + m r_d'''``, ``F_d'' = -kx e_a - kv e_j + m r_d''''`` with the
  model's acceleration ``a = (f/m) R e3 - g e3`` and jerk ``j = (f'/m) R e3 + (f/m) R (W x
  e3)``, ``f' = F_d' . R e3 + F_d . R (W x e3)``, ``e_a = a - r_d''``, ``e_j = j - r_d'''``
  (no disturbance assumed, no algebraic loop).  Measured worse in wind (the model
  acceleration lacks the drag) and at the paper's start (rotor spikes where ``R_d`` passes
  near the frame's singularity): docs/controllers.md;
- ``path``: the frame of the path's feed-forward force ``m (r_d'' + g e3)``.

Attitude::

    e_R = 1/2 vee(R_d^T R - R^T R_d)  (= 2 p0 p with q_d* (x) q = [p0, p])
    e_W = W - R^T R_d W_d
    M   = -kR e_R - kW e_W + W x J W - J (W x (R^T R_d W_d) - R^T R_d W_d')

Gain rule (per axis): ``kx = m wp^2``, ``kv = 2 zp wp m``, ``kR = J wa^2``, ``kW = 2 za wa
J`` (:func:`rule`); the J-scaled attitude gains give ``e_W' = -wa^2 e_R - 2 za wa e_W``,
Lee's error system with unit inertia.  Defaults (paper vehicle m = 135 kg, J = diag(7.35,
18.15, 25.5) kg m^2): ``wp = 1``, ``zp = 1``, ``wa = 6``, ``za = 1`` rad/s, i.e. kx = 135
N/m, kv = 270 N s/m, kR = (264.6, 653.4, 918) N m/rad, kW = (88.2, 217.8, 306) N m s/rad.

What is exact: on the path's feed-forward state with aero off every feedback term is zero
and the law reproduces the path (< 1e-6 m over 60 s, tests/test_baselines.py); a constant
force disturbance ``D`` at hover leaves the steady error ``m D / kx``.  Lee et al. prove
almost-global exponential attractiveness of the attitude loop for attitude errors below
180 deg, and exponential stability of the full loop for errors below 90 deg, in continuous
time without disturbance, saturation or model error; tests/test_baselines.py covers starts
inside the 90-deg region.  The frame is singular for ``F_d = 0`` and ``b3d || c1`` (a
90-deg tilt towards the heading): there ``c1`` is replaced by ``[-sin psi_d, cos psi_d,
0]`` (a measure-zero set).  Lee's law has no tilt limit; the ``[controller]`` safeguards
apply (off by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from ...kernels.attitude import (
    RATES_CLOSED_LOOP,
    RATES_COMMAND,
    RATES_PATH,
    attitude_error,
    force_limits,
    limit_force,
    quat_from_frame,
    tilt_angle,
)
from ...kernels.quat import cross, rot
from ...kernels.tracking import opening
from ...schema import each, nonnegfinite, param
from .. import Controller, axis_gains, register

RATES = {"closed-loop": RATES_CLOSED_LOOP, "command": RATES_COMMAND, "path": RATES_PATH}
PAPER_M = 135.0
PAPER_J = (7.35, 18.15, 25.5)


def rule(m=PAPER_M, J=PAPER_J, wp=1.0, zp=1.0, wa=6.0, za=1.0) -> dict:
    """The gains of the stated rule for mass ``m``, inertia ``J``, bandwidths and dampings."""
    return {
        "kx": [m * wp * wp] * 3,
        "kv": [2.0 * zp * wp * m] * 3,
        "kR": [j * wa * wa for j in J],
        "kW": [2.0 * za * wa * j for j in J],
    }


_R = rule()


def _g(key, doc):
    return param(_R[key], "gain", check=each(nonnegfinite), doc=doc)


@dataclass(frozen=True)
class SE3Gains:
    """The ``[se3]`` section (defaults: the rule for the paper vehicle, wp = 1, wa = 6)."""

    kx: tuple = _g("kx", "position gain k_x = m wp^2, N/m")
    kv: tuple = _g("kv", "velocity gain k_v = 2 zp wp m, N s/m")
    kR: tuple = _g("kR", "attitude gain k_R = J wa^2, N m/rad")
    kW: tuple = _g("kW", "rate gain k_W = 2 za wa J, N m s/rad")
    w_d: str = param(
        "command",
        "str",
        choices=tuple(RATES),
        doc="W_d, W_d' of the commanded R_d (closed-loop, command) or of the path's",
    )


class SE3Params(NamedTuple):
    kx: tuple
    kv: tuple
    kR: tuple
    kW: tuple
    tilt_tan: float  # kernels.attitude.limit_force ([controller] safeguards)
    tilt_cot: float
    fz_min: float  # fraction of m g
    rates: int  # kernels.attitude.RATES_*


class SE3State(NamedTuple):
    """Everything the law computes at one call (for tests and diagnostics)."""

    U1: float
    u2: tuple
    qd: tuple
    wd: tuple
    wdd: tuple
    f: tuple  # desired force F_d after the limits, E, N
    eR: tuple
    eW: tuple


def build(ctx, section) -> SE3Params:
    c = ctx.config.controller
    tan_, cot_, fz = force_limits(c.max_tilt_deg, c.min_vertical_thrust)
    g = axis_gains(section, ("kx", "kv", "kR", "kW"))
    return SE3Params(**g, tilt_tan=tan_, tilt_cot=cot_, fz_min=fz, rates=RATES[section.w_d])


@njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def unit_jet(u, u1, u2):
    """``n = u / |u|`` and its first two time derivatives from ``u, u', u''``.

    ``s = |u|``: ``s' = n . u'``, ``n' = (u' - s' n) / s``, ``s'' = n' . u' + n . u''``,
    ``n'' = (u'' - s'' n - 2 s' n') / s``.  ``u = 0`` gives ``e3`` at rest.
    """
    s2 = _dot(u, u)
    if s2 <= 0.0:
        z3 = (0.0, 0.0, 0.0)
        return (0.0, 0.0, 1.0), z3, z3
    i = 1.0 / math.sqrt(s2)
    n = (u[0] * i, u[1] * i, u[2] * i)
    d1 = _dot(n, u1)
    n1 = ((u1[0] - d1 * n[0]) * i, (u1[1] - d1 * n[1]) * i, (u1[2] - d1 * n[2]) * i)
    d2 = _dot(n1, u1) + _dot(n, u2)
    n2 = (
        (u2[0] - d2 * n[0] - 2.0 * d1 * n1[0]) * i,
        (u2[1] - d2 * n[1] - 2.0 * d1 * n1[1]) * i,
        (u2[2] - d2 * n[2] - 2.0 * d1 * n1[2]) * i,
    )
    return n, n1, n2


@njit(cache=True, inline="always")
def lee_frame(F, c, s):
    """Lee's desired frame ``(b1d, b2d, b3d)`` of the force ``F`` and heading ``(c, s)``."""
    n2 = _dot(F, F)
    if n2 > 0.0:
        i = 1.0 / math.sqrt(n2)
        b3 = (F[0] * i, F[1] * i, F[2] * i)
    else:
        b3 = (0.0, 0.0, 1.0)
    C = cross(b3, (c, s, 0.0))
    cc = _dot(C, C)
    if cc < 1e-12:  # b3d along the heading: b2d from the perpendicular heading instead
        b2 = (-s, c, 0.0)
    else:
        i = 1.0 / math.sqrt(cc)
        b2 = (C[0] * i, C[1] * i, C[2] * i)
    return cross(b2, b3), b2, b3


@njit(cache=True, inline="always")
def lee_frame_rates(F, F1, F2, psi, c, s):
    """Lee's frame of the force history ``F, F', F''`` and heading ``psi`` (and 2 derivatives).

    Returns ``(b1d, b2d, b3d, W_d, W_d')`` with ``W_d = vee(R_d^T R_d') = [b3 . b2', b1 .
    b3', b2 . b1']`` and ``W_d' = vee(skew(R_d^T R_d''))`` (``hat(W_d)' = R_d'^T R_d' + R_d^T
    R_d''`` and the first term is symmetric).
    """
    b3, b31, b32 = unit_jet(F, F1, F2)
    p1 = psi[1]
    p2 = psi[2]
    c1 = (c, s, 0.0)
    c1d = (-p1 * s, p1 * c, 0.0)
    c1dd = (-p2 * s - p1 * p1 * c, p2 * c - p1 * p1 * s, 0.0)
    C = cross(b3, c1)
    if _dot(C, C) < 1e-12:  # b3d along the heading: the perpendicular heading instead
        C = (-s, c, 0.0)
        C1 = (-p1 * c, -p1 * s, 0.0)
        C2 = (-p2 * c + p1 * p1 * s, -p2 * s - p1 * p1 * c, 0.0)
    else:
        x1 = cross(b31, c1)
        x2 = cross(b3, c1d)
        C1 = (x1[0] + x2[0], x1[1] + x2[1], x1[2] + x2[2])
        y1 = cross(b32, c1)
        y2 = cross(b31, c1d)
        y3 = cross(b3, c1dd)
        C2 = (
            y1[0] + 2.0 * y2[0] + y3[0],
            y1[1] + 2.0 * y2[1] + y3[1],
            y1[2] + 2.0 * y2[2] + y3[2],
        )
    b2, b21, b22 = unit_jet(C, C1, C2)
    b1 = cross(b2, b3)
    u1 = cross(b21, b3)
    u2 = cross(b2, b31)
    b11 = (u1[0] + u2[0], u1[1] + u2[1], u1[2] + u2[2])
    v1 = cross(b22, b3)
    v2 = cross(b21, b31)
    v3 = cross(b2, b32)
    b12 = (v1[0] + 2.0 * v2[0] + v3[0], v1[1] + 2.0 * v2[1] + v3[1], v1[2] + 2.0 * v2[2] + v3[2])
    W = (_dot(b3, b21), _dot(b1, b31), _dot(b2, b11))
    Wd = (
        0.5 * (_dot(b3, b22) - _dot(b2, b32)),
        0.5 * (_dot(b1, b32) - _dot(b3, b12)),
        0.5 * (_dot(b2, b12) - _dot(b1, b22)),
    )
    return b1, b2, b3, W, Wd


# compiled and cached on its own, not inlined into the law at numba's level: the copy of its
# code cost 2 s of every compile of the law, and LLVM inlines the one call all the same
# (bench/compare.py: the same steps per second)
@njit(cache=True)
def law_state(p, veh, t, x, rd, psi, mem):
    """The SE(3) law at state ``x`` and time ``t``: an :class:`SE3State`."""
    m = veh.m
    g = veh.g
    J = veh.J
    ex, ev, q, W = opening(x, rd)  # Eqs. (24)-(25)
    kx = p.kx
    kv = p.kv
    Fd = (
        -kx[0] * ex[0] - kv[0] * ev[0] + m * rd[2][0],
        -kx[1] * ex[1] - kv[1] * ev[1] + m * rd[2][1],
        -kx[2] * ex[2] - kv[2] * ev[2] + m * (rd[2][2] + g),
    )
    Fd = limit_force(Fd, p.tilt_tan, p.tilt_cot, p.fz_min * m * g)
    R = rot(q)
    b3 = (R[2], R[5], R[8])
    f = _dot(Fd, b3)
    if f < 0.0:
        f = 0.0
    c = math.cos(psi[0])
    s = math.sin(psi[0])
    F1 = (m * rd[3][0], m * rd[3][1], m * rd[3][2])
    F2 = (m * rd[4][0], m * rd[4][1], m * rd[4][2])
    if p.rates == RATES_CLOSED_LOOP:
        im = 1.0 / m
        rw = (R[0] * W[1] - R[1] * W[0], R[3] * W[1] - R[4] * W[0], R[6] * W[1] - R[7] * W[0])
        ea = (  # model acceleration (f/m) R e3 - g e3, minus r_d''
            f * im * b3[0] - rd[2][0],
            f * im * b3[1] - rd[2][1],
            f * im * b3[2] - g - rd[2][2],
        )
        F1 = (
            F1[0] - kx[0] * ev[0] - kv[0] * ea[0],
            F1[1] - kx[1] * ev[1] - kv[1] * ea[1],
            F1[2] - kx[2] * ev[2] - kv[2] * ea[2],
        )
        f1 = _dot(F1, b3) + _dot(Fd, rw)  # d/dt (R e3) = R (W x e3)
        ej = (
            (f1 * b3[0] + f * rw[0]) * im - rd[3][0],
            (f1 * b3[1] + f * rw[1]) * im - rd[3][1],
            (f1 * b3[2] + f * rw[2]) * im - rd[3][2],
        )
        F2 = (
            F2[0] - kx[0] * ea[0] - kv[0] * ej[0],
            F2[1] - kx[1] * ea[1] - kv[1] * ej[1],
            F2[2] - kx[2] * ea[2] - kv[2] * ej[2],
        )
        b1d, b2d, b3d, Wd, Wdd = lee_frame_rates(Fd, F1, F2, psi, c, s)
    elif p.rates == RATES_COMMAND:
        b1d, b2d, b3d, Wd, Wdd = lee_frame_rates(Fd, F1, F2, psi, c, s)
    else:
        Fff = (m * rd[2][0], m * rd[2][1], m * (rd[2][2] + g))
        _b1, _b2, _b3, Wd, Wdd = lee_frame_rates(Fff, F1, F2, psi, c, s)
        b1d, b2d, b3d = lee_frame(Fd, c, s)
    qd = quat_from_frame(b1d, b2d, b3d)
    p0, pv, Re, Rwd = attitude_error(qd, q, Wd)  # R_e = R_d^T R, R_e^T W_d = R^T R_d W_d
    eR = (2.0 * p0 * pv[0], 2.0 * p0 * pv[1], 2.0 * p0 * pv[2])  # 1/2 vee(R_e - R_e^T)
    eW = (W[0] - Rwd[0], W[1] - Rwd[1], W[2] - Rwd[2])
    Rwdd = (
        Re[0] * Wdd[0] + Re[3] * Wdd[1] + Re[6] * Wdd[2],
        Re[1] * Wdd[0] + Re[4] * Wdd[1] + Re[7] * Wdd[2],
        Re[2] * Wdd[0] + Re[5] * Wdd[1] + Re[8] * Wdd[2],
    )
    tr = cross(W, Rwd)
    gyro = cross(W, (J[0] * W[0], J[1] * W[1], J[2] * W[2]))
    kR = p.kR
    kW = p.kW
    M = (
        -kR[0] * eR[0] - kW[0] * eW[0] + gyro[0] - J[0] * (tr[0] - Rwdd[0]),
        -kR[1] * eR[1] - kW[1] * eW[1] + gyro[1] - J[1] * (tr[1] - Rwdd[1]),
        -kR[2] * eR[2] - kW[2] * eW[2] + gyro[2] - J[2] * (tr[2] - Rwdd[2]),
    )
    return SE3State(f, M, qd, Wd, Wdd, Fd, eR, eW)


@njit(cache=True)
def law(p, veh, t, x, rd, psi, mem):
    """The :class:`quadwind.models.Controller` law of se3."""
    s = law_state(p, veh, t, x, rd, psi, mem)
    eR = s.eR
    eW = s.eW
    return s.U1, s.u2, s.qd, mem, (eR[0], eR[1], eR[2], eW[0], eW[1], eW[2], tilt_angle(s.f))


MODEL = register(
    Controller(
        name="se3",
        law=law,
        build=build,
        section=SE3Gains,
        # bounds for a gain search: a key is a field of [se3], one value for all three axes
        tune={
            "kx": (5.0, 1500.0, "log"),
            "kv": (25.0, 2000.0, "log"),
            "kR": (30.0, 25000.0, "log"),
            "kW": (10.0, 3000.0, "log"),
        },
        columns=(
            ("eR_x", "1", "attitude error e_R = 1/2 vee(R_d^T R - R^T R_d), x"),
            ("eR_y", "1", "e_R y"),
            ("eR_z", "1", "e_R z"),
            ("eW_x", "rad/s", "rate error e_W = W - R^T R_d W_d, x"),
            ("eW_y", "rad/s", "e_W y"),
            ("eW_z", "rad/s", "e_W z"),
            ("tilt_cmd", "rad", "tilt of the desired force F_d from E z, after the limits"),
        ),
        doc="geometric tracking on SE(3) (Lee, Leok, McClamroch 2010), analytic W_d, W_d'",
    )
)
