"""Desired attitude, quaternion error, PD and RSMC (Eqs. 24-37, 51-53, 62-78).

Desired attitude (Eqs. 28-31, 52)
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
    ``r_e = r - r_d``, ``v_e = v - r_d'``, ``q_e = q_d* (x) q = [p0, p]``, ``R_e = R_d^T R``,
    ``w_e = w - R_e^T w_d``, ``p' = 1/2 (p0 I + [p]x) w_e``.

PD (Eqs. 62-63)
    ``u1 = m (-Kp_p r_e - Kd_p v_e)``, ``u2 = J (-Kp_a sgn(p0) p - Kd_a w_e)``.

RSMC (Eqs. 64-78 as corrected in NOTES.md and docs/interpretations.md)
    ``xi = v_e + Lp r_e``,
    ``u1 = m (r_d'' - Lp v_e - Keta_p s(xi) - Ksig_p xi - Kdel_p s(xi))`` (Eq. 70);
    ``zeta = w_e + La sgn(p0) p`` (Eq. 72),
    ``u2 = J [-Keta_a s(zeta) - Ksig_a zeta - Kdel_a s(zeta) - La/2 sgn(p0) (p0 I + [p]x) w_e
    + R_e^T w_d' - w_e x (R_e^T w_d)] + w x J w`` (Eq. 78, exact form), which makes
    ``zeta' = -Keta_a s(zeta) - Ksig_a zeta - Kdel_a s(zeta) + T`` hold exactly.  ``s`` is
    ``tanh(x / boundary)`` (the paper, boundary 1) or ``sgn``.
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
from .quat import cross, matTvec, qconj, qmul, rotmat
from .trajectory import desired
from .vehicle import allocate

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


@njit(cache=True)
def switch_fn(x, mode, boundary):
    """Boundary-layer function: ``tanh(x / boundary)`` (the paper) or ``sgn(x)``."""
    if mode == SWITCH_SGN:
        if x > 0.0:
            return 1.0
        if x < 0.0:
            return -1.0
        return 0.0
    return math.tanh(x / boundary)


@njit(cache=True)
def sgn0(x):
    """``sgn`` with ``sgn(0) = +1`` (Eq. 72: the shorter of the two rotations)."""
    return -1.0 if x < 0.0 else 1.0


@njit(cache=True)
def yaw_quat(psi):
    """First desired rotation ``i`` about E z (Eq. 29)."""
    i = np.zeros(4)
    i[0] = math.cos(0.5 * psi)
    i[3] = math.sin(0.5 * psi)
    return i


@njit(cache=True)
def desired_attitude(f, psi):
    """``q_d = i (x) w`` and ``U = |f|`` for thrust vector ``f`` (E) and heading ``psi``.

    Eqs. (28)-(31), (52): ``R_d^T f = [0, 0, U]``.  For ``f`` pointing straight down the
    tilt is a half turn about the yawed x axis; for ``f = 0`` the attitude is level.
    """
    c = math.cos(psi)
    s = math.sin(psi)
    a1 = c * f[0] + s * f[1]  # a = R1(i)^T f
    a2 = -s * f[0] + c * f[1]
    a3 = f[2]
    U = math.sqrt(a1 * a1 + a2 * a2 + a3 * a3)
    w = np.zeros(4)
    if U <= 0.0:
        w[0] = 1.0
    elif U + a3 <= 1e-12 * U:
        w[1] = 1.0
    else:
        den = math.sqrt(2.0 * U * (U + a3))  # Eq. (31)
        w[0] = (U + a3) / den
        w[1] = -a2 / den
        w[2] = a1 / den
    return qmul(yaw_quat(psi), w), U  # Eq. (28)


@njit(cache=True)
def feedforward_rates(f0, f1, f2, psi):
    """Attitude ``q_ff``, body rate ``w_d`` and its derivative for a thrust history.

    ``f0, f1, f2`` are the thrust vector ``f = m r_d'' - f_g`` (E) and its first two time
    derivatives; ``psi`` holds ``psi_d`` and two derivatives.  ``q_ff = i (x) w`` as in
    :func:`desired_attitude`; with ``R_2 = R(w)`` and ``omega_2`` the spatial rate of the
    tilt in the yawed frame, ``w_d = R_2^T (psi' e3 + omega_2)`` and
    ``w_d' = -Omega_2 x w_d + R_2^T (psi'' e3 + omega_2')``, ``Omega_2 = R_2^T omega_2``.
    """
    ps, ps1, ps2 = psi[0], psi[1], psi[2]
    c = math.cos(ps)
    s = math.sin(ps)
    # a = Rz^T f and its derivatives; (Rz^T)' x = -psi' e3 x (Rz^T x)
    b0 = np.array([c * f0[0] + s * f0[1], -s * f0[0] + c * f0[1], f0[2]])
    b1 = np.array([c * f1[0] + s * f1[1], -s * f1[0] + c * f1[1], f1[2]])
    b2 = np.array([c * f2[0] + s * f2[1], -s * f2[0] + c * f2[1], f2[2]])
    a = b0
    a_1 = np.array([b1[0] + ps1 * a[1], b1[1] - ps1 * a[0], b1[2]])
    # d/dt (Rz^T f') = b2 - psi' e3 x b1
    a_2 = np.array(
        [
            b2[0] + ps1 * b1[1] + ps2 * a[1] + ps1 * a_1[1],
            b2[1] - ps1 * b1[0] - ps2 * a[0] - ps1 * a_1[0],
            b2[2],
        ]
    )
    sa = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    n = a / sa
    s1 = n[0] * a_1[0] + n[1] * a_1[1] + n[2] * a_1[2]
    n1 = (a_1 - s1 * n) / sa
    s2 = n1[0] * a_1[0] + n1[1] * a_1[1] + n1[2] * a_1[2] + n[0] * a_2[0] + n[1] * a_2[1]
    s2 += n[2] * a_2[2]
    n2 = (a_2 - s2 * n - 2.0 * s1 * n1) / sa
    # tilt quaternion w = [w0, -n2 g, n1 g, 0], g = 1 / (2 w0)
    w0 = math.sqrt(0.5 * (1.0 + n[2]))
    w0_1 = n1[2] / (4.0 * w0)
    w0_2 = (n2[2] - 4.0 * w0_1 * w0_1) / (4.0 * w0)
    g = 0.5 / w0
    g1 = -w0_1 / (2.0 * w0 * w0)
    g2 = -w0_2 / (2.0 * w0 * w0) + w0_1 * w0_1 / (w0 * w0 * w0)
    w1 = -n[1] * g
    w1_1 = -(n1[1] * g + n[1] * g1)
    w1_2 = -(n2[1] * g + 2.0 * n1[1] * g1 + n[1] * g2)
    w2 = n[0] * g
    w2_1 = n1[0] * g + n[0] * g1
    w2_2 = n2[0] * g + 2.0 * n1[0] * g1 + n[0] * g2
    om = np.array(
        [
            2.0 * (w0 * w1_1 - w0_1 * w1),
            2.0 * (w0 * w2_1 - w0_1 * w2),
            2.0 * (w1 * w2_1 - w2 * w1_1),
        ]
    )
    om1 = np.array(
        [
            2.0 * (w0 * w1_2 - w0_2 * w1),
            2.0 * (w0 * w2_2 - w0_2 * w2),
            2.0 * (w1 * w2_2 - w2 * w1_2),
        ]
    )
    wq = np.array([w0, w1, w2, 0.0])
    R2 = rotmat(wq)
    wd = matTvec(R2, np.array([om[0], om[1], om[2] + ps1]))
    Om2 = matTvec(R2, om)
    wdd = -cross(Om2, wd) + matTvec(R2, np.array([om1[0], om1[1], om1[2] + ps2]))
    q_ff = qmul(yaw_quat(ps), wq)
    return q_ff, wd, wdd


@njit(cache=True)
def feedforward_state(traj, t, m, g):
    """Attitude, rates and thrust of the path's feed-forward solution at time ``t``.

    Returns ``rd`` (5x3 derivatives of r_d), ``psi`` (3), ``q_ff``, ``w_d``, ``w_d'``.
    """
    rd, psi = desired(traj, t)
    f0 = np.empty(3)
    f1 = np.empty(3)
    f2 = np.empty(3)
    for i in range(3):
        f0[i] = m * rd[2, i]
        f1[i] = m * rd[3, i]
        f2[i] = m * rd[4, i]
    f0[2] += m * g  # f = m r_d'' - f_g
    q_ff, wd, wdd = feedforward_rates(f0, f1, f2, psi)
    return rd, psi, q_ff, wd, wdd


@njit(cache=True)
def controller(ctrl, veh, traj, x, t, mem, aux):
    """Evaluate PD or RSMC at state ``x`` and time ``t``; return commanded rotor speeds.

    Writes the diagnostics into ``aux`` (layout ``A_*``) and updates ``mem`` (numerical
    ``w_d``).  Allocation: ``Omega_i^2 = A^-1 [U1, u2]`` clipped at 0 (Eq. 53).
    """
    m = veh.m
    g = veh.g
    J = veh.J
    rd, psi, q_ff, wd, wdd = feedforward_state(traj, t, m, g)
    r = x[0:3]
    v = x[3:6]
    q = x[6:10]
    w = x[10:13]
    re = r - rd[0]  # Eq. (24)
    ve = v - rd[1]  # Eq. (25)

    u1 = np.empty(3)
    xi = np.zeros(3)
    if ctrl.kind == CTRL_RSMC:
        for i in range(3):
            xi[i] = ve[i] + ctrl.lambda_p[i] * re[i]  # Eq. (64)
            sx = switch_fn(xi[i], ctrl.switch, ctrl.boundary)
            u1[i] = m * (  # Eq. (70)
                rd[2, i]
                - ctrl.lambda_p[i] * ve[i]
                - ctrl.eta_p[i] * sx
                - ctrl.sigma_p[i] * xi[i]
                - ctrl.delta_p[i] * sx
            )
    else:
        for i in range(3):
            u1[i] = m * (-ctrl.Kp_p[i] * re[i] - ctrl.Kd_p[i] * ve[i])  # Eq. (62)
    # u1 is the total non-aerodynamic force f_g + R f_p (Eq. 26); the laws give it directly

    f = u1.copy()
    f[2] += m * g  # f = u1 - f_g (Eq. 52)
    qd, Unorm = desired_attitude(f, psi[0])
    R = rotmat(q)
    if ctrl.thrust == THRUST_PROJECTED:
        U1 = f[0] * R[0, 2] + f[1] * R[1, 2] + f[2] * R[2, 2]
        if U1 < 0.0:
            U1 = 0.0
    else:
        U1 = Unorm

    # desired body rate
    if ctrl.wd_mode == WD_NUMERICAL:
        if mem[M_N] >= 1.0:
            h = t - mem[M_T]
            dq = qmul(qconj(mem[M_QD : M_QD + 4]), qd)
            sg = 1.0 if dq[0] >= 0.0 else -1.0
            for i in range(3):
                wd[i] = 2.0 * sg * dq[i + 1] / h
            if mem[M_N] >= 2.0:
                for i in range(3):
                    wdd[i] = (wd[i] - mem[M_WD + i]) / h
            else:
                wdd[:] = 0.0
        else:
            wd[:] = 0.0
            wdd[:] = 0.0
        mem[M_QD : M_QD + 4] = qd
        mem[M_WD : M_WD + 3] = wd
        mem[M_N] += 1.0
        mem[M_T] = t
    elif ctrl.wd_mode != WD_FEEDFORWARD:
        wd[:] = 0.0
        wdd[:] = 0.0

    qe = qmul(qconj(qd), q)  # Eq. (32)
    p0 = qe[0]
    p = qe[1:4]
    Re = rotmat(qe)  # Eq. (33): R_e = R_d^T R
    Rwd = matTvec(Re, wd)
    we = w - Rwd  # Eq. (34)
    sp0 = sgn0(p0)

    u2 = np.empty(3)
    zeta = np.zeros(3)
    if ctrl.kind == CTRL_RSMC:
        pw = p0 * we + cross(p, we)  # (p0 I + [p]x) w_e, Eq. (34)
        Rwdd = matTvec(Re, wdd)
        tr = cross(we, Rwd)
        Jw = J * w
        gyro = cross(w, Jw)
        for i in range(3):
            zeta[i] = we[i] + ctrl.lambda_a[i] * sp0 * p[i]  # Eq. (72)
        for i in range(3):
            sz = switch_fn(zeta[i], ctrl.switch, ctrl.boundary)
            acc = (  # Eq. (78), exact form
                -ctrl.eta_a[i] * sz
                - ctrl.sigma_a[i] * zeta[i]
                - ctrl.delta_a[i] * sz
                - 0.5 * ctrl.lambda_a[i] * sp0 * pw[i]
                + Rwdd[i]
                - tr[i]
            )
            u2[i] = J[i] * acc + gyro[i]
    else:
        for i in range(3):
            u2[i] = J[i] * (-ctrl.Kp_a[i] * sp0 * p[i] - ctrl.Kd_a[i] * we[i])  # Eq. (63)

    Om = allocate(U1, u2, veh.Ainv, veh.max_rotor_speed)  # Eq. (53)

    aux[A_RD : A_RD + 3] = rd[0]
    aux[A_VD : A_VD + 3] = rd[1]
    aux[A_QD : A_QD + 4] = qd
    aux[A_U1] = U1
    aux[A_U2 : A_U2 + 3] = u2
    aux[A_XI : A_XI + 3] = xi
    aux[A_ZETA : A_ZETA + 3] = zeta
    aux[A_WD : A_WD + 3] = wd
    aux[A_WDD : A_WDD + 3] = wdd
    aux[A_U1V : A_U1V + 3] = u1
    aux[A_PSID] = psi[0]
    return Om


@njit(cache=True)
def open_loop_speeds(ctrl, t):
    """Zero-order-held rotor schedule: the row of ``open_w`` whose start ``open_t`` is last <= t."""
    k = 0
    n = ctrl.open_t.shape[0]
    while k + 1 < n and ctrl.open_t[k + 1] <= t:
        k += 1
    return ctrl.open_w[k].copy()


@njit(cache=True)
def reference_only(traj, t, m, g, aux):
    """Fill ``aux`` with the path's reference when no controller runs (open loop)."""
    rd, psi, q_ff, wd, wdd = feedforward_state(traj, t, m, g)
    aux[:] = 0.0
    aux[A_RD : A_RD + 3] = rd[0]
    aux[A_VD : A_VD + 3] = rd[1]
    aux[A_QD : A_QD + 4] = q_ff
    aux[A_WD : A_WD + 3] = wd
    aux[A_WDD : A_WDD + 3] = wdd
    aux[A_PSID] = psi[0]
