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


@njit(cache=True)
def _dcos(k, w, t):
    """k-th time derivative of ``cos(w t)``."""
    return w**k * math.cos(w * t + 0.5 * k * math.pi)


@njit(cache=True)
def _dsin(k, w, t):
    """k-th time derivative of ``sin(w t)``."""
    return w**k * math.sin(w * t + 0.5 * k * math.pi)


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
    rd = np.zeros((5, 3))
    psi = np.zeros(3)
    p = traj.p
    if traj.kind == TRAJ_CIRCLE:
        R, zd, w, psi0, cx, cy = p[0], p[1], p[2], p[3], p[4], p[5]
        for k in range(5):
            rd[k, 0] = R * _dcos(k, w, t)  # Eq. (79)
            rd[k, 1] = R * _dsin(k, w, t)
        rd[0, 0] += cx
        rd[0, 1] += cy
        rd[0, 2] = zd
        psi[0] = w * t + psi0  # Eq. (80)
        psi[1] = w
    elif traj.kind == TRAJ_FIGURE8:
        R, zd, w, psi0, cx, cy = p[0], p[1], p[2], p[3], p[4], p[5]
        for k in range(5):
            rd[k, 0] = R * _dsin(k, w, t)
            rd[k, 1] = 0.5 * R * _dsin(k, 2.0 * w, t)
        rd[0, 0] += cx
        rd[0, 1] += cy
        rd[0, 2] = zd
        psi[0] = psi0
    else:  # TRAJ_HOVER
        rd[0, 0] = p[0]
        rd[0, 1] = p[1]
        rd[0, 2] = p[2]
        psi[0] = p[3]
    return rd, psi
