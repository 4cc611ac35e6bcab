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

from .quat import _a3, _a4


@njit(cache=True)
def inertia_from_arms(m_r, a, b):
    """Eq. (8): ``J = diag(4 m_r a^2, 4 m_r b^2, 4 m_r (a^2 + b^2))``."""
    J = np.empty(3)
    J[0] = 4.0 * m_r * a * a  # Eq. (8)
    J[1] = 4.0 * m_r * b * b
    J[2] = 4.0 * m_r * (a * a + b * b)
    return J


@njit(cache=True)
def hover_speed(m, g, kT):
    """Rotor speed that holds the vehicle still: ``4 kT Omega^2 = m g`` (Eqs. 9, 12)."""
    return math.sqrt(m * g / (4.0 * kT))


@njit(cache=True)
def rotor_positions(a, b):
    """Rotor positions ``s_i`` in B (Eqs. 4-7), rotor 1 front-right, counter-clockwise."""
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


@njit(cache=True, inline="always")
def _rotor_wrench(Omega2, s, spin, kT, kR):
    """Tuple form of :func:`rotor_wrench`: ``((f_p), (u2))``."""
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(4):
        fi = kT * Omega2[i]  # Eq. (12): f_i = [0, 0, kT Omega_i^2]
        fz += fi  # Eq. (10)
        mx += s[i][1] * fi  # Eq. (11): s_i x f_i = [y_i f_i, -x_i f_i, 0]
        my -= s[i][0] * fi
        mz += spin[i] * kR * Omega2[i]  # Eq. (13)
    return (0.0, 0.0, fz), (mx, my, mz)


@njit(cache=True)
def rotor_wrench(Omega2, s, spin, kT, kR):
    """Thrust ``f_p`` (B) and rotor moment ``u2 = m_p + m_r`` (B) from squared speeds.

    Eqs. (10)-(13): ``f_i = [0, 0, kT Omega_i^2]``, ``m_p = sum s_i x f_i``,
    ``m_r = [0, 0, sum (-1)^i kR Omega_i^2]``.
    """
    f, m = _rotor_wrench(Omega2, s, spin, kT, kR)
    return _a3(f), _a3(m)


@njit(cache=True, inline="always")
def _aero_wrench(Wrel, rho, C_D, C_M, scale):
    """Tuple form of :func:`aero_wrench`."""
    sp = math.sqrt(Wrel[0] * Wrel[0] + Wrel[1] * Wrel[1] + Wrel[2] * Wrel[2])
    kf = 0.5 * rho * C_D * sp * scale  # Eq. (14)
    km = 0.5 * rho * C_M * sp * scale  # Eq. (15)
    return (kf * Wrel[0], kf * Wrel[1], kf * Wrel[2]), (km * Wrel[0], km * Wrel[1], km * Wrel[2])


@njit(cache=True)
def aero_wrench(Wrel, rho, C_D, C_M, scale):
    """Aerodynamic force and moment in B from the relative wind ``Wrel`` (B).

    Eqs. (14)-(15): ``f_a = 1/2 rho C_D |W| W``, ``m_a = 1/2 rho C_M |W| W``, times the
    study factor ``scale`` (1 = the paper, 0 = off).
    """
    f, m = _aero_wrench(Wrel, rho, C_D, C_M, scale)
    return _a3(f), _a3(m)


@njit(cache=True, inline="always")
def _allocate(U1, u2, Ainv, max_speed):
    """Tuple form of :func:`allocate`."""
    o0 = _alloc1(0, U1, u2, Ainv, max_speed)
    o1 = _alloc1(1, U1, u2, Ainv, max_speed)
    o2 = _alloc1(2, U1, u2, Ainv, max_speed)
    o3 = _alloc1(3, U1, u2, Ainv, max_speed)
    return (o0, o1, o2, o3)


@njit(cache=True, inline="always")
def _alloc1(i, U1, u2, Ainv, max_speed):
    row = Ainv[i]
    o2 = row[0] * U1 + row[1] * u2[0] + row[2] * u2[1] + row[3] * u2[2]
    if o2 < 0.0:  # Eq. (53): a rotor cannot push
        o2 = 0.0
    o = math.sqrt(o2)
    return o if o < max_speed else max_speed


@njit(cache=True)
def allocate(U1, u2, Ainv, max_speed):
    """Rotor speeds from total thrust and body torque (inverse of Eq. 51, Eq. 53).

    ``Omega_i^2 = (A^-1 [U1, u2])_i``, clipped at 0 (a rotor cannot push), then
    ``Omega_i = sqrt(Omega_i^2)`` limited to ``max_speed``.
    """
    return _a4(_allocate(U1, u2, Ainv, max_speed))
