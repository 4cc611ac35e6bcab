"""Desired attitude, its feed-forward rates and the paper's options (Eqs. 28-34, 52).

Shared by the controllers that build a desired attitude from a commanded force (the
paper's PD and RSMC, and the baselines).

Desired attitude (Eqs. 28-31, 52: R_d = R1(i) R2(w) Eq. 29, i Eq. 30, w Eq. 31)
    ``f = u1 - f_g`` is the thrust the rotors must give in E.  ``q_d = i (x) w``: first the
    yaw ``i = [cos(psi_d/2), 0, 0, sin(psi_d/2)]``, then the minimal tilt ``w`` that turns
    body z onto ``a = R1(i)^T f``: ``w = [U + a3, -a2, a1, 0] / sqrt(2 U (U + a3))`` with
    ``U = |f|``, so that ``R_d^T f = [0, 0, U]``.

Desired body rate (option ``controller.w_d``)
    ``feedforward``: ``w_d`` and ``w_d'`` are the body rate and acceleration of the attitude
    that the path's feed-forward thrust ``m r_d'' - f_g`` and ``psi_d`` need, computed
    analytically from ``r_d'''``, ``r_d''''`` by the chain rule (:func:`feedforward_rates`).
    ``numerical``: the rate of the actual ``q_d``, from its samples at the controller calls
    (:func:`numerical_rates`): backward differences (``controller.w_d_filter = 0``), or a
    second-order filter on SO(3) with time constant ``tau = controller.w_d_filter``
    (:func:`filtered_rates`).  ``zero``: both zero.

Thrust magnitude (option ``controller.thrust``)
    ``norm``: ``U1 = |f|`` (Eq. 52); ``projected``: ``U1 = f . (R e3)``, clipped at 0.

Force limits (``controller.min_vertical_thrust``, ``controller.max_tilt_deg``; any controller)
    :func:`limit_force` acts on ``f`` before the desired attitude is built: first
    ``f_z >= k m g``, then the angle of ``f`` from E z at most ``theta_max`` by scaling the
    horizontal part (``f_z`` kept).  Both are off by default (``-inf``, 180 deg), which leaves
    every controller bit-identical to its law as written.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from ..state import IQ
from .quat import RTv, cross, qconjmul, qmul, rot

THRUST_NORM = 0  # U1 = |f| (the paper, Eq. 52)
THRUST_PROJECTED = 1  # U1 = f . (R e3), f projected on the current body z axis

WD_FEEDFORWARD = 0  # w_d, w_d' of the path's feed-forward attitude, analytic
WD_NUMERICAL = 1  # backward differences of the actual q_d
WD_ZERO = 2  # w_d = w_d' = 0 (study option)

SWITCH_TANH = 0  # the paper's boundary layer
SWITCH_SGN = 1  # the ideal signum of the Lyapunov proof

#: Memory of :func:`numerical_rates`: previous q_d (4), previous w_d (3), calls, time.
#: The filtered form (:func:`filtered_rates`) keeps the filter's q_f (4), w_f (3) in the
#: same slots.
NUMERICAL_MEMORY = (0.0,) * 9

#: Damping of the filtered numerical w_d (``controller.w_d_filter``): a Butterworth pair.
WD_FILTER_ZETA = 1.0 / math.sqrt(2.0)


class CommandOptions(NamedTuple):
    """How :func:`attitude_command_opt` turns a commanded force into ``q_d``, ``U1``, ``w_d``.

    Built from the ``[controller]`` keys by :func:`command_options`.
    """

    thrust: int  # THRUST_*
    wd_mode: int  # WD_*
    wd_tau: float  # controller.w_d_filter, s: 0 = raw backward differences
    tilt_tan: float  # tan(max tilt) for a cap below 90 deg; inf = no such cap
    tilt_cot: float  # cot(max tilt) for a cap in [90, 180) deg; -inf = no such cap
    fz_min: float  # minimum vertical thrust as a fraction of m g; -inf = off


def force_limits(max_tilt_deg: float, min_vertical_thrust: float) -> tuple:
    """``(tilt_tan, tilt_cot, fz_min)`` of :func:`limit_force` from the two ``[controller]`` keys.

    ``max_tilt_deg`` in (0, 180] (180 = off), ``min_vertical_thrust`` a fraction of ``m g``
    (``-inf`` = off).  A cap below 90 deg is carried as its tangent, one in [90, 180) deg as
    its cotangent (<= 0); the other entry is the "off" value.
    """
    th = float(max_tilt_deg)
    if th >= 180.0:
        tan_, cot_ = math.inf, -math.inf
    elif th < 90.0:
        tan_, cot_ = math.tan(math.radians(th)), -math.inf
    else:
        r = math.radians(th)
        tan_, cot_ = math.inf, math.cos(r) / math.sin(r)
    return tan_, cot_, float(min_vertical_thrust)


def command_options(thrust: int, wd_mode: int, config=None) -> CommandOptions:
    """A :class:`CommandOptions` with the filter and the limits of ``config.controller``.

    ``config = None`` gives the options off (raw ``w_d``, no limits).
    """
    if config is None:
        return CommandOptions(int(thrust), int(wd_mode), 0.0, math.inf, -math.inf, -math.inf)
    c = config.controller
    tan_, cot_, fz = force_limits(c.max_tilt_deg, c.min_vertical_thrust)
    return CommandOptions(int(thrust), int(wd_mode), float(c.w_d_filter), tan_, cot_, fz)


@njit(cache=True, inline="always")
def switch_fn(x, mode, boundary):
    """Boundary-layer function: ``tanh(x / boundary)`` (the paper) or ``sgn(x)``."""
    if mode == SWITCH_SGN:
        if x > 0.0:
            return 1.0
        if x < 0.0:
            return -1.0
        return 0.0
    return math.tanh(x / boundary)


@njit(cache=True, inline="always")
def sgn0(x):
    """``sgn`` with ``sgn(0) = +1`` (Eq. 72: the shorter of the two rotations)."""
    return -1.0 if x < 0.0 else 1.0


@njit(cache=True, inline="always")
def limit_force(f, tilt_tan, tilt_cot, fz_min):
    """The commanded thrust vector ``f`` (E, N) under the optional force limits.

    1. minimum vertical thrust: ``f_z <- max(f_z, fz_min)`` (``fz_min`` in N; ``-inf`` = off);
    2. tilt cap below 90 deg (``tilt_tan = tan(theta_max)``, ``inf`` = off): ``f_z <- max(f_z,
       0)``, and if ``|f_xy| > f_z tan(theta_max)`` the horizontal part is scaled down onto
       the cone, ``f_xy <- f_xy f_z tan(theta_max) / |f_xy|``; ``f_z`` is kept and so is the
       horizontal direction;
    3. a cap in [90, 180) deg (``tilt_cot = cot(theta_max) <= 0``, ``-inf`` = off) can only
       be met by raising ``f_z``: ``f_z <- max(f_z, |f_xy| cot(theta_max))``.

    The cap bounds the angle of ``f`` from E z by ``theta_max``; on the cap
    ``|f| = f_z / cos(theta_max)`` grows with ``f_z``, so a "descend" command always lowers
    the thrust (docs/controllers.md, the RSMC loss of control).  With every limit off
    ``f`` is returned unchanged, bit for bit.
    """
    fx = f[0]
    fy = f[1]
    fz = f[2]
    if fz < fz_min:
        fz = fz_min
    if tilt_tan < math.inf:
        if fz < 0.0:
            fz = 0.0  # the cone is empty below the horizon: no horizontal force either
        hmax = fz * tilt_tan
        h2 = fx * fx + fy * fy
        if hmax <= 0.0:
            fx = 0.0
            fy = 0.0
        elif h2 > hmax * hmax:
            sc = hmax / math.sqrt(h2)
            fx *= sc
            fy *= sc
    elif tilt_cot > -math.inf:
        fzc = math.sqrt(fx * fx + fy * fy) * tilt_cot
        if fz < fzc:
            fz = fzc
    return (fx, fy, fz)


@njit(cache=True, inline="always")
def yaw_quat(psi):
    """First desired rotation ``i`` about E z (Eq. 30)."""
    return (math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi))  # Eq. (30)


@njit(cache=True, inline="always")
def desired_attitude(f, c, s, iq):
    """``q_d = i (x) w`` and ``U = |f|`` for thrust vector ``f`` (E) and heading ``psi_d``.

    Eqs. (29)-(31), (52): ``R_d^T f = [0, 0, U]``; ``c, s`` are ``cos psi, sin psi`` and ``iq``
    the yaw quaternion ``i`` (the caller has them).  For ``f`` pointing straight down the
    tilt is a half turn about the yawed x axis; for ``f = 0`` the attitude is level.
    """
    a1 = c * f[0] + s * f[1]  # a = R1(i)^T f
    a2 = -s * f[0] + c * f[1]
    a3 = f[2]
    U = math.sqrt(a1 * a1 + a2 * a2 + a3 * a3)
    if U <= 0.0:
        w = (1.0, 0.0, 0.0, 0.0)
    elif U + a3 <= 1e-12 * U:
        w = (0.0, 1.0, 0.0, 0.0)
    else:
        iden = 1.0 / math.sqrt(2.0 * U * (U + a3))  # Eq. (31), the tilt w (our derivation)
        w = ((U + a3) * iden, -a2 * iden, a1 * iden, 0.0)
    return qmul(iq, w), U  # Eq. (29): R_d = R1(i) R2(w)


@njit(cache=True, inline="always")
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def feedforward_rates(f0, f1, f2, psi, c, s, iq):
    """Attitude ``q_ff``, body rate ``w_d`` and its derivative for a thrust history.

    ``f0, f1, f2`` are the thrust vector ``f = m r_d'' - f_g`` (E) and its first two time
    derivatives; ``psi`` holds ``psi_d`` and two derivatives, ``c, s`` its cosine and sine
    and ``iq`` the yaw quaternion.  ``q_ff = i (x) w`` as in :func:`desired_attitude`; with
    ``R_2 = R(w)`` and ``omega_2`` the spatial rate of the tilt in the yawed frame,
    ``w_d = R_2^T (psi' e3 + omega_2)`` and
    ``w_d' = -Omega_2 x w_d + R_2^T (psi'' e3 + omega_2')``, ``Omega_2 = R_2^T omega_2``.
    """
    ps1, ps2 = psi[1], psi[2]
    # a = Rz^T f and its derivatives; (Rz^T)' x = -psi' e3 x (Rz^T x)
    b1 = (c * f1[0] + s * f1[1], -s * f1[0] + c * f1[1], f1[2])
    b2 = (c * f2[0] + s * f2[1], -s * f2[0] + c * f2[1], f2[2])
    a = (c * f0[0] + s * f0[1], -s * f0[0] + c * f0[1], f0[2])
    a_1 = (b1[0] + ps1 * a[1], b1[1] - ps1 * a[0], b1[2])
    # d/dt (Rz^T f') = b2 - psi' e3 x b1
    a_2 = (
        b2[0] + ps1 * b1[1] + ps2 * a[1] + ps1 * a_1[1],
        b2[1] - ps1 * b1[0] - ps2 * a[0] - ps1 * a_1[0],
        b2[2],
    )
    isa = 1.0 / math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    n = (a[0] * isa, a[1] * isa, a[2] * isa)
    s1 = n[0] * a_1[0] + n[1] * a_1[1] + n[2] * a_1[2]
    n1 = (
        (a_1[0] - s1 * n[0]) * isa,
        (a_1[1] - s1 * n[1]) * isa,
        (a_1[2] - s1 * n[2]) * isa,
    )
    s2 = n1[0] * a_1[0] + n1[1] * a_1[1] + n1[2] * a_1[2] + n[0] * a_2[0] + n[1] * a_2[1]
    s2 += n[2] * a_2[2]
    n2 = (
        (a_2[0] - s2 * n[0] - 2.0 * s1 * n1[0]) * isa,
        (a_2[1] - s2 * n[1] - 2.0 * s1 * n1[1]) * isa,
        (a_2[2] - s2 * n[2] - 2.0 * s1 * n1[2]) * isa,
    )
    # tilt quaternion w = [w0, -n2 g, n1 g, 0], g = 1 / (2 w0)
    w0 = math.sqrt(0.5 * (1.0 + n[2]))
    g = 0.5 / w0  # 1 / (2 w0)
    w0_1 = 0.5 * g * n1[2]  # n3' / (4 w0)
    w0_2 = 0.5 * g * (n2[2] - 4.0 * w0_1 * w0_1)
    g1 = -2.0 * g * g * w0_1  # -w0' / (2 w0^2)
    g2 = -2.0 * g * g * w0_2 + 8.0 * g * g * g * w0_1 * w0_1
    w1 = -n[1] * g
    w1_1 = -(n1[1] * g + n[1] * g1)
    w1_2 = -(n2[1] * g + 2.0 * n1[1] * g1 + n[1] * g2)
    w2 = n[0] * g
    w2_1 = n1[0] * g + n[0] * g1
    w2_2 = n2[0] * g + 2.0 * n1[0] * g1 + n[0] * g2
    om = (
        2.0 * (w0 * w1_1 - w0_1 * w1),
        2.0 * (w0 * w2_1 - w0_1 * w2),
        2.0 * (w1 * w2_1 - w2 * w1_1),
    )
    om1 = (
        2.0 * (w0 * w1_2 - w0_2 * w1),
        2.0 * (w0 * w2_2 - w0_2 * w2),
        2.0 * (w1 * w2_2 - w2 * w1_2),
    )
    wq = (w0, w1, w2, 0.0)
    R2 = rot(wq)
    wd = RTv(R2, (om[0], om[1], om[2] + ps1))
    Om2 = RTv(R2, om)
    t2 = RTv(R2, (om1[0], om1[1], om1[2] + ps2))
    cr = cross(Om2, wd)
    wdd = (t2[0] - cr[0], t2[1] - cr[1], t2[2] - cr[2])
    q_ff = qmul(iq, wq)
    return q_ff, wd, wdd


@njit(cache=True, inline="always")
def feedforward_state(rd, psi, m, g, with_rates):
    """The path's feed-forward attitude and rates, plus ``(cos psi_d, sin psi_d, i)``.

    ``rd`` holds ``r_d`` and four derivatives, ``psi`` the heading and two derivatives (the
    path's output).  Returns ``(q_ff, w_d, w_d', c, s, iq)``; ``with_rates = False`` skips
    the feed-forward attitude and rates (returned as zeros) for callers that do not use them.
    """
    c = math.cos(psi[0])
    s = math.sin(psi[0])
    iq = yaw_quat(psi[0])
    if not with_rates:
        z3 = (0.0, 0.0, 0.0)
        return (0.0, 0.0, 0.0, 0.0), z3, z3, c, s, iq
    f0 = (m * rd[2][0], m * rd[2][1], m * (rd[2][2] + g))  # f = m r_d'' - f_g
    f1 = (m * rd[3][0], m * rd[3][1], m * rd[3][2])
    f2 = (m * rd[4][0], m * rd[4][1], m * rd[4][2])
    q_ff, wd, wdd = feedforward_rates(f0, f1, f2, psi, c, s, iq)
    return q_ff, wd, wdd, c, s, iq


@njit(cache=True, inline="always")
def raw_rates(mem, qd, t):
    """``w_d``, ``w_d'`` by backward differences of ``q_d`` between controller calls.

    ``mem`` is :data:`NUMERICAL_MEMORY`-shaped: the previous ``q_d``, ``w_d``, the number of
    calls so far and the previous call's time.  Returns ``(w_d, w_d', mem)``.
    """
    if mem[7] >= 1.0:
        h = t - mem[8]
        dq = qconjmul((mem[0], mem[1], mem[2], mem[3]), qd)
        sg = 2.0 / h if dq[0] >= 0.0 else -2.0 / h
        wd = (sg * dq[1], sg * dq[2], sg * dq[3])
        if mem[7] >= 2.0:
            wdd = ((wd[0] - mem[4]) / h, (wd[1] - mem[5]) / h, (wd[2] - mem[6]) / h)
        else:
            wdd = (0.0, 0.0, 0.0)
    else:
        wd = (0.0, 0.0, 0.0)
        wdd = (0.0, 0.0, 0.0)
    mem = (qd[0], qd[1], qd[2], qd[3], wd[0], wd[1], wd[2], mem[7] + 1.0, t)
    return wd, wdd, mem


@njit(cache=True, inline="always")
def qlog(q):
    """Rotation vector (angle times axis) of the unit quaternion ``q``, the shorter rotation."""
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    if w < 0.0:  # q and -q are the same rotation; take the one of angle <= pi
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-6:  # 2 atan2(n, w) / n to O(n^4), without 0/0
        k = (2.0 / w) * (1.0 - n * n / (3.0 * w * w))
    else:
        k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


@njit(cache=True, inline="always")
def qexp(v):
    """Unit quaternion of the rotation vector ``v`` (the inverse of :func:`qlog`)."""
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if th2 < 1e-12:  # cos, sin(th/2)/th to O(th^4)
        c = 1.0 - th2 / 8.0
        k = 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        c = math.cos(0.5 * th)
        k = math.sin(0.5 * th) / th
    return (c, k * v[0], k * v[1], k * v[2])


@njit(cache=True, inline="always")
def second_order_transition(a, zeta, h):
    """``exp(A h)`` of ``y'' = -a^2 y - 2 zeta a y'`` as ``(P11, P12, P21, P22)``.

    ``[y, y'](h) = [[P11, P12], [P21, P22]] [y, y'](0)``; under-, critically and
    over-damped forms.
    """
    sg = zeta * a
    ex = math.exp(-sg * h)
    if zeta < 1.0 - 1e-9:
        wn = a * math.sqrt(1.0 - zeta * zeta)
        c = math.cos(wn * h)
        sn = math.sin(wn * h) / wn
    elif zeta > 1.0 + 1e-9:
        wn = a * math.sqrt(zeta * zeta - 1.0)
        c = math.cosh(wn * h)
        sn = math.sinh(wn * h) / wn
    else:
        c = 1.0
        sn = h
    return ex * (c + sg * sn), ex * sn, -a * a * ex * sn, ex * (c - sg * sn)


@njit(cache=True, inline="always")
def filtered_rates(mem, qd, t, tau):
    """``w_d``, ``w_d'`` of the actual ``q_d`` through a second-order filter on SO(3).

    A state-variable ("dirty derivative") filter of natural frequency ``a = 1/tau`` and
    damping :data:`WD_FILTER_ZETA`, kept in the tangent space of its own attitude ``q_f``
    and solved exactly over each interval ``h`` with the new sample held:
    ``e = Log(q_f* (x) q_d)``; over ``h``, ``y'' = a^2 (e - y) - 2 zeta a y'`` from ``y = 0``,
    ``y' = w_f``; then ``q_f <- q_f (x) Exp(y(h))`` and, in the frame of the new ``q_f``,
    ``w_f <- R(Exp(y(h)))^T y'(h)``.  Outputs ``w_d = w_f`` and ``w_d' = R(Exp(y(h)))^T (y'(h)
    - y'(0)) / h``, the filter's mean angular acceleration over the interval (no second
    difference of ``q_d``).  Small-signal ``w_d = F(s) Omega_d`` with ``F = a^2 / (s^2 + 2
    zeta a s + a^2)``: DC gain 1, ``|w_d / theta_d| <= a / (2 zeta)`` and ``|w_d' / theta_d|
    <= a^2`` at every frequency, against ``2/h`` and ``4/h^2`` for backward differences.
    ``mem`` holds ``q_f``, ``w_f``, the call count and the previous call's time (the
    :data:`NUMERICAL_MEMORY` slots); the first call starts the filter at rest on ``q_d``.
    Returns ``(w_d, w_d', mem)``.
    """
    if mem[7] >= 1.0:
        a = 1.0 / tau
        h = t - mem[8]
        qf = (mem[0], mem[1], mem[2], mem[3])
        w0 = (mem[4], mem[5], mem[6])
        e = qlog(qconjmul(qf, qd))
        P11, P12, P21, P22 = second_order_transition(a, WD_FILTER_ZETA, h)
        # [y, y'](h) = [e, 0] + exp(A h) [-e, w_f]: the sample held over h is the input
        y = (
            e[0] - P11 * e[0] + P12 * w0[0],
            e[1] - P11 * e[1] + P12 * w0[1],
            e[2] - P11 * e[2] + P12 * w0[2],
        )
        v = (
            -P21 * e[0] + P22 * w0[0],
            -P21 * e[1] + P22 * w0[1],
            -P21 * e[2] + P22 * w0[2],
        )
        dq = qexp(y)
        qn = qmul(qf, dq)
        nn = 1.0 / math.sqrt(qn[0] * qn[0] + qn[1] * qn[1] + qn[2] * qn[2] + qn[3] * qn[3])
        qf = (qn[0] * nn, qn[1] * nn, qn[2] * nn, qn[3] * nn)
        Rq = rot(dq)  # old filter frame -> new
        wf = RTv(Rq, v)
        ih = 1.0 / h
        wdd = RTv(Rq, ((v[0] - w0[0]) * ih, (v[1] - w0[1]) * ih, (v[2] - w0[2]) * ih))
    else:
        qf = (qd[0], qd[1], qd[2], qd[3])
        wf = (0.0, 0.0, 0.0)
        wdd = (0.0, 0.0, 0.0)
    mem = (qf[0], qf[1], qf[2], qf[3], wf[0], wf[1], wf[2], mem[7] + 1.0, t)
    return wf, wdd, mem


@njit(cache=True, inline="always")
def numerical_rates(mem, qd, t, tau):
    """``w_d``, ``w_d'`` of the actual ``q_d`` from its samples at the controller calls.

    ``tau = 0``: backward differences (:func:`raw_rates`); ``tau > 0``: the filter of
    :func:`filtered_rates` with time constant ``tau`` (``controller.w_d_filter``).  ``mem``
    is :data:`NUMERICAL_MEMORY`-shaped.  Returns ``(w_d, w_d', mem)``.
    """
    if tau > 0.0:
        return filtered_rates(mem, qd, t, tau)
    return raw_rates(mem, qd, t)


@njit(cache=True, inline="always")
def attitude_command_opt(u1, x, t, m, g, rd, psi, opt, mem):
    """From the commanded force ``u1`` (E, gravity included) to ``q_d``, ``U1``, ``w_d``, ``w_d'``.

    The paper's construction shared by its PD and RSMC: ``f = u1 - f_g`` (Eq. 52), limited
    by :func:`limit_force`, ``q_d`` from ``f`` and ``psi_d`` (Eqs. 29-31), ``U1`` by
    ``opt.thrust`` and the desired rates by ``opt.wd_mode`` (``opt`` a
    :class:`CommandOptions`).  ``mem`` is the :func:`numerical_rates` memory.  Returns
    ``(q_d, U1, w_d, w_d', mem, f)`` with ``f`` the limited thrust vector (E, N).
    """
    wd_mode = opt.wd_mode
    # the chain rule for w_d runs only when the feed-forward w_d is what the law uses
    _qff, wd, wdd, cpsi, spsi, iq = feedforward_state(rd, psi, m, g, wd_mode == WD_FEEDFORWARD)
    # u1 is the total non-aerodynamic force f_g + R f_p (Eq. 26); the laws give it directly
    f = (u1[0], u1[1], u1[2] + m * g)  # f = u1 - f_g (Eq. 52)
    f = limit_force(f, opt.tilt_tan, opt.tilt_cot, opt.fz_min * (m * g))
    qd, Unorm = desired_attitude(f, cpsi, spsi, iq)
    if opt.thrust == THRUST_PROJECTED:
        R = rot((x[IQ], x[IQ + 1], x[IQ + 2], x[IQ + 3]))
        U1 = f[0] * R[2] + f[1] * R[5] + f[2] * R[8]  # f . (R e3)
        if U1 < 0.0:
            U1 = 0.0
    else:
        U1 = Unorm
    if wd_mode == WD_NUMERICAL:
        wd, wdd, mem = numerical_rates(mem, qd, t, opt.wd_tau)
    elif wd_mode == WD_ZERO:
        wd = (0.0, 0.0, 0.0)
        wdd = (0.0, 0.0, 0.0)
    return qd, U1, wd, wdd, mem, f


@njit(cache=True, inline="always")
def attitude_command(u1, x, t, m, g, rd, psi, thrust_mode, wd_mode, mem):
    """:func:`attitude_command_opt` with the filter and the force limits off.

    The form a plug-in written before the options existed calls; returns
    ``(q_d, U1, w_d, w_d', mem)``.
    """
    opt = CommandOptions(thrust_mode, wd_mode, 0.0, math.inf, -math.inf, -math.inf)
    qd, U1, wd, wdd, mem, _f = attitude_command_opt(u1, x, t, m, g, rd, psi, opt, mem)
    return qd, U1, wd, wdd, mem


@njit(cache=True, inline="always")
def attitude_error(qd, q, wd):
    """Attitude error of ``q`` against ``q_d`` (Eqs. 32-34).

    Returns ``(p0, p, R_e, R_e^T w_d)`` with ``q_e = q_d* (x) q = [p0, p]`` (Eq. 33) and
    ``R_e = R_d^T R = R(q_e)`` (Eq. 32); the rate error is ``w_e = w - R_e^T w_d`` (Eq. 34).
    """
    qe = qconjmul(qd, q)  # Eq. (33)
    Re = rot(qe)  # Eq. (32)
    return qe[0], (qe[1], qe[2], qe[3]), Re, RTv(Re, wd)


# --------------------------------------------------------------------------------------
# numerics of the baseline controllers (se3, pd-ff, indi)

RATES_COMMAND = 0  # w_d, w_d' of the attitude of the commanded thrust, path derivatives
RATES_PATH = 1  # w_d, w_d' of the path's feed-forward attitude
RATES_CLOSED_LOOP = 2  # the true rates of the commanded attitude, model acceleration (se3)


@njit(cache=True, inline="always")
def thrust_rates(F, rd, psi, m, g, c, s, iq, mode):
    """Body rate ``w_d`` and its derivative of the yaw-tilt attitude (Eqs. 29-31) of a thrust.

    ``mode`` :data:`RATES_COMMAND`: the attitude of the commanded thrust ``F`` (E, N), with
    the path's ``F' = m r_d'''``, ``F'' = m r_d''''`` (exact whenever the feedback part of
    ``F`` is constant, e.g. under a constant disturbance); :data:`RATES_PATH`: the path's
    feed-forward thrust ``m (r_d'' + g e3)``.  Both equal the true rate on the path.
    ``c, s, iq`` are ``cos psi_d``, ``sin psi_d`` and the yaw quaternion.  Zero rates for a
    thrust pointing straight down, where the yaw-tilt attitude is singular.
    """
    if mode == RATES_COMMAND:
        f0 = (F[0], F[1], F[2])
    else:
        f0 = (m * rd[2][0], m * rd[2][1], m * (rd[2][2] + g))
    n2 = f0[0] * f0[0] + f0[1] * f0[1] + f0[2] * f0[2]
    if n2 <= 0.0 or f0[2] <= -(1.0 - 1e-9) * math.sqrt(n2):
        z3 = (0.0, 0.0, 0.0)
        return z3, z3
    f1 = (m * rd[3][0], m * rd[3][1], m * rd[3][2])
    f2 = (m * rd[4][0], m * rd[4][1], m * rd[4][2])
    _q, wd, wdd = feedforward_rates(f0, f1, f2, psi, c, s, iq)
    return wd, wdd


@njit(cache=True, inline="always")
def tracking_acceleration(qd, q, w, wd, wdd, kp, kd):
    """Angular acceleration that gives the attitude error linear dynamics (pd-ff, indi).

    ``alpha = -kp sgn(p0) p - kd w_e + R_e^T w_d' - w_e x (R_e^T w_d)`` with ``q_e = q_d* (x)
    q = [p0, p]`` (Eq. 33), ``w_e = w - R_e^T w_d`` (Eq. 34); if ``w' = alpha`` and ``w_d``
    is the true rate of ``q_d``, then ``w_e' = -kp sgn(p0) p - kd w_e`` exactly.  ``kp``,
    ``kd`` are per-axis 3-tuples (1/s^2, 1/s).  Returns ``(alpha, p0, p, w_e)``.
    """
    p0, pv, Re, Rwd = attitude_error(qd, q, wd)
    we = (w[0] - Rwd[0], w[1] - Rwd[1], w[2] - Rwd[2])  # Eq. (34)
    sp0 = sgn0(p0)
    Rwdd = RTv(Re, wdd)
    tr = cross(we, Rwd)
    alpha = (
        -kp[0] * sp0 * pv[0] - kd[0] * we[0] + Rwdd[0] - tr[0],
        -kp[1] * sp0 * pv[1] - kd[1] * we[1] + Rwdd[1] - tr[1],
        -kp[2] * sp0 * pv[2] - kd[2] * we[2] + Rwdd[2] - tr[2],
    )
    return alpha, p0, pv, we


@njit(cache=True, inline="always")
def tilt_angle(f):
    """Angle of the vector ``f`` (E) from E z, rad."""
    return math.atan2(math.sqrt(f[0] * f[0] + f[1] * f[1]), f[2])


@njit(cache=True, inline="always")
def quat_from_frame(b1, b2, b3):
    """Unit quaternion of the rotation whose columns are ``b1, b2, b3`` (Shepperd's method).

    The branch on the largest diagonal term keeps the square root away from zero.
    """
    r00, r01, r02 = b1[0], b2[0], b3[0]
    r10, r11, r12 = b1[1], b2[1], b3[1]
    r20, r21, r22 = b1[2], b2[2], b3[2]
    tr = r00 + r11 + r22
    if tr > 0.0:
        S = 2.0 * math.sqrt(tr + 1.0)
        iS = 1.0 / S
        return (0.25 * S, (r21 - r12) * iS, (r02 - r20) * iS, (r10 - r01) * iS)
    if r00 > r11 and r00 > r22:
        S = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        iS = 1.0 / S
        return ((r21 - r12) * iS, 0.25 * S, (r01 + r10) * iS, (r02 + r20) * iS)
    if r11 > r22:
        S = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        iS = 1.0 / S
        return ((r02 - r20) * iS, (r01 + r10) * iS, 0.25 * S, (r12 + r21) * iS)
    S = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    iS = 1.0 / S
    return ((r10 - r01) * iS, (r02 + r20) * iS, (r12 + r21) * iS, 0.25 * S)
