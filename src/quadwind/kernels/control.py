"""Desired attitude, quaternion error, PD and RSMC (Eqs. 24-37, 51-53, 62-78).

Desired attitude (Eqs. 28-31, 52: R_d = R1(i) R2(w) Eq. 29, i Eq. 30, w Eq. 31)
    ``f = u1 - f_g`` is the thrust the rotors must give in E.  ``q_d = i (x) w``: first the
    yaw ``i = [cos(psi_d/2), 0, 0, sin(psi_d/2)]``, then the minimal tilt ``w`` that turns
    body z onto ``a = R1(i)^T f``: ``w = [U + a3, -a2, a1, 0] / sqrt(2 U (U + a3))`` with
    ``U = |f|``, so that ``R_d^T f = [0, 0, U]``.

Desired body rate (option ``controller.w_d``)
    ``feedforward``: ``w_d`` and ``w_d'`` are the body rate and acceleration of the attitude
    that the path's feed-forward thrust ``m r_d'' - f_g`` and ``psi_d`` need, computed
    analytically from ``r_d'''``, ``r_d''''`` by the chain rule (:func:`feedforward_rates`).
    ``numerical``: backward differences of the actual ``q_d`` between controller calls.

Errors (Eqs. 24-27, 32-34)
    ``r_e = r - r_d``, ``v_e = v - r_d'``, ``R_e = R_d^T R`` (32),
    ``q_e = q_d* (x) q = [p0, p]`` (33), ``w_e = w - R_e^T w_d``, ``p' = 1/2 (p0 I + [p]x) w_e``.

PD (Eqs. 62-63)
    ``u1 = m (-Kp_p r_e - Kd_p v_e)``, ``u2 = J (-Kp_a sgn(p0) p - Kd_a w_e)``.

RSMC (Eqs. 64-78 as corrected in NOTES.md and docs/interpretations.md)
    ``xi = v_e + Lp r_e``,
    ``u1 = m (r_d'' - Lp v_e - Keta_p s(xi) - Ksig_p xi - Kdel_p s(xi))`` (Eq. 70);
    ``zeta = w_e + La sgn(p0) p`` (Eq. 72),
    ``u2 = J [-Keta_a s(zeta) - Ksig_a zeta - Kdel_a s(zeta) - La/2 sgn(p0) (p0 I + [p]x) w_e
    + R_e^T w_d' - w_e x (R_e^T w_d)] + w x J w`` (Eq. 78, exact form), which makes
    ``zeta' = -Keta_a s(zeta) - Ksig_a zeta - Kdel_a s(zeta) + T`` hold exactly *when
    ``w_d`` is the true body rate of the actual ``q_d``*.  With the feed-forward ``w_d``
    (default) the actual ``q_d`` also moves with the feedback in ``u1``, which leaves the
    residual ``eps x (R_e^T w_d) + La/2 sgn(p0) (p0 I + [p]x) eps``,
    ``eps = R_e^T (w_d - Omega_d)``; tests/test_control.py checks the identity with that
    term measured.  ``s`` is ``tanh(x / boundary)`` (the paper, boundary 1) or ``sgn``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..codes import (
    CTRL_RSMC,
    SWITCH_SGN,
    THRUST_PROJECTED,
    WD_FEEDFORWARD,
    WD_NUMERICAL,
)
from .quat import _a3, _a4, _cross, _qconjmul, _qmul, _rot, _RTv
from .trajectory import _desired
from .vehicle import _allocate

# Layout of the controller's diagnostic vector ``aux`` (logged by the loop).
A_RD = 0  # r_d (3)
A_VD = 3  # r_d' (3)
A_QD = 6  # q_d (4)
A_U1 = 10  # total thrust U1, N
A_U2 = 11  # body torque u2 (3), N m
A_XI = 14  # position sliding variable xi (3)
A_ZETA = 17  # attitude sliding variable zeta (3)
A_WD = 20  # w_d (3)
A_WDD = 23  # w_d' (3)
A_U1V = 26  # commanded E-frame force u1 (3), N (gravity included)
A_PSID = 29  # psi_d
NAUX = 30

# Layout of the controller memory ``mem`` (numerical w_d).
M_QD = 0  # previous q_d (4)
M_WD = 4  # previous w_d (3)
M_N = 7  # number of previous calls
M_T = 8  # time of previous call
NMEM = 9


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
def _yaw_quat(psi):
    return (math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi))  # Eq. (30)


@njit(cache=True)
def yaw_quat(psi):
    """First desired rotation ``i`` about E z (Eq. 30)."""
    return _a4(_yaw_quat(psi))


@njit(cache=True, inline="always")
def _desired_attitude_cs(f, c, s, iq):
    """:func:`_desired_attitude` with ``cos psi``, ``sin psi`` and the yaw quaternion given."""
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
    return _qmul(iq, w), U  # Eq. (29): R_d = R1(i) R2(w)


@njit(cache=True, inline="always")
def _desired_attitude(f, psi):
    """Tuple form of :func:`desired_attitude`."""
    return _desired_attitude_cs(f, math.cos(psi), math.sin(psi), _yaw_quat(psi))


@njit(cache=True)
def desired_attitude(f, psi):
    """``q_d = i (x) w`` and ``U = |f|`` for thrust vector ``f`` (E) and heading ``psi``.

    Eqs. (29)-(31), (52): ``R_d^T f = [0, 0, U]``.  For ``f`` pointing straight down the
    tilt is a half turn about the yawed x axis; for ``f = 0`` the attitude is level.
    """
    q, U = _desired_attitude(f, psi)
    return _a4(q), U


@njit(cache=True, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def _feedforward_rates_cs(f0, f1, f2, psi, c, s, iq):
    """:func:`_feedforward_rates` with ``cos psi``, ``sin psi`` and the yaw quaternion given."""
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
    R2 = _rot(wq)
    wd = _RTv(R2, (om[0], om[1], om[2] + ps1))
    Om2 = _RTv(R2, om)
    t2 = _RTv(R2, (om1[0], om1[1], om1[2] + ps2))
    cr = _cross(Om2, wd)
    wdd = (t2[0] - cr[0], t2[1] - cr[1], t2[2] - cr[2])
    q_ff = _qmul(iq, wq)
    return q_ff, wd, wdd


@njit(cache=True, inline="always")
def _feedforward_rates(f0, f1, f2, psi):
    """Tuple form of :func:`feedforward_rates`."""
    ps = psi[0]
    return _feedforward_rates_cs(f0, f1, f2, psi, math.cos(ps), math.sin(ps), _yaw_quat(ps))


@njit(cache=True)
def feedforward_rates(f0, f1, f2, psi):
    """Attitude ``q_ff``, body rate ``w_d`` and its derivative for a thrust history.

    ``f0, f1, f2`` are the thrust vector ``f = m r_d'' - f_g`` (E) and its first two time
    derivatives; ``psi`` holds ``psi_d`` and two derivatives.  ``q_ff = i (x) w`` as in
    :func:`desired_attitude`; with ``R_2 = R(w)`` and ``omega_2`` the spatial rate of the
    tilt in the yawed frame, ``w_d = R_2^T (psi' e3 + omega_2)`` and
    ``w_d' = -Omega_2 x w_d + R_2^T (psi'' e3 + omega_2')``, ``Omega_2 = R_2^T omega_2``.
    """
    q, wd, wdd = _feedforward_rates(f0, f1, f2, psi)
    return _a4(q), _a3(wd), _a3(wdd)


@njit(cache=True, inline="always")
def _feedforward_state_cs(traj, t, m, g, with_rates):
    """:func:`_feedforward_state` plus ``(cos psi_d, sin psi_d, i)`` for reuse.

    ``with_rates = False`` skips the feed-forward attitude and rates (returned as zeros)
    for callers that do not use them.
    """
    rd, psi = _desired(traj, t)
    c = math.cos(psi[0])
    s = math.sin(psi[0])
    iq = _yaw_quat(psi[0])
    if not with_rates:
        z3 = (0.0, 0.0, 0.0)
        return rd, psi, (0.0, 0.0, 0.0, 0.0), z3, z3, c, s, iq
    f0 = (m * rd[2][0], m * rd[2][1], m * (rd[2][2] + g))  # f = m r_d'' - f_g
    f1 = (m * rd[3][0], m * rd[3][1], m * rd[3][2])
    f2 = (m * rd[4][0], m * rd[4][1], m * rd[4][2])
    q_ff, wd, wdd = _feedforward_rates_cs(f0, f1, f2, psi, c, s, iq)
    return rd, psi, q_ff, wd, wdd, c, s, iq


@njit(cache=True, inline="always")
def _feedforward_state(traj, t, m, g):
    """Tuple form of :func:`feedforward_state`: ``(rd, psi, q_ff, w_d, w_d')``."""
    rd, psi, q_ff, wd, wdd, _c, _s, _iq = _feedforward_state_cs(traj, t, m, g, True)
    return rd, psi, q_ff, wd, wdd


@njit(cache=True)
def feedforward_state(traj, t, m, g):
    """Attitude, rates and thrust of the path's feed-forward solution at time ``t``.

    Returns ``rd`` (5x3 derivatives of r_d), ``psi`` (3), ``q_ff``, ``w_d``, ``w_d'``.
    """
    rd, psi, q_ff, wd, wdd = _feedforward_state(traj, t, m, g)
    rda = np.empty((5, 3))
    for k in range(5):
        for i in range(3):
            rda[k, i] = rd[k][i]
    return rda, _a3(psi), _a4(q_ff), _a3(wd), _a3(wdd)


@njit(cache=True, inline="always")
def _controller(ctrl, veh, traj, x, t, mem, aux):
    """Tuple form of :func:`controller`: returns the commanded rotor speeds as a 4-tuple."""
    m = veh.m
    g = veh.g
    J = veh.J
    # the chain rule for w_d runs only when the feed-forward w_d is what the law uses
    ff = ctrl.wd_mode == WD_FEEDFORWARD
    rd, psi, _qff, wd, wdd, cpsi, spsi, iq = _feedforward_state_cs(traj, t, m, g, ff)
    re = (x[0] - rd[0][0], x[1] - rd[0][1], x[2] - rd[0][2])  # Eq. (24)
    ve = (x[3] - rd[1][0], x[4] - rd[1][1], x[5] - rd[1][2])  # Eq. (25)
    q = (x[6], x[7], x[8], x[9])
    w = (x[10], x[11], x[12])

    if ctrl.kind == CTRL_RSMC:
        Lp = ctrl.lambda_p
        xi = (ve[0] + Lp[0] * re[0], ve[1] + Lp[1] * re[1], ve[2] + Lp[2] * re[2])  # Eq. (64)
        s0 = switch_fn(xi[0], ctrl.switch, ctrl.boundary)
        s1 = switch_fn(xi[1], ctrl.switch, ctrl.boundary)
        s2 = switch_fn(xi[2], ctrl.switch, ctrl.boundary)
        ke = ctrl.eta_p
        ks = ctrl.sigma_p
        kd = ctrl.delta_p
        u1 = (  # Eq. (70)
            m * (rd[2][0] - Lp[0] * ve[0] - ke[0] * s0 - ks[0] * xi[0] - kd[0] * s0),
            m * (rd[2][1] - Lp[1] * ve[1] - ke[1] * s1 - ks[1] * xi[1] - kd[1] * s1),
            m * (rd[2][2] - Lp[2] * ve[2] - ke[2] * s2 - ks[2] * xi[2] - kd[2] * s2),
        )
    else:
        xi = (0.0, 0.0, 0.0)
        kp = ctrl.Kp_p
        kv = ctrl.Kd_p
        u1 = (  # Eq. (62)
            m * (-kp[0] * re[0] - kv[0] * ve[0]),
            m * (-kp[1] * re[1] - kv[1] * ve[1]),
            m * (-kp[2] * re[2] - kv[2] * ve[2]),
        )
    # u1 is the total non-aerodynamic force f_g + R f_p (Eq. 26); the laws give it directly
    f = (u1[0], u1[1], u1[2] + m * g)  # f = u1 - f_g (Eq. 52)
    qd, Unorm = _desired_attitude_cs(f, cpsi, spsi, iq)
    R = _rot(q)
    if ctrl.thrust == THRUST_PROJECTED:
        U1 = f[0] * R[2] + f[1] * R[5] + f[2] * R[8]  # f . (R e3)
        if U1 < 0.0:
            U1 = 0.0
    else:
        U1 = Unorm

    # desired body rate
    if ctrl.wd_mode == WD_NUMERICAL:
        if mem[M_N] >= 1.0:
            h = t - mem[M_T]
            dq = _qconjmul((mem[M_QD], mem[M_QD + 1], mem[M_QD + 2], mem[M_QD + 3]), qd)
            sg = 2.0 / h if dq[0] >= 0.0 else -2.0 / h
            wd = (sg * dq[1], sg * dq[2], sg * dq[3])
            if mem[M_N] >= 2.0:
                wdd = (
                    (wd[0] - mem[M_WD]) / h,
                    (wd[1] - mem[M_WD + 1]) / h,
                    (wd[2] - mem[M_WD + 2]) / h,
                )
            else:
                wdd = (0.0, 0.0, 0.0)
        else:
            wd = (0.0, 0.0, 0.0)
            wdd = (0.0, 0.0, 0.0)
        for i in range(4):
            mem[M_QD + i] = qd[i]
        for i in range(3):
            mem[M_WD + i] = wd[i]
        mem[M_N] += 1.0
        mem[M_T] = t

    qe = _qconjmul(qd, q)  # Eq. (33)
    p0 = qe[0]
    p = (qe[1], qe[2], qe[3])
    Re = _rot(qe)  # Eq. (32): R_e = R_d^T R = R(q_e)
    Rwd = _RTv(Re, wd)
    we = _sub(w, Rwd)  # Eq. (34)
    sp0 = sgn0(p0)

    if ctrl.kind == CTRL_RSMC:
        cp = _cross(p, we)
        pw = (p0 * we[0] + cp[0], p0 * we[1] + cp[1], p0 * we[2] + cp[2])  # (p0 I + [p]x) w_e
        Rwdd = _RTv(Re, wdd)
        tr = _cross(we, Rwd)
        gyro = _cross(w, (J[0] * w[0], J[1] * w[1], J[2] * w[2]))
        La = ctrl.lambda_a
        zeta = (  # Eq. (72)
            we[0] + La[0] * sp0 * p[0],
            we[1] + La[1] * sp0 * p[1],
            we[2] + La[2] * sp0 * p[2],
        )
        u2 = (
            _att_axis(ctrl, 0, zeta, sp0, pw, Rwdd, tr) * J[0] + gyro[0],  # Eq. (78), exact
            _att_axis(ctrl, 1, zeta, sp0, pw, Rwdd, tr) * J[1] + gyro[1],
            _att_axis(ctrl, 2, zeta, sp0, pw, Rwdd, tr) * J[2] + gyro[2],
        )
    else:
        zeta = (0.0, 0.0, 0.0)
        kp = ctrl.Kp_a
        kv = ctrl.Kd_a
        u2 = (  # Eq. (63)
            J[0] * (-kp[0] * sp0 * p[0] - kv[0] * we[0]),
            J[1] * (-kp[1] * sp0 * p[1] - kv[1] * we[1]),
            J[2] * (-kp[2] * sp0 * p[2] - kv[2] * we[2]),
        )

    Om = _allocate(U1, u2, veh.Ainv, veh.max_rotor_speed)  # Eq. (53)

    for i in range(3):
        aux[A_RD + i] = rd[0][i]
        aux[A_VD + i] = rd[1][i]
        aux[A_U2 + i] = u2[i]
        aux[A_XI + i] = xi[i]
        aux[A_ZETA + i] = zeta[i]
        aux[A_WD + i] = wd[i]
        aux[A_WDD + i] = wdd[i]
        aux[A_U1V + i] = u1[i]
    for i in range(4):
        aux[A_QD + i] = qd[i]
    aux[A_U1] = U1
    aux[A_PSID] = psi[0]
    return Om


@njit(cache=True, inline="always")
def _att_axis(ctrl, i, zeta, sp0, pw, Rwdd, tr):
    """Bracket of Eq. (78), exact form, for axis ``i`` (an angular acceleration)."""
    sz = switch_fn(zeta[i], ctrl.switch, ctrl.boundary)
    return (
        -ctrl.eta_a[i] * sz
        - ctrl.sigma_a[i] * zeta[i]
        - ctrl.delta_a[i] * sz
        - 0.5 * ctrl.lambda_a[i] * sp0 * pw[i]
        + Rwdd[i]
        - tr[i]
    )


@njit(cache=True)
def controller(ctrl, veh, traj, x, t, mem, aux):
    """Evaluate PD or RSMC at state ``x`` and time ``t``; return commanded rotor speeds.

    Writes the diagnostics into ``aux`` (layout ``A_*``) and updates ``mem`` (numerical
    ``w_d``).  Allocation: ``Omega_i^2 = A^-1 [U1, u2]`` clipped at 0 (Eq. 53).
    """
    return _a4(_controller(ctrl, veh, traj, x, t, mem, aux))


@njit(cache=True)
def _open_loop_speeds(open_t, open_w, t):
    """Tuple form of :func:`open_loop_speeds`, on the schedule arrays themselves."""
    k = 0
    n = open_t.shape[0]
    while k + 1 < n and open_t[k + 1] <= t:
        k += 1
    return (open_w[k, 0], open_w[k, 1], open_w[k, 2], open_w[k, 3])


@njit(cache=True)
def open_loop_speeds(ctrl, t):
    """Zero-order-held rotor schedule: the row of ``open_w`` whose start ``open_t`` is last <= t."""
    return _a4(_open_loop_speeds(ctrl.open_t, ctrl.open_w, t))


@njit(cache=True)
def reference_only(traj, t, m, g, aux):
    """Fill ``aux`` with the path's reference when no controller runs (open loop)."""
    rd, psi, q_ff, wd, wdd = _feedforward_state(traj, t, m, g)
    aux[:] = 0.0
    for i in range(3):
        aux[A_RD + i] = rd[0][i]
        aux[A_VD + i] = rd[1][i]
        aux[A_WD + i] = wd[i]
        aux[A_WDD + i] = wdd[i]
    for i in range(4):
        aux[A_QD + i] = q_ff[i]
    aux[A_PSID] = psi[0]
