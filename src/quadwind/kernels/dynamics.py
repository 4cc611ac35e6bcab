"""Equations of motion and the pieces of the fixed-step RK4 integrator (Eqs. 16-21, 38).

``r' = v``; ``m v' = f_g + R (f_p + f_a)``; ``q' = 1/2 q (x) (0, w)``;
``J w' + w x J w = m_p + m_r + m_a`` (Eqs. 16-21), with the relative wind in B
``W = R^T (v_wind - v) + w_turb`` (Eq. 38) driving ``f_a`` and ``m_a`` (Eqs. 14-15, and the
rotors' drag when ``aero.rotor_drag`` is on: :func:`quadwind.kernels.rotors.rotor_drag`; their
translational lift when ``aero.translational_lift`` is nonzero:
:func:`quadwind.kernels.rotors.translational_lift`; ``f_a`` scaled per body axis by
``aero.drag_axes``).
A known injected disturbance adds ``D_inj`` to ``v'`` and ``T_inj`` to ``w'``.  With
``aero.moment_divisor = "mass"`` (Eq. 77 as printed; a hypothesis about the paper's code, not
physics) Eq. 15's ``m_a`` adds ``m_a / m`` to ``w'`` instead of entering ``J w'``.

Within one RK4 step the rotor speeds follow the exact solution of the motor model for the
held command (constant when the time constant is 0), the mean wind is evaluated at each
stage's time and height (by the flight loop, which owns the wind model), and the
turbulence (a sampled random process) is held.  The functions write into caller-owned
buffers so the flight loop allocates nothing per step.
"""

from __future__ import annotations

import math

from numba import njit

from ..state import IQ, IV, IW, NX
from .quat import RTv, cross, qdot, rot
from .rotors import aero_wrench, rotor_drag, rotor_wrench, translational_lift


@njit(cache=True, inline="always")
def injected(dist, t):
    """Injected disturbance ``(D_inj (E), T_inj (B))`` at time ``t``, as 3-tuples."""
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


@njit(cache=True, inline="always")
def relative_wind(x, R, vw, turbB):
    """Eq. (38): ``W = R^T (v_wind - v) + w_turb``, a 3-tuple in B, for mean wind ``vw`` (E)."""
    d = RTv(R, (vw[0] - x[IV], vw[1] - x[IV + 1], vw[2] - x[IV + 2]))
    return (d[0] + turbB[0], d[1] + turbB[1], d[2] + turbB[2])  # Eq. (38)


@njit(cache=True, inline="always")
def rhs_into(x, t, O2, veh, aero, vw, turbB, dist, out):
    """Write ``x'`` (Eqs. 16-21) into ``out`` for squared rotor speeds ``O2``.

    ``vw`` is the mean wind (E) at ``x`` and ``t``; ``turbB`` the turbulence (B).  Returns
    ``(R, W, f_a, m_a)``: the rotation matrix, the relative wind (Eq. 38) and the body's
    aerodynamic force and moment (Eqs. 14-15) it used, so that the log row of the same state
    need not compute them again; ``W``, ``f_a``, ``m_a`` are zeros when ``aero.scale = 0``
    (not computed).
    """
    q = (x[IQ], x[IQ + 1], x[IQ + 2], x[IQ + 3])
    w = (x[IW], x[IW + 1], x[IW + 2])
    R = rot(q)
    f_p, u2 = rotor_wrench(O2, veh.s, veh.spin, veh.kT, veh.kR)  # Eqs. (10)-(13)
    if aero.scale != 0.0:
        Wb = relative_wind(x, R, vw, turbB)
        f_a, m_a = aero_wrench(Wb, aero.rho, aero.C_D, aero.C_M, aero.scale)  # Eqs. (14)-(15)
        if aero.anisotropic:  # anisotropic body drag: Eq. 14 per body axis
            ax = aero.drag_axes
            f_a = (f_a[0] * ax[0], f_a[1] * ax[1], f_a[2] * ax[2])
    else:
        Wb = (0.0, 0.0, 0.0)
        f_a = (0.0, 0.0, 0.0)
        m_a = (0.0, 0.0, 0.0)
    aw = (R, Wb, f_a, m_a)  # before Eq. 77 and the rotors' drag change f_a, m_a
    D, T = injected(dist, t)
    if aero.moment_by_mass:
        # aero.moment_divisor = "mass": Eq. 77's printed bound divides m_a by m, and this is the
        # hypothesis that the paper's simulation did so (not physics): m_a leaves J w' and turns
        # the body at m_a / m, like a known disturbance; the default path is untouched
        im_a = 1.0 / veh.m
        T = (T[0] + m_a[0] * im_a, T[1] + m_a[1] * im_a, T[2] + m_a[2] * im_a)  # Eq. (77)
        m_a = (0.0, 0.0, 0.0)
    if aero.rotor_drag:  # the rotors' H-force and inflow drag, acting at the hubs
        f_r, m_r = rotor_drag(w, relative_wind(x, R, vw, turbB), O2, True, veh.s, aero.kd, aero.kz)
        f_a = (f_a[0] + f_r[0], f_a[1] + f_r[1], f_a[2] + f_r[2])
        m_a = (m_a[0] + m_r[0], m_a[1] + m_r[1], m_a[2] + m_r[2])
    if aero.lift:  # the rotors' translational lift, acting at the hubs
        f_l, m_l = translational_lift(w, relative_wind(x, R, vw, turbB), veh.s, aero.kh)
        f_a = (f_a[0] + f_l[0], f_a[1] + f_l[1], f_a[2] + f_l[2])
        m_a = (m_a[0] + m_l[0], m_a[1] + m_l[1], m_a[2] + m_l[2])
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
    qd = qdot(q, w)  # Eq. (18)
    out[IQ] = qd[0]
    out[IQ + 1] = qd[1]
    out[IQ + 2] = qd[2]
    out[IQ + 3] = qd[3]
    J = veh.J
    gyro = cross(w, (J[0] * w[0], J[1] * w[1], J[2] * w[2]))
    Ji = veh.Jinv
    out[IW] = (u2[0] + m_a[0] - gyro[0]) * Ji[0] + T[0]  # Eqs. (19)-(21)
    out[IW + 1] = (u2[1] + m_a[1] - gyro[1]) * Ji[1] + T[1]
    out[IW + 2] = (u2[2] + m_a[2] - gyro[2]) * Ji[2] + T[2]
    return aw


