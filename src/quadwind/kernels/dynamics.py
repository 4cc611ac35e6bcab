"""Equations of motion and the fixed-step RK4 integrator (Eqs. 16-21, 38).

``r' = v``; ``m v' = f_g + R (f_p + f_a)``; ``q' = 1/2 q (x) (0, w)``;
``J w' + w x J w = m_p + m_r + m_a`` (Eqs. 16-21), with the relative wind in B
``W = R^T (v_wind - v) + w_turb`` (Eq. 38) driving ``f_a`` and ``m_a`` (Eqs. 14-15).
A known injected disturbance adds ``D_inj`` to ``v'`` and ``T_inj`` to ``w'``.

Within one RK4 step the rotor speeds follow the exact solution of the motor model for the
held command (constant when the time constant is 0), the mean wind is evaluated at each
stage's time and height, and the turbulence (a sampled random process) is held.

The underscore functions write into caller-owned buffers so the flight loop allocates
nothing per step; :func:`rhs` and :func:`rk4_step` wrap them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..state import IQ, IV, IW, NX
from .quat import _a3, _cross, _qdot, _rot, _RTv
from .vehicle import _aero_wrench, _rotor_wrench
from .wind import _mean_wind, _wind_at_height, _wind_at_time


@njit(cache=True, inline="always")
def _injected(dist, t):
    """Tuple form of :func:`injected`."""
    if not dist.on:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    om = 2.0 * math.pi * dist.freq * t
    return (
        (
            dist.D0[0] + dist.D1[0] * math.sin(om + dist.phase[0]),
            dist.D0[1] + dist.D1[1] * math.sin(om + dist.phase[1]),
            dist.D0[2] + dist.D1[2] * math.sin(om + dist.phase[2]),
        ),
        (
            dist.T0[0] + dist.T1[0] * math.sin(om + dist.phase[3]),
            dist.T0[1] + dist.T1[1] * math.sin(om + dist.phase[4]),
            dist.T0[2] + dist.T1[2] * math.sin(om + dist.phase[5]),
        ),
    )


@njit(cache=True)
def injected(dist, t):
    """Injected disturbance ``(D_inj (E), T_inj (B))`` at time ``t``."""
    D, T = _injected(dist, t)
    return _a3(D), _a3(T)


@njit(cache=True, inline="always")
def _relative_wind_vw(x, R, vw, turbB):
    """Eq. (38): ``W = R^T (v_wind - v) + w_turb``, a 3-tuple in B, for mean wind ``vw`` (E)."""
    d = _RTv(R, (vw[0] - x[IV], vw[1] - x[IV + 1], vw[2] - x[IV + 2]))
    return (d[0] + turbB[0], d[1] + turbB[1], d[2] + turbB[2])  # Eq. (38)


@njit(cache=True)
def relative_wind(x, t, R, wind, turbB):
    """Relative wind in B, Eq. (38): ``W = R^T (v_wind - v) + w_turb`` (R a 3x3 array)."""
    Rt = (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2])
    return _a3(_relative_wind_vw(x, Rt, _mean_wind(wind, t, x[2]), turbB))


@njit(cache=True, inline="always")
def _rhs_into(x, t, Omega2, veh, aero, vw, turbB, dist, out):
    """Write ``x'`` (Eqs. 16-21) into ``out``; ``vw`` is the mean wind (E) at ``x``, ``t``."""
    q = (x[IQ], x[IQ + 1], x[IQ + 2], x[IQ + 3])
    w = (x[IW], x[IW + 1], x[IW + 2])
    R = _rot(q)
    f_p, u2 = _rotor_wrench(Omega2, veh.s, veh.spin, veh.kT, veh.kR)  # Eqs. (10)-(13)
    if aero.scale != 0.0:
        Wb = _relative_wind_vw(x, R, vw, turbB)
        f_a, m_a = _aero_wrench(Wb, aero.rho, aero.C_D, aero.C_M, aero.scale)  # Eqs. (14)-(15)
    else:
        f_a = (0.0, 0.0, 0.0)
        m_a = (0.0, 0.0, 0.0)
    D, T = _injected(dist, t)
    fb0 = f_p[0] + f_a[0]
    fb1 = f_p[1] + f_a[1]
    fb2 = f_p[2] + f_a[2]
    im = 1.0 / veh.m
    out[0] = x[IV]  # Eq. (16): r' = v
    out[1] = x[IV + 1]
    out[2] = x[IV + 2]
    out[IV] = (R[0] * fb0 + R[1] * fb1 + R[2] * fb2) * im + D[0]  # Eq. (17)
    out[IV + 1] = (R[3] * fb0 + R[4] * fb1 + R[5] * fb2) * im + D[1]
    out[IV + 2] = (R[6] * fb0 + R[7] * fb1 + R[8] * fb2) * im + D[2] - veh.g  # f_g, Eq. (9)
    qd = _qdot(q, w)  # Eq. (18)
    out[IQ] = qd[0]
    out[IQ + 1] = qd[1]
    out[IQ + 2] = qd[2]
    out[IQ + 3] = qd[3]
    J = veh.J
    gyro = _cross(w, (J[0] * w[0], J[1] * w[1], J[2] * w[2]))
    Ji = veh.Jinv
    out[IW] = (u2[0] + m_a[0] - gyro[0]) * Ji[0] + T[0]  # Eqs. (19)-(21)
    out[IW + 1] = (u2[1] + m_a[1] - gyro[1]) * Ji[1] + T[1]
    out[IW + 2] = (u2[2] + m_a[2] - gyro[2]) * Ji[2] + T[2]


