"""``pd-ff``: the paper's PD completed the way a practitioner flies it.

Conventions: E z up (gravity ``-m g e3``), ``q`` scalar-first Hamilton body-to-earth,
``R = R(q)``, body rate ``w`` in B, ``e3 = [0, 0, 1]``.

Position (the paper's Eq. 62 plus the feed-forward of ``r_d''``)::

    a_c = r_d'' - Kp r_e - Kd v_e                      r_e = r - r_d, v_e = v - r_d'
    F   = limit(m (a_c + g e3))                        thrust vector, E (tilt cap, min f_z)
    U1  = max(F . R e3, 0)                             thrust projected on the body z axis

Attitude: ``q_d`` is the paper's yaw-then-minimal-tilt attitude of ``F`` and ``psi_d``
(Eqs. 29-31, :func:`quadwind.kernels.attitude.desired_attitude`), ``q_e = q_d* (x) q =
[p0, p]``, ``R_e = R(q_e)``, ``w_e = w - R_e^T w_d`` (Eqs. 32-34), and::

    u2 = J (-Kpa sgn(p0) p - Kda w_e + R_e^T w_d' - w_e x R_e^T w_d) + w x J w

which makes ``w_e' = -Kpa sgn(p0) p - Kda w_e`` exact when ``w_d`` is the rate of ``q_d``.
``w_d, w_d'`` (``[pd-ff] w_d``): ``command`` (default) the rates of the attitude of the
commanded ``F`` with the path's ``F' = m r_d'''``, ``F'' = m r_d''''``; ``path`` the
rates of the path's feed-forward attitude.  Both are exact on the path.

Gain rule (per axis): pick a position bandwidth ``wp``, damping ``zp``, an attitude
bandwidth ``wa >= 5 wp`` and damping ``za``; then ``Kp = wp^2``, ``Kd = 2 zp wp``,
``Kpa = 2 wa^2``, ``Kda = 2 za wa`` (the factor 2 because ``p ~ theta/2``), so that near
zero error ``e'' + 2 zp wp e' + wp^2 e = 0`` and ``theta'' + 2 za wa theta' + wa^2 theta
= 0``.  Defaults (paper vehicle, :func:`rule`): ``wp = 1``, ``zp = 1``, ``wa = 6``,
``za = 1`` rad/s.

What is exact: started on the path's feed-forward state with aero off, every feedback
term is zero and the law reproduces the path (tests/test_baselines.py, < 1e-6 m over 60 s);
the vertical channel at hover obeys ``e_z'' + Kd e_z' + Kp e_z = 0`` exactly.
The tilt cap and minimum vertical thrust are the law's own (``[pd-ff]``), combined with
the ``[controller]`` safeguards (the stricter of the two applies).  The paper's reading
options (``controller.thrust``, ``w_d``, ``switch``) do not apply to this law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from ...kernels.attitude import (
    RATES_COMMAND,
    RATES_PATH,
    desired_attitude,
    force_limits,
    limit_force,
    thrust_rates,
    tilt_angle,
    tracking_acceleration,
    yaw_quat,
)
from ...kernels.quat import cross, rot
from ...kernels.tracking import opening
from ...schema import gain, param
from .. import Controller, axis_gains, register

RATES = {"command": RATES_COMMAND, "path": RATES_PATH}


def rule(wp: float = 1.0, zp: float = 1.0, wa: float = 6.0, za: float = 1.0) -> dict:
    """The gains of the stated rule from bandwidths (rad/s) and damping ratios."""
    return {"Kp": wp * wp, "Kd": 2.0 * zp * wp, "Kpa": 2.0 * wa * wa, "Kda": 2.0 * za * wa}


_R = rule()


def valid_tilt(v):
    """Check of a tilt cap in deg: (0, 180], 180 = no limit."""
    return None if 0.0 < v <= 180.0 else "must be > 0 and <= 180 (180 = no limit)"


def valid_fz(v):
    """Check of a minimum vertical thrust in m g: a number below inf (-inf = off)."""
    if not (v == v and v < math.inf):
        return "must be a number below inf (-inf = off)"
    return None if v <= 1.0 else "must be <= 1 (above 1 m g the vehicle could never descend)"


@dataclass(frozen=True)
class PDFFGains:
    """The ``[pd-ff]`` section (defaults: the rule with wp = 1, zp = 1, wa = 6, za = 1)."""

    Kp: tuple = gain(_R["Kp"], "position stiffness Kp = wp^2, 1/s^2")
    Kd: tuple = gain(_R["Kd"], "position damping Kd = 2 zp wp, 1/s")
    Kpa: tuple = gain(_R["Kpa"], "attitude stiffness Kpa = 2 wa^2, 1/s^2 (p ~ theta/2)")
    Kda: tuple = gain(_R["Kda"], "attitude damping Kda = 2 za wa, 1/s")
    max_tilt_deg: float = param(
        60.0, check=valid_tilt, doc="the law's cap on the thrust vector's tilt from E z, deg"
    )
    min_vertical_thrust: float = param(
        0.1, check=valid_fz, doc="the law's lower bound on the thrust's vertical part, m g"
    )
    w_d: str = param(
        "command",
        "str",
        choices=tuple(RATES),
        doc="w_d, w_d' of the commanded attitude (path derivatives) or of the path's",
    )


class PDFFParams(NamedTuple):
    Kp: tuple
    Kd: tuple
    Kpa: tuple
    Kda: tuple
    tilt_tan: float  # kernels.attitude.limit_force: the stricter of [pd-ff] and [controller]
    tilt_cot: float
    fz_min: float  # fraction of m g
    rates: int  # kernels.attitude.RATES_*


class PDFFState(NamedTuple):
    """Everything the law computes at one call (for tests and diagnostics)."""

    U1: float
    u2: tuple
    qd: tuple
    wd: tuple
    wdd: tuple
    ac: tuple  # commanded acceleration, E, m/s^2
    f: tuple  # thrust vector after the limits, E, N


def limits(section, config) -> tuple:
    """``(tilt_tan, tilt_cot, fz_min)``: the stricter of a section's and ``[controller]``'s."""
    c = config.controller
    tilt = min(float(section.max_tilt_deg), float(c.max_tilt_deg))
    fz = max(float(section.min_vertical_thrust), float(c.min_vertical_thrust))
    return force_limits(tilt, fz)


def build(ctx, section) -> PDFFParams:
    tan_, cot_, fz = limits(section, ctx.config)
    g = axis_gains(section, ("Kp", "Kd", "Kpa", "Kda"))
    return PDFFParams(**g, tilt_tan=tan_, tilt_cot=cot_, fz_min=fz, rates=RATES[section.w_d])


# compiled and cached on its own, not inlined into the law at numba's level: the copy of its
# code cost 2 s of every compile of the law, and LLVM inlines the one call all the same
# (bench/compare.py: the same steps per second)
@njit(cache=True)
def law_state(p, veh, t, x, rd, psi, mem):
    """The pd-ff law at state ``x`` and time ``t``: a :class:`PDFFState`."""
    m = veh.m
    g = veh.g
    J = veh.J
    re, ve, q, w = opening(x, rd)  # Eqs. (24)-(25)
    kp = p.Kp
    kd = p.Kd
    ac = (
        rd[2][0] - kp[0] * re[0] - kd[0] * ve[0],
        rd[2][1] - kp[1] * re[1] - kd[1] * ve[1],
        rd[2][2] - kp[2] * re[2] - kd[2] * ve[2],
    )
    F = limit_force(
        (m * ac[0], m * ac[1], m * (ac[2] + g)), p.tilt_tan, p.tilt_cot, p.fz_min * m * g
    )
    c = math.cos(psi[0])
    s = math.sin(psi[0])
    iq = yaw_quat(psi[0])
    qd, _U = desired_attitude(F, c, s, iq)  # Eqs. (29)-(31)
    wd, wdd = thrust_rates(F, rd, psi, m, g, c, s, iq, p.rates)
    R = rot(q)
    U1 = F[0] * R[2] + F[1] * R[5] + F[2] * R[8]  # F . (R e3)
    if U1 < 0.0:
        U1 = 0.0
    al, _p0, _pv, _we = tracking_acceleration(qd, q, w, wd, wdd, p.Kpa, p.Kda)
    gyro = cross(w, (J[0] * w[0], J[1] * w[1], J[2] * w[2]))
    u2 = (J[0] * al[0] + gyro[0], J[1] * al[1] + gyro[1], J[2] * al[2] + gyro[2])
    return PDFFState(U1, u2, qd, wd, wdd, ac, F)


@njit(cache=True)
def law(p, veh, t, x, rd, psi, mem):
    """The :class:`quadwind.models.Controller` law of pd-ff."""
    s = law_state(p, veh, t, x, rd, psi, mem)
    return s.U1, s.u2, s.qd, mem, (s.ac[0], s.ac[1], s.ac[2], tilt_angle(s.f))


#: bounds for a gain search: a key is a field of [pd-ff], one value for all three axes
TUNE = {
    "Kp": (0.04, 9.0, "log"),
    "Kd": (0.2, 12.0, "log"),
    "Kpa": (8.0, 1800.0, "log"),
    "Kda": (2.0, 120.0, "log"),
    "max_tilt_deg": (15.0, 80.0, "linear"),
}

MODEL = register(
    Controller(
        name="pd-ff",
        law=law,
        build=build,
        section=PDFFGains,
        tune=TUNE,
        columns=(
            ("acc_cmd_x", "m/s^2", "commanded acceleration a_c = r_d'' - Kp r_e - Kd v_e, x"),
            ("acc_cmd_y", "m/s^2", "a_c y"),
            ("acc_cmd_z", "m/s^2", "a_c z"),
            ("tilt_cmd", "rad", "tilt of the commanded thrust vector from E z, after the limits"),
        ),
        doc="PD + feed-forward r_d'', thrust on body z, tilt limit (gain rule wp, wa)",
    )
)
