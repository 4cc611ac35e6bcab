"""Equations of motion and the fixed-step RK4 integrator (Eqs. 16-21, 38).

``r' = v``; ``m v' = f_g + R (f_p + f_a)``; ``q' = 1/2 q (x) (0, w)``;
``J w' + w x J w = m_p + m_r + m_a`` (Eqs. 16-21), with the relative wind in B
``W = R^T (v_wind - v) + w_turb`` (Eq. 38) driving ``f_a`` and ``m_a`` (Eqs. 14-15).
A known injected disturbance adds ``D_inj`` to ``v'`` and ``T_inj`` to ``w'``.

Within one RK4 step the rotor speeds follow the exact solution of the motor model for the
held command (constant when the time constant is 0), the mean wind is evaluated at each
stage's time and height, and the turbulence (a sampled random process) is held.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..state import IQ, IV, IW, NX
from .quat import cross, qdot, rotmat
from .vehicle import aero_wrench, rotor_wrench
from .wind import mean_wind_E


@njit(cache=True)
def injected(dist, t):
    """Injected disturbance ``(D_inj (E), T_inj (B))`` at time ``t``."""
    D = np.zeros(3)
    T = np.zeros(3)
    if dist.on:
        om = 2.0 * math.pi * dist.freq * t
        for i in range(3):
            D[i] = dist.D0[i] + dist.D1[i] * math.sin(om + dist.phase[i])
            T[i] = dist.T0[i] + dist.T1[i] * math.sin(om + dist.phase[3 + i])
    return D, T


@njit(cache=True)
def relative_wind(x, t, R, wind, turbB):
    """Relative wind in B, Eq. (38): ``W = R^T (v_wind - v) + w_turb``."""
    vw = mean_wind_E(wind, t, x[2])
    d0 = vw[0] - x[3]
    d1 = vw[1] - x[4]
    d2 = vw[2] - x[5]
    Wb = np.empty(3)
    for i in range(3):
        Wb[i] = R[0, i] * d0 + R[1, i] * d1 + R[2, i] * d2 + turbB[i]  # Eq. (38)
    return Wb


@njit(cache=True)
def rhs(x, t, Omega2, veh, aero, wind, turbB, dist):
    """State derivative ``x'`` (Eqs. 16-21) for squared rotor speeds ``Omega2``."""
    q = x[IQ : IQ + 4]
    w = x[IW : IW + 3]
    R = rotmat(q)
    f_p, u2 = rotor_wrench(Omega2, veh.s, veh.spin, veh.kT, veh.kR)  # Eqs. (10)-(13)
    if aero.scale != 0.0:
        Wb = relative_wind(x, t, R, wind, turbB)
        f_a, m_a = aero_wrench(Wb, aero.rho, aero.C_D, aero.C_M, aero.scale)  # Eqs. (14)-(15)
    else:
        f_a = np.zeros(3)
        m_a = np.zeros(3)
    D, T = injected(dist, t)
    fb0 = f_p[0] + f_a[0]
    fb1 = f_p[1] + f_a[1]
    fb2 = f_p[2] + f_a[2]
    xd = np.empty(NX)
    xd[0] = x[IV]  # Eq. (16): r' = v
    xd[1] = x[IV + 1]
    xd[2] = x[IV + 2]
    im = 1.0 / veh.m
    for i in range(3):  # Eq. (17): m v' = f_g + R (f_p + f_a)
        xd[IV + i] = (R[i, 0] * fb0 + R[i, 1] * fb1 + R[i, 2] * fb2) * im + D[i]
    xd[IV + 2] -= veh.g  # f_g / m, Eq. (9)
    qd = qdot(q, w)  # Eq. (18)
    for i in range(4):
        xd[IQ + i] = qd[i]
    J = veh.J
    Jw = np.empty(3)
    for i in range(3):
        Jw[i] = J[i] * w[i]
    gyro = cross(w, Jw)
    for i in range(3):  # Eqs. (19)-(21): J w' = M - w x J w
        xd[IW + i] = (u2[i] + m_a[i] - gyro[i]) * veh.Jinv[i] + T[i]
    return xd


@njit(cache=True)
def motor_speeds_sq(Om0, Omc, h, tau):
    """Squared rotor speeds ``h`` seconds into a step, for start ``Om0`` and command ``Omc``.

    Exact solution of ``tau Omega' = Omega_c - Omega`` for a held command; ``tau = 0`` is an
    ideal motor.
    """
    out = np.empty(4)
    if tau > 0.0:
        e = math.exp(-h / tau)
        for i in range(4):
            o = Omc[i] + (Om0[i] - Omc[i]) * e
            out[i] = o * o
    else:
        for i in range(4):
            out[i] = Omc[i] * Omc[i]
    return out


@njit(cache=True)
def rk4_step(x, t, dt, Om0, Omc, veh, aero, wind, turbB, dist):
    """One classical RK4 step of :func:`rhs`, then renormalise ``q``."""
    tau = veh.tau_motor
    O1 = motor_speeds_sq(Om0, Omc, 0.0, tau)
    Oh = motor_speeds_sq(Om0, Omc, 0.5 * dt, tau)
    O2 = motor_speeds_sq(Om0, Omc, dt, tau)
    k1 = rhs(x, t, O1, veh, aero, wind, turbB, dist)
    k2 = rhs(x + 0.5 * dt * k1, t + 0.5 * dt, Oh, veh, aero, wind, turbB, dist)
    k3 = rhs(x + 0.5 * dt * k2, t + 0.5 * dt, Oh, veh, aero, wind, turbB, dist)
    k4 = rhs(x + dt * k3, t + dt, O2, veh, aero, wind, turbB, dist)
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    n = math.sqrt(xn[IQ] ** 2 + xn[IQ + 1] ** 2 + xn[IQ + 2] ** 2 + xn[IQ + 3] ** 2)
    for i in range(4):
        xn[IQ + i] /= n
    return xn


@njit(cache=True)
def motor_advance(Om0, Omc, dt, tau):
    """Rotor speeds at the end of a step (exact first-order lag)."""
    out = np.empty(4)
    if tau > 0.0:
        e = math.exp(-dt / tau)
        for i in range(4):
            out[i] = Omc[i] + (Om0[i] - Omc[i]) * e
    else:
        for i in range(4):
            out[i] = Omc[i]
    return out