@njit(cache=True)
def rhs(x, t, Omega2, veh, aero, wind, turbB, dist):
    """State derivative ``x'`` (Eqs. 16-21) for squared rotor speeds ``Omega2``."""
    out = np.empty(NX)
    _rhs_into(x, t, Omega2, veh, aero, _mean_wind(wind, t, x[2]), turbB, dist, out)
    return out


@njit(cache=True, inline="always")
def _motor_sq(Om0, Omc, h, tau):
    """Squared rotor speeds ``h`` seconds into a step, from ``Om0`` towards the held ``Omc``.

    Exact solution of ``tau Omega' = Omega_c - Omega`` for a held command; ``tau = 0`` is an
    ideal motor.
    """
    if tau > 0.0:
        e = math.exp(-h / tau)
        o0 = Omc[0] + (Om0[0] - Omc[0]) * e
        o1 = Omc[1] + (Om0[1] - Omc[1]) * e
        o2 = Omc[2] + (Om0[2] - Omc[2]) * e
        o3 = Omc[3] + (Om0[3] - Omc[3]) * e
        return (o0 * o0, o1 * o1, o2 * o2, o3 * o3)
    return (Omc[0] * Omc[0], Omc[1] * Omc[1], Omc[2] * Omc[2], Omc[3] * Omc[3])


@njit(cache=True, inline="always")
def _rk4_into(x, t, dt, Om0, Omc, veh, aero, wind, vw0, turbB, dist, k1, k2, k3, k4, xs, xn):
    """Classical RK4 step of :func:`rhs` from ``x`` into ``xn``, then renormalise ``q``.

    ``vw0`` is the mean wind at ``x`` and ``t`` (the loop has it); the two mid-step stages
    share the wind's time part, so each distinct time is looked up once.
    """
    tau = veh.tau_motor
    O1 = _motor_sq(Om0, Omc, 0.0, tau)
    Oh = _motor_sq(Om0, Omc, 0.5 * dt, tau)
    O2 = _motor_sq(Om0, Omc, dt, tau)
    h2 = 0.5 * dt
    aero_on = aero.scale != 0.0
    _rhs_into(x, t, O1, veh, aero, vw0, turbB, dist, k1)
    for i in range(NX):
        xs[i] = x[i] + h2 * k1[i]
    twh = _wind_at_time(wind, t + h2) if aero_on else (0.0, 1.0, 0.0)
    vw = _wind_at_height(wind, twh, xs[2])
    _rhs_into(xs, t + h2, Oh, veh, aero, vw, turbB, dist, k2)
    for i in range(NX):
        xs[i] = x[i] + h2 * k2[i]
    vw = _wind_at_height(wind, twh, xs[2])
    _rhs_into(xs, t + h2, Oh, veh, aero, vw, turbB, dist, k3)
    for i in range(NX):
        xs[i] = x[i] + dt * k3[i]
    tw1 = _wind_at_time(wind, t + dt) if aero_on else (0.0, 1.0, 0.0)
    vw = _wind_at_height(wind, tw1, xs[2])
    _rhs_into(xs, t + dt, O2, veh, aero, vw, turbB, dist, k4)
    c = dt / 6.0
    for i in range(NX):
        xn[i] = x[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = math.sqrt(xn[IQ] ** 2 + xn[IQ + 1] ** 2 + xn[IQ + 2] ** 2 + xn[IQ + 3] ** 2)
    for i in range(4):
        xn[IQ + i] /= n


@njit(cache=True)
def rk4_step(x, t, dt, Om0, Omc, veh, aero, wind, turbB, dist):
    """One classical RK4 step of :func:`rhs`, then renormalise ``q``."""
    k = np.empty((5, NX))
    xn = np.empty(NX)
    vw0 = _mean_wind(wind, t, x[2])
    _rk4_into(
        x, t, dt, Om0, Omc, veh, aero, wind, vw0, turbB, dist, k[0], k[1], k[2], k[3], k[4], xn
    )
    return xn


@njit(cache=True, inline="always")
def _motor_advance(Om0, Omc, dt, tau):
    """Rotor speeds at the end of a step (the exact first-order lag of :func:`_motor_sq`)."""
    if tau > 0.0:
        e = math.exp(-dt / tau)
        return (
            Omc[0] + (Om0[0] - Omc[0]) * e,
            Omc[1] + (Om0[1] - Omc[1]) * e,
            Omc[2] + (Om0[2] - Omc[2]) * e,
            Omc[3] + (Om0[3] - Omc[3]) * e,
        )
    return (Omc[0], Omc[1], Omc[2], Omc[3])
