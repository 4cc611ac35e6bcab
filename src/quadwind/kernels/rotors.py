"""Rotors and body aerodynamics: wrench, allocation, hover (Eqs. 8-15, 51-53).

A vehicle has ``n`` rotors at positions ``s_i`` (body frame) with drag-torque signs
``spin_i``; the paper's quadrotor (rotor 1 front-right, numbered counter-clockwise seen
from above, ``s_i = [+-b, +-a, 0]``) is one geometry of :mod:`quadwind.models.vehicles`.
The allocation matrix is built from the same ``s_i`` as the thrust moment, so any layout
gives a consistent closed loop.  Rotor-indexed quantities (speeds, their squares) are
float64 arrays of length ``n``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def inertia_from_arms(m_r, a, b):
    """Eq. (8): ``J = diag(4 m_r a^2, 4 m_r b^2, 4 m_r (a^2 + b^2))``, a 3-tuple."""
    return (4.0 * m_r * a * a, 4.0 * m_r * b * b, 4.0 * m_r * (a * a + b * b))  # Eq. (8)


@njit(cache=True)
def hover_speed(m, g, kT, n):
    """Rotor speed that holds the vehicle still: ``n kT Omega^2 = m g`` (Eqs. 9, 12)."""
    return math.sqrt(m * g / (n * kT))


@njit(cache=True)
def allocation_matrix(s, spin, kT, kR):
    """Eq. (51): ``[U1, U2, U3, U4] = A [Omega_1^2 .. Omega_n^2]``, a (4, n) array.

    Rows: total thrust ``kT``; roll moment ``kT y_i``; pitch moment ``-kT x_i``; yaw moment
    ``kR spin_i``, all from the rotor positions ``s`` used by :func:`rotor_wrench`.
    """
    n = len(spin)
    A = np.empty((4, n))
    for i in range(n):
        A[0, i] = kT  # Eq. (51), U1
        A[1, i] = kT * s[i][1]  # Eq. (51), roll: (s_i x f_i)_x = y_i f_i
        A[2, i] = -kT * s[i][0]  # Eq. (51), pitch: (s_i x f_i)_y = -x_i f_i
        A[3, i] = kR * spin[i]  # Eq. (51), yaw (rotor drag torque, Eq. 13)
    return A


@njit(cache=True)
def rotor_wrench(O2, s, spin, kT, kR):
    """Thrust ``f_p`` (B) and rotor moment ``u2 = m_p + m_r`` (B) from squared speeds.

    Eqs. (10)-(13): ``f_i = [0, 0, kT Omega_i^2]``, ``m_p = sum s_i x f_i``,
    ``m_r = [0, 0, sum spin_i kR Omega_i^2]``.  Returns ``((f_p), (u2))`` as 3-tuples.
    """
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(len(spin)):
        fi = kT * O2[i]  # Eq. (12): f_i = [0, 0, kT Omega_i^2]
        fz += fi  # Eq. (10)
        mx += s[i][1] * fi  # Eq. (11): s_i x f_i = [y_i f_i, -x_i f_i, 0]
        my -= s[i][0] * fi
        mz += spin[i] * kR * O2[i]  # Eq. (13)
    return (0.0, 0.0, fz), (mx, my, mz)


@njit(cache=True)
def aero_wrench(Wrel, rho, C_D, C_M, scale):
    """Aerodynamic force and moment in B from the relative wind ``Wrel`` (B), as 3-tuples.

    Eqs. (14)-(15): ``f_a = 1/2 rho C_D |W| W``, ``m_a = 1/2 rho C_M |W| W``, times the
    study factor ``scale`` (1 = the paper, 0 = off).
    """
    sp = math.sqrt(Wrel[0] * Wrel[0] + Wrel[1] * Wrel[1] + Wrel[2] * Wrel[2])
    kf = 0.5 * rho * C_D * sp * scale  # Eq. (14)
    km = 0.5 * rho * C_M * sp * scale  # Eq. (15)
    return (kf * Wrel[0], kf * Wrel[1], kf * Wrel[2]), (km * Wrel[0], km * Wrel[1], km * Wrel[2])


@njit(cache=True)
def rotor_drag(w, Wb, O, squared, s, kd, kz):
    """Force and moment (B) of the rotors' drag: the H-force and the axial inflow drag.

    Per rotor, ``F_i = -Omega_i K v_i`` with ``K = diag(kd, kd, kz)`` and ``v_i = w x s_i - W``
    the velocity of hub ``i`` relative to the air (``W`` is the relative wind in B, Eq. 38),
    acting at the hub, so it also makes the moment ``s_i x F_i`` (Kai et al. 2017; Faessler
    et al. 2018; RotorPy's ``compute_body_wrench`` has the same form).  ``O`` are the rotor
    speeds, or their squares if ``squared`` (what the right-hand side has).  Returns
    ``((F), (M))`` as 3-tuples.
    """
    fx = fy = fz = 0.0
    mx = my = mz = 0.0
    for i in range(len(O)):
        om = math.sqrt(O[i]) if squared else O[i]
        r = s[i]
        vx = w[1] * r[2] - w[2] * r[1] - Wb[0]  # w x s_i - W
        vy = w[2] * r[0] - w[0] * r[2] - Wb[1]
        vz = w[0] * r[1] - w[1] * r[0] - Wb[2]
        Fx = -om * kd * vx
        Fy = -om * kd * vy
        Fz = -om * kz * vz
        fx += Fx
        fy += Fy
        fz += Fz
        mx += r[1] * Fz - r[2] * Fy
        my += r[2] * Fx - r[0] * Fz
        mz += r[0] * Fy - r[1] * Fx
    return (fx, fy, fz), (mx, my, mz)


@njit(cache=True)
def translational_lift(w, Wb, s, kh):
    """Force and moment (B) of the rotors' translational lift.

    Per rotor, the thrust grows by ``k_h (v_ix^2 + v_iy^2)`` along the body's z axis, where
    ``v_i = w x s_i - W`` is the velocity of hub ``i`` relative to the air (``W`` the relative
    wind in B, Eq. 38); the extra thrust acts at the hub, so it also makes the moment
    ``s_i x [0, 0, dT_i] = [y_i dT_i, -x_i dT_i, 0]``.  This is RotorPy's translational-lift
    term (``k_h``, ``Multirotor.compute_body_wrench``, added in RotorPy 1.2.0).  Returns
    ``((F), (M))`` as 3-tuples.
    """
    fz = 0.0
    mx = 0.0
    my = 0.0
    for i in range(len(s)):
        r = s[i]
        vx = w[1] * r[2] - w[2] * r[1] - Wb[0]  # w x s_i - W
        vy = w[2] * r[0] - w[0] * r[2] - Wb[1]
        dT = kh * (vx * vx + vy * vy)
        fz += dT
        mx += r[1] * dT
        my -= r[0] * dT
    return (0.0, 0.0, fz), (mx, my, 0.0)


@njit(cache=True, inline="always")
def allocate_into(U1, u2, Ainv, max_speed, out):
    """Rotor speeds from total thrust and body torque into ``out`` (Eqs. 51, 53).

    ``Omega_i^2 = (A^-1 [U1, u2])_i`` (the exact inverse for four rotors, the
    pseudo-inverse for more), clipped at 0 (a rotor cannot push), then
    ``Omega_i = sqrt(Omega_i^2)`` limited to ``max_speed``.
    """
    for i in range(len(Ainv)):
        row = Ainv[i]
        o2 = row[0] * U1 + row[1] * u2[0] + row[2] * u2[1] + row[3] * u2[2]
        if o2 < 0.0:  # Eq. (53): a rotor cannot push
            o2 = 0.0
        o = math.sqrt(o2)
        out[i] = o if o < max_speed else max_speed
