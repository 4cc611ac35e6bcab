"""Vehicle model: inertia, rotor wrench, aerodynamics, allocation (Eqs. 8-15, 51).

Rotor layout (NOTES.md; Figure 1 is missing from the extraction): rotor 1 front-right,
numbered counter-clockwise seen from above, ``s_i = [+-b, +-a, 0]`` with ``a`` the lateral
(y) and ``b`` the longitudinal (x) arm, so that ``J = diag(4 m_r a^2, 4 m_r b^2,
4 m_r (a^2 + b^2))`` (Eq. 8).  The allocation matrix is built from the same ``s_i`` as the
thrust moment, so any layout gives a consistent closed loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .quat import cross


@njit(cache=True)
def inertia_from_arms(m_r, a, b):
    """Eq. (8): ``J = diag(4 m_r a^2, 4 m_r b^2, 4 m_r (a^2 + b^2))``."""
    J = np.empty(3)
    J[0] = 4.0 * m_r * a * a  # Eq. (8)
    J[1] = 4.0 * m_r * b * b
    J[2] = 4.0 * m_r * (a * a + b * b)
    return J


@njit(cache=True)
def rotor_positions(a, b):
    """Rotor positions ``s_i`` in B (Eq. 10), rotor 1 front-right, counter-clockwise."""
    s = np.empty((4, 3))
    s[0, 0], s[0, 1], s[0, 2] = b, -a, 0.0
    s[1, 0], s[1, 1], s[1, 2] = b, a, 0.0
    s[2, 0], s[2, 1], s[2, 2] = -b, a, 0.0
    s[3, 0], s[3, 1], s[3, 2] = -b, -a, 0.0
    return s


@njit(cache=True)
def spin_signs():
    """``(-1)^i`` for rotors i = 1..4 (Eq. 13): rotors 1 and 3 give -kR Omega^2."""
    sg = np.empty(4)
    for i in range(4):
        sg[i] = (-1.0) ** (i + 1)
    return sg


@njit(cache=True)
def allocation_matrix(s, spin, kT, kR):
    """Eq. (51): ``[U1, U2, U3, U4] = A [Omega_1^2 .. Omega_4^2]``.

    Rows: total thrust ``kT``; roll moment ``kT y_i``; pitch moment ``-kT x_i``; yaw moment
    ``kR (-1)^i``, all from the rotor positions ``s`` used by :func:`rotor_wrench`.
    """
    A = np.empty((4, 4))
    for i in range(4):
        A[0, i] = kT  # Eq. (51), U1
        A[1, i] = kT * s[i, 1]  # Eq. (51), roll: (s_i x f_i)_x = y_i f_i
        A[2, i] = -kT * s[i, 0]  # Eq. (51), pitch: (s_i x f_i)_y = -x_i f_i
        A[3, i] = kR * spin[i]  # Eq. (51), yaw (rotor drag torque, Eq. 13)
    return A


@njit(cache=True)
def rotor_wrench(Omega2, s, spin, kT, kR):
    """Thrust ``f_p`` (B) and rotor moment ``u2 = m_p + m_r`` (B) from squared speeds.

    Eqs. (10)-(13): ``f_i = [0, 0, kT Omega_i^2]``, ``m_p = sum s_i x f_i``,
    ``m_r = [0, 0, sum (-1)^i kR Omega_i^2]``.
    """
    f_p = np.zeros(3)
    u2 = np.zeros(3)
    fi = np.zeros(3)
    for i in range(4):
        fi[2] = kT * Omega2[i]  # Eq. (12)
        f_p[2] += fi[2]  # Eq. (10)
        si = s[i]
        mi = cross(si, fi)  # Eq. (11)
        u2[0] += mi[0]
        u2[1] += mi[1]
        u2[2] += mi[2] + spin[i] * kR * Omega2[i]  # Eq. (13)
    return f_p, u2


@njit(cache=True)
def aero_wrench(Wrel, rho, C_D, C_M, scale):
    """Aerodynamic force and moment in B from the relative wind ``Wrel`` (B).

    Eqs. (14)-(15): ``f_a = 1/2 rho C_D |W| W``, ``m_a = 1/2 rho C_M |W| W``, times the
    study factor ``scale`` (1 = the paper, 0 = off).
    """
    sp = math.sqrt(Wrel[0] * Wrel[0] + Wrel[1] * Wrel[1] + Wrel[2] * Wrel[2])
    kf = 0.5 * rho * C_D * sp * scale  # Eq. (14)
    km = 0.5 * rho * C_M * sp * scale  # Eq. (15)
    f_a = np.empty(3)
    m_a = np.empty(3)
    for i in range(3):
        f_a[i] = kf * Wrel[i]
        m_a[i] = km * Wrel[i]
    return f_a, m_a


@njit(cache=True)
def allocate(U1, u2, Ainv, max_speed):
    """Rotor speeds from total thrust and body torque (inverse of Eq. 51, Eq. 53).

    ``Omega_i^2 = (A^-1 [U1, u2])_i``, clipped at 0 (a rotor cannot push), then
    ``Omega_i = sqrt(Omega_i^2)`` limited to ``max_speed``.
    """
    Om = np.empty(4)
    for i in range(4):
        o2 = Ainv[i, 0] * U1 + Ainv[i, 1] * u2[0] + Ainv[i, 2] * u2[1] + Ainv[i, 3] * u2[2]
        if o2 < 0.0:
            o2 = 0.0
        o = math.sqrt(o2)
        if o > max_speed:
            o = max_speed
        Om[i] = o
    return Om