@njit(cache=True)
def rhs_at(x, t, O2, veh, aero, vw, turbB, dist, out):
    """:func:`rhs_into` compiled and cached on its own (once per vehicle shape), called: for the
    loop's one evaluation before its first step, which needs no copy of its code inlined."""
    return rhs_into(x, t, O2, veh, aero, vw, turbB, dist, out)


@njit(cache=True, inline="always")
def stage_into(x, h, k, out):
    """``out = x + h k``: the state at which the next RK4 stage is evaluated."""
    for i in range(NX):
        out[i] = x[i] + h * k[i]


@njit(cache=True, inline="always")
def rk4_finish(x, dt, k1, k2, k3, k4, out):
    """``out = x + dt/6 (k1 + 2 k2 + 2 k3 + k4)``, ``q`` renormalised; True if finite."""
    c = dt / 6.0
    for i in range(NX):
        out[i] = x[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = math.sqrt(out[IQ] ** 2 + out[IQ + 1] ** 2 + out[IQ + 2] ** 2 + out[IQ + 3] ** 2)
    for i in range(4):
        out[IQ + i] /= n
    for i in range(NX):
        if not math.isfinite(out[i]):
            return False
    return True


@njit(cache=True, inline="always")
def motor_sq_into(Om0, Omc, h, tau, out, n=None):
    """Squared rotor speeds ``h`` seconds into a step, from ``Om0`` towards the held ``Omc``.

    Exact solution of ``tau Omega' = Omega_c - Omega`` for a held command; ``tau = 0`` is an
    ideal motor.  ``n`` is the rotor count (default ``len(out)``): the flight loop passes the
    length of the vehicle's tuples, a compile-time constant, so that the loop unrolls.
    """
    nr = len(out) if n is None else n
    if tau > 0.0:
        e = math.exp(-h / tau)
        for i in range(nr):
            o = Omc[i] + (Om0[i] - Omc[i]) * e
            out[i] = o * o
    else:
        for i in range(nr):
            out[i] = Omc[i] * Omc[i]


@njit(cache=True, inline="always")
def motor_advance(Om, Omc, dt, tau, n=None):
    """Rotor speeds at the end of a step, in place (the exact lag of :func:`motor_sq_into`)."""
    nr = len(Om) if n is None else n
    if tau > 0.0:
        e = math.exp(-dt / tau)
        for i in range(nr):
            Om[i] = Omc[i] + (Om[i] - Omc[i]) * e
    else:
        for i in range(nr):
            Om[i] = Omc[i]
