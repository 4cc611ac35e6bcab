"""The opening every controller law shares: the tracking errors and the attitude of ``x``.

Written once so that a law reads the state by the offsets of :mod:`quadwind.state`, not
by numbers, and so that a plug-in controller can open the same way.
"""

from __future__ import annotations

from numba import njit

from ..state import IQ, IR, IV, IW


@njit(cache=True, inline="always")
def opening(x, rd):
    """``(r_e, v_e, q, w)`` of state ``x`` against the desired ``rd``, as tuples.

    ``r_e = r - r_d`` (Eq. 24) and ``v_e = v - r_d'`` (Eq. 25) in E; ``q`` the attitude
    quaternion (scalar first, body to earth) and ``w`` the body rate (B) of ``x``.  ``rd`` is
    the trajectory's tuple ``(r_d, r_d', r_d'', ...)``.
    """
    re = (x[IR] - rd[0][0], x[IR + 1] - rd[0][1], x[IR + 2] - rd[0][2])  # Eq. (24)
    ve = (x[IV] - rd[1][0], x[IV + 1] - rd[1][1], x[IV + 2] - rd[1][2])  # Eq. (25)
    q = (x[IQ], x[IQ + 1], x[IQ + 2], x[IQ + 3])
    w = (x[IW], x[IW + 1], x[IW + 2])
    return re, ve, q, w
