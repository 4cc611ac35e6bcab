"""Desired paths with analytic derivatives (Eqs. 79-80 and two more).

Every path returns ``r_d`` and its first four time derivatives (the fourth is needed for
the analytic feed-forward ``w_d'``) and the heading ``psi_d`` with two derivatives.

Codes and parameter vectors ``p``:

``TRAJ_CIRCLE``   ``p = [R, z_d, omega0, psi0, cx, cy]``:
    ``r_d = [cx + R cos(omega0 t), cy + R sin(omega0 t), z_d]`` (Eq. 79),
    ``psi_d = omega0 t + psi0`` (Eq. 80; the paper has ``psi0 = pi/2``).
``TRAJ_HOVER``    ``p = [x, y, z, psi]``: a fixed point and heading.
``TRAJ_FIGURE8``  ``p = [R, z_d, omega0, psi0, cx, cy]``: Gerono lemniscate
    ``[cx + R sin(omega0 t), cy + (R/2) sin(2 omega0 t), z_d]`` at constant heading ``psi0``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..codes import TRAJ_CIRCLE, TRAJ_FIGURE8


@njit(cache=True, inline="always")
def _desired(traj, t):
    """Tuple form of :func:`desired`: ``((r_d, r_d', ..., r_d''''), (psi, psi', psi''))``."""
    p = traj.p
    if traj.kind == TRAJ_CIRCLE:
        R, zd, w, psi0, cx, cy = p[0], p[1], p[2], p[3], p[4], p[5]
        c = R * math.cos(w * t)  # Eq. (79)
        s = R * math.sin(w * t)
        w2 = w * w
        # d^k/dt^k cos(w t) = w^k cos(w t + k pi/2)
        rd = (
            (cx + c, cy + s, zd),
            (-w * s, w * c, 0.0),
            (-w2 * c, -w2 * s, 0.0),
            (w2 * w * s, -w2 * w * c, 0.0),
            (w2 * w2 * c, w2 * w2 * s, 0.0),
        )
        return rd, (w * t + psi0, w, 0.0)  # Eq. (80)
    if traj.kind == TRAJ_FIGURE8:
        R, zd, w, psi0, cx, cy = p[0], p[1], p[2], p[3], p[4], p[5]
        s1 = R * math.sin(w * t)
        c1 = R * math.cos(w * t)
        s2 = 0.5 * R * math.sin(2.0 * w * t)
        c2 = 0.5 * R * math.cos(2.0 * w * t)
        v = 2.0 * w
        rd = (
            (cx + s1, cy + s2, zd),
            (w * c1, v * c2, 0.0),
            (-w * w * s1, -v * v * s2, 0.0),
            (-(w**3) * c1, -(v**3) * c2, 0.0),
            (w**4 * s1, v**4 * s2, 0.0),
        )
        return rd, (psi0, 0.0, 0.0)
    # TRAJ_HOVER
    z3 = (0.0, 0.0, 0.0)
    return ((p[0], p[1], p[2]), z3, z3, z3, z3), (p[3], 0.0, 0.0)


@njit(cache=True)
def desired(traj, t):
    """Desired path at time ``t``.

    Returns
    -------
    rd : ndarray (5, 3)
        ``rd[k]`` is the k-th time derivative of ``r_d`` (E-frame), k = 0..4.
    psi : ndarray (3,)
        ``psi_d``, ``psi_d'``, ``psi_d''``.
    """
    r, ps = _desired(traj, t)
    rd = np.empty((5, 3))
    for k in range(5):
        for i in range(3):
            rd[k, i] = r[k][i]
    psi = np.empty(3)
    for i in range(3):
        psi[i] = ps[i]
    return rd, psi
