"""Quaternion and 3x3 helpers (Eqs. 18, 22, 23).

Quaternions are ``[e0, e1, e2, e3]``: scalar first, Hamilton, body-to-earth (see
:mod:`quadwind.state`).  The helpers are written out by hand because ``@`` inside ``njit``
needs SciPy's BLAS at run time.

Two call forms, one implementation: the underscore functions take anything indexable
(arrays or tuples) and return tuples, which numba keeps in registers, so the hot loop
allocates nothing; the public functions wrap them and return float64 arrays.  A rotation
matrix in tuple form is the 9-tuple of its rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ------------------------------------------------------------------------- tuple forms


@njit(cache=True, inline="always")
def _qmul(a, b):
    """Hamilton product ``a (x) b`` as a 4-tuple."""
    return (
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


@njit(cache=True, inline="always")
def _qconj(q):
    return (q[0], -q[1], -q[2], -q[3])


@njit(cache=True, inline="always")
def _qconjmul(a, b):
    """``a* (x) b`` as a 4-tuple."""
    return _qmul((a[0], -a[1], -a[2], -a[3]), b)


@njit(cache=True, inline="always")
def _rot(q):
    """Eq. (23) as a row-major 9-tuple: ``R = (2 e0^2 - 1) I + 2 (e e^T + e0 [e]x)``."""
    e0, e1, e2, e3 = q[0], q[1], q[2], q[3]
    c = 2.0 * e0 * e0 - 1.0  # Eq. (23), (2 e0^2 - 1) I
    return (
        c + 2.0 * e1 * e1,  # Eq. (23), + 2 e e^T + 2 e0 [e]x
        2.0 * (e1 * e2 - e0 * e3),
        2.0 * (e1 * e3 + e0 * e2),
        2.0 * (e1 * e2 + e0 * e3),
        c + 2.0 * e2 * e2,
        2.0 * (e2 * e3 - e0 * e1),
        2.0 * (e1 * e3 - e0 * e2),
        2.0 * (e2 * e3 + e0 * e1),
        c + 2.0 * e3 * e3,
    )


@njit(cache=True, inline="always")
def _Rv(R, x):
    """``R x`` for a 9-tuple matrix."""
    return (
        R[0] * x[0] + R[1] * x[1] + R[2] * x[2],
        R[3] * x[0] + R[4] * x[1] + R[5] * x[2],
        R[6] * x[0] + R[7] * x[1] + R[8] * x[2],
    )


@njit(cache=True, inline="always")
def _RTv(R, x):
    """``R^T x`` for a 9-tuple matrix."""
    return (
        R[0] * x[0] + R[3] * x[1] + R[6] * x[2],
        R[1] * x[0] + R[4] * x[1] + R[7] * x[2],
        R[2] * x[0] + R[5] * x[1] + R[8] * x[2],
    )


@njit(cache=True, inline="always")
def _cross(a, b):
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


@njit(cache=True, inline="always")
def _qdot(q, w):
    """Eq. (18): ``q' = 1/2 q (x) (0, w)`` as a 4-tuple."""
    return (
        0.5 * (-q[1] * w[0] - q[2] * w[1] - q[3] * w[2]),  # Eq. (18)
        0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1]),
        0.5 * (q[0] * w[1] - q[1] * w[2] + q[3] * w[0]),
        0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0]),
    )


@njit(cache=True, inline="always")
def _euler(q):
    """Eq. (22), corrected pitch: ``(phi, theta, psi)`` of ``Rz(psi) Ry(theta) Rx(phi)``."""
    e0, e1, e2, e3 = q[0], q[1], q[2], q[3]
    phi = math.atan2(2.0 * (e2 * e3 + e0 * e1), 1.0 - 2.0 * (e1 * e1 + e2 * e2))  # Eq. (22)
    s = 2.0 * (e0 * e2 - e1 * e3)  # Eq. (22), corrected (see docs/interpretations.md)
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    theta = math.asin(s)
    psi = math.atan2(2.0 * (e1 * e2 + e0 * e3), 1.0 - 2.0 * (e2 * e2 + e3 * e3))  # Eq. (22)
    return (phi, theta, psi)


@njit(cache=True, inline="always")
def _quat_from_euler(phi, theta, psi):
    cr = math.cos(0.5 * phi)
    sr = math.sin(0.5 * phi)
    cp = math.cos(0.5 * theta)
    sp = math.sin(0.5 * theta)
    cy = math.cos(0.5 * psi)
    sy = math.sin(0.5 * psi)
    return (
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )


# ------------------------------------------------------------------------- array forms


@njit(cache=True)
def _a3(t):
    out = np.empty(3)
    out[0] = t[0]
    out[1] = t[1]
    out[2] = t[2]
    return out


@njit(cache=True)
def _a4(t):
    out = np.empty(4)
    out[0] = t[0]
    out[1] = t[1]
    out[2] = t[2]
    out[3] = t[3]
    return out


@njit(cache=True)
def _m3(R):
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = R[3 * i + j]
    return out


@njit(cache=True)
def qmul(a, b):
    """Hamilton product ``a (x) b`` of two scalar-first quaternions."""
    return _a4(_qmul(a, b))


@njit(cache=True)
def qconj(q):
    """Conjugate ``q*`` (the inverse of a unit quaternion)."""
    return _a4(_qconj(q))


@njit(cache=True)
def qnormalize(q):
    """Return ``q / |q|``."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return _a4((q[0] / n, q[1] / n, q[2] / n, q[3] / n))


@njit(cache=True)
def rotmat(q):
    """Rotation matrix body-to-earth, ``x_E = R(q) x_B`` (Eq. 23). Valid for unit ``q``."""
    return _m3(_rot(q))


@njit(cache=True)
def cross(a, b):
    """Cross product ``a x b`` of 3-vectors."""
    return _a3(_cross(a, b))


@njit(cache=True)
def rotate(q, x):
    """Body-to-earth rotation of a vector: ``R(q) x``."""
    return _a3(_Rv(_rot(q), x))


@njit(cache=True)
def rotate_inv(q, x):
    """Earth-to-body rotation of a vector: ``R(q)^T x``."""
    return _a3(_RTv(_rot(q), x))


@njit(cache=True)
def qdot(q, w):
    """Quaternion kinematics, Eq. (18): ``q' = 1/2 q (x) (0, w)``, w in the body frame."""
    return _a4(_qdot(q, w))


@njit(cache=True)
def euler_from_quat(q):
    """Yaw-pitch-roll angles ``[phi, theta, psi]`` (rad) of ``R = Rz(psi) Ry(theta) Rx(phi)``.

    Eq. (22) with the corrected pitch formula ``theta = asin(2 (e0 e2 - e1 e3))`` (the
    extraction prints ``e0 e3 - e1 e2``, which does not invert Eq. 23).  The asin argument
    is clipped to [-1, 1] against round-off.
    """
    return _a3(_euler(q))


@njit(cache=True)
def quat_from_euler(phi, theta, psi):
    """Quaternion of ``R = Rz(psi) Ry(theta) Rx(phi)`` (inverse of :func:`euler_from_quat`)."""
    return _a4(_quat_from_euler(phi, theta, psi))
