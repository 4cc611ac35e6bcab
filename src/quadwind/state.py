"""The one state layout of quadwind, and its frame conventions.

Frames (Bae & Kang 2025, Section 2.1, Figure 1)
-----------------------------------------------
E-frame
    Earth-fixed, inertial, right-handed, **z up** (gravity is ``f_g = [0, 0, -m g]``, Eq. 9;
    the path height ``z_d = 5 m`` is a height above ground).
B-frame
    Fixed to the body at the centre of mass; body z is the thrust axis
    (``f_i = [0, 0, kT Omega_i^2]`` in B, Eq. 12), body x points to the front rotors.

Quaternion
----------
``q = [e0, e1, e2, e3]`` is **scalar first**, **Hamilton** (``i j = k``) and rotates
**body to earth**: a vector with body components ``x_B`` has earth components
``x_E = R(q) x_B`` with (Eq. 23)

    R(q) = (2 e0^2 - 1) I + 2 (e e^T + e0 [e]x),   e = [e1, e2, e3].

Its kinematics are (Eq. 18)

    q' = 1/2 q (x) (0, w),

with ``w`` the body angular rate expressed in B.  Euler angles are yaw-pitch-roll,
``R = Rz(psi) Ry(theta) Rx(phi)`` (Eq. 22, with the pitch formula corrected, see
``docs/interpretations.md``).

State vector
------------
One float64 array of length ``NX = 13``:

=========  =======  =================================  =====
slice      symbol   meaning                            unit
=========  =======  =================================  =====
``R_``     r        position of the CoM, E-frame        m
``V_``     v        velocity of the CoM, E-frame        m/s
``Q_``     q        attitude quaternion, body-to-earth  -
``W_``     w        body angular rate, B-frame          rad/s
=========  =======  =================================  =====

The integer constants below are the only place these offsets are written; kernels use
them as compile-time globals.
"""

from __future__ import annotations

import numpy as np

# Offsets of the four blocks of the state vector.
IR = 0  # position r (E), 3 entries
IV = 3  # velocity v (E), 3 entries
IQ = 6  # quaternion q = [e0, e1, e2, e3], 4 entries
IW = 10  # body rate w (B), 3 entries
NX = 13

R_ = slice(IR, IR + 3)
V_ = slice(IV, IV + 3)
Q_ = slice(IQ, IQ + 4)
W_ = slice(IW, IW + 3)


def make_state(r=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    """Pack position, velocity, quaternion and body rate into one state vector.

    Parameters
    ----------
    r, v : sequence of 3 float
        Position (m) and velocity (m/s) in the E-frame.
    q : sequence of 4 float
        Quaternion, scalar first, body-to-earth; it is normalised here.
    w : sequence of 3 float
        Body angular rate (rad/s) in the B-frame.

    Returns
    -------
    numpy.ndarray
        Float64 array of length ``NX``.
    """
    x = np.zeros(NX)
    x[R_] = r
    x[V_] = v
    qq = np.asarray(q, dtype=float)
    n = np.sqrt(qq @ qq)
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"quaternion {list(q)} has no direction; give a non-zero quaternion")
    x[Q_] = qq / n
    x[W_] = w
    return x
