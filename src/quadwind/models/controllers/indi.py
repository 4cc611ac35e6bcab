"""``indi``: incremental nonlinear dynamic inversion, outer (acceleration) and inner loop.

After Smeur, Chu and de Croon (JGCD 2016, inner loop), Smeur, de Croon and Chu (CEP 2018,
outer loop) and Tal and Karaman (TCST 2021).  Conventions: E z up (gravity ``-m g e3``),
``q`` scalar-first Hamilton body-to-earth, ``R = R(q)``, body rate ``w`` in B.

Measurements at a controller call (``acc = ((v')_E, (w')_B)`` of RK4's last stage of the
previous step, ``Om`` the actual rotor speeds, the controller's model ``kT, kR, s_i``)::

    s   = v' + g e3                      specific force, E (what an accelerometer gives, in E)
    tau = kT sum Om_i^2  R e3            thrust vector of the measured rotor speeds, E
    al  = w'                             angular acceleration, B
    u2m = A_{2:4} Om^2                   rotor moment of the measured rotor speeds, B (Eq. 51)

All twelve channels go through the SAME filter (:func:`filter_coefficients`: second-order
low-pass, cut-off ``filter_hz``, damping ``filter_damping``, bilinear with pre-warping at
the controller rate) to ``s_f, tau_f, al_f, u2_f``.  Because the filter is linear and
shared, ``D_hat = s_f - tau_f / m = LPF(D)`` and ``T_hat = al_f - J^-1 u2_f =
LPF(T - J^-1 w x J w)`` sample by sample (``D``, ``T`` every force and moment other than
gravity and the rotors': aerodynamics, injected disturbances): the filter's delay cancels
and the command's own history never enters the estimates.

Outer loop (increment on the filtered thrust)::

    a_ref = r_d'' - Kp r_e - Kd v_e
    F     = limit(tau_f + m (a_ref - (s_f - g e3)))   = limit(m (a_ref + g e3) - m D_hat)
    U1    = max(F . R e3, 0)

Inner loop (increment on the filtered moment), with ``q_d``, ``w_d`` as in ``pd-ff``::

    al_ref = -Kpa sgn(p0) p - Kda w_e + R_e^T w_d' - w_e x R_e^T w_d
    u2     = u2_f + J (al_ref - al_f)                 = J (al_ref - T_hat)

With an exact model the closed loop is ``pd-ff``'s error dynamics driven by ``(1 - LPF) D``
and ``(1 - LPF) T``: a constant disturbance leaves no steady error (where ``se3`` and
``pd-ff`` keep ``D / Kp``), for any cut-off.  The cut-off sets how fast a changing
disturbance is rejected; docs/controllers.md has the measured sweep.  Gains, the tilt
limit and ``w_d`` as in ``pd-ff`` (same rule, same defaults).  The first call starts the
filter at the steady state of the first measurement, so the first command is ``pd-ff``'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from ...kernels.attitude import (
    desired_attitude,
    limit_force,
    thrust_rates,
    tilt_angle,
    tracking_acceleration,
    yaw_quat,
)
from ...kernels.quat import rot
from ...kernels.rotors import allocate_into
from ...kernels.tracking import opening
from ...schema import ConfigError, param, posfinite
from .. import Controller, axis_gains, register
from .pd_ff import RATES, PDFFGains, limits
from .pd_ff import TUNE as PDFF_TUNE

#: Memory: the call count, then (z1, z2) of the filter for s (3), tau (3), al (3), u2m (3).
MEMORY = (0.0,) * 25


@dataclass(frozen=True)
class INDIGains(PDFFGains):
    """The ``[indi]`` section: ``[pd-ff]``'s gains and limits, plus the measurement filter."""

    filter_hz: float = param(
        10.0, check=posfinite, doc="cut-off of the measurement filter (all channels), Hz"
    )
    filter_damping: float = param(
        1.0 / math.sqrt(2.0), check=posfinite, doc="damping of that filter (0.707 = Butterworth)"
    )


class INDIParams(NamedTuple):
    Kp: tuple
    Kd: tuple
    Kpa: tuple
    Kda: tuple
    tilt_tan: float  # kernels.attitude.limit_force: the stricter of [indi] and [controller]
    tilt_cot: float
    fz_min: float  # fraction of m g
    rates: int  # kernels.attitude.RATES_*
    cf: tuple  # filter (b0, b1, b2, a1, a2), direct form II transposed


def filter_coefficients(fc: float, zeta: float, h: float) -> tuple:
    """``(b0, b1, b2, a1, a2)`` of ``H(s) = w^2 / (s^2 + 2 zeta w s + w^2)`` at sample time ``h``.

    Bilinear transform pre-warped at the cut-off ``fc`` (Hz): ``K = tan(pi fc h)``,
    ``c = 1 / (1 + 2 zeta K + K^2)``, ``b0 = K^2 c``, ``b1 = 2 b0``, ``b2 = b0``,
    ``a1 = 2 (K^2 - 1) c``, ``a2 = (1 - 2 zeta K + K^2) c``.  DC gain 1; ``zeta = 1/sqrt 2``
    is the Butterworth filter with ``|H| = 1/sqrt 2`` at ``fc``.
    """
    K = math.tan(math.pi * fc * h)
    c = 1.0 / (1.0 + 2.0 * zeta * K + K * K)
    b0 = K * K * c
    return (b0, 2.0 * b0, b0, 2.0 * (K * K - 1.0) * c, (1.0 - 2.0 * zeta * K + K * K) * c)


def controller_period(config) -> float:
    """The time between controller calls, s (``simulation.dt`` times the hold)."""
    dt = config.simulation.dt
    rate = config.controller.rate
    hold = max(1, int(round(1.0 / (rate * dt)))) if rate > 0 else 1
    return hold * dt


def build(ctx, section) -> INDIParams:
    h = controller_period(ctx.config)
    if section.filter_hz > 0.4 / h:
        raise ConfigError(
            f"indi.filter_hz = {section.filter_hz}: too close to the controller's Nyquist "
            f"frequency {0.5 / h:g} Hz; must be <= {0.4 / h:g} Hz"
        )
    tan_, cot_, fz = limits(section, ctx.config)
    g = axis_gains(section, ("Kp", "Kd", "Kpa", "Kda"))
    cf = filter_coefficients(section.filter_hz, section.filter_damping, h)
    return INDIParams(**g, tilt_tan=tan_, tilt_cot=cot_, fz_min=fz, rates=RATES[section.w_d], cf=cf)


@njit(cache=True, inline="always")
def _lowpass3(u, mem, o, cf):
    """One filter step of three channels whose states are ``mem[o : o + 6]`` as (z1, z2)."""
    b0, b1, b2, a1, a2 = cf
    y0 = b0 * u[0] + mem[o]
    y1 = b0 * u[1] + mem[o + 2]
    y2 = b0 * u[2] + mem[o + 4]
    z = (
        b1 * u[0] - a1 * y0 + mem[o + 1],
        b2 * u[0] - a2 * y0,
        b1 * u[1] - a1 * y1 + mem[o + 3],
        b2 * u[1] - a2 * y1,
        b1 * u[2] - a1 * y2 + mem[o + 5],
        b2 * u[2] - a2 * y2,
    )
    return (y0, y1, y2), z


@njit(cache=True, inline="always")
def _rest3(u, cf):
    """The filter states at rest on the input ``u`` (output ``u``: DC gain 1)."""
    b0, _b1, b2, _a1, a2 = cf
    c1 = 1.0 - b0
    c2 = b2 - a2
    return (c1 * u[0], c2 * u[0], c1 * u[1], c2 * u[1], c1 * u[2], c2 * u[2])


class INDIState(NamedTuple):
    """Everything the law computes at one call (for tests and diagnostics)."""

    U1: float
    u2: tuple
    qd: tuple
    wd: tuple
    wdd: tuple
    f: tuple  # thrust vector after the limits, E, N
    D_hat: tuple  # s_f - tau_f / m, E, m/s^2
    T_hat: tuple  # al_f - J^-1 u2_f, B, rad/s^2
    mem: tuple


@njit(cache=True, inline="always")
def indi_law(p, veh, t, x, Om, acc, rd, psi, mem):
    """The INDI law at state ``x``, measurements ``Om``, ``acc``: an :class:`INDIState`."""
    m = veh.m
    g = veh.g
    J = veh.J
    re, ve, q, w = opening(x, rd)  # Eqs. (24)-(25)
    R = rot(q)
    # measurements: specific force, rotor wrench of the actual speeds (Eqs. 10-13), w'
    s_m = (acc[0][0], acc[0][1], acc[0][2] + g)
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(Om.shape[0]):
        o2 = Om[i] * Om[i]
        fi = veh.kT * o2  # Eq. (12)
        fz += fi
        mx += veh.s[i][1] * fi  # Eq. (11)
        my -= veh.s[i][0] * fi
        mz += veh.spin[i] * veh.kR * o2  # Eq. (13)
    tau_m = (fz * R[2], fz * R[5], fz * R[8])
    u2_m = (mx, my, mz)
    al_m = acc[1]
    cf = p.cf
    if mem[0] < 1.0:  # first call: the filter at rest on the first measurement
        s_f, tau_f, al_f, u2_f = s_m, tau_m, al_m, u2_m
        zs = _rest3(s_m, cf)
        zt = _rest3(tau_m, cf)
        za = _rest3(al_m, cf)
        zu = _rest3(u2_m, cf)
    else:
        s_f, zs = _lowpass3(s_m, mem, 1, cf)
        tau_f, zt = _lowpass3(tau_m, mem, 7, cf)
        al_f, za = _lowpass3(al_m, mem, 13, cf)
        u2_f, zu = _lowpass3(u2_m, mem, 19, cf)
    mem = (mem[0] + 1.0,) + zs + zt + za + zu
    im = 1.0 / m
    D_hat = (s_f[0] - tau_f[0] * im, s_f[1] - tau_f[1] * im, s_f[2] - tau_f[2] * im)
    T_hat = (al_f[0] - u2_f[0] / J[0], al_f[1] - u2_f[1] / J[1], al_f[2] - u2_f[2] / J[2])
    # outer loop: the thrust increment that turns the filtered acceleration into a_ref
    kp = p.Kp
    kd = p.Kd
    F = (
        tau_f[0] + m * (rd[2][0] - kp[0] * re[0] - kd[0] * ve[0] - s_f[0]),
        tau_f[1] + m * (rd[2][1] - kp[1] * re[1] - kd[1] * ve[1] - s_f[1]),
        tau_f[2] + m * (rd[2][2] - kp[2] * re[2] - kd[2] * ve[2] - (s_f[2] - g)),
    )
    F = limit_force(F, p.tilt_tan, p.tilt_cot, p.fz_min * m * g)
    c = math.cos(psi[0])
    s = math.sin(psi[0])
    iq = yaw_quat(psi[0])
    qd, _U = desired_attitude(F, c, s, iq)  # Eqs. (29)-(31)
    wd, wdd = thrust_rates(F, rd, psi, m, g, c, s, iq, p.rates)
    U1 = F[0] * R[2] + F[1] * R[5] + F[2] * R[8]  # F . (R e3)
    if U1 < 0.0:
        U1 = 0.0
    # inner loop: the moment increment that turns the filtered w' into al_ref
    al, _p0, _pv, _we = tracking_acceleration(qd, q, w, wd, wdd, p.Kpa, p.Kda)
    u2 = (
        u2_f[0] + J[0] * (al[0] - al_f[0]),
        u2_f[1] + J[1] * (al[1] - al_f[1]),
        u2_f[2] + J[2] * (al[2] - al_f[2]),
    )
    return INDIState(U1, u2, qd, wd, wdd, F, D_hat, T_hat, mem)


@njit(cache=True)
def step(p, veh, t, x, Om, acc, rd, psi, mem, Omc):
    """The :class:`quadwind.models.Controller` step of INDI."""
    s = indi_law(p, veh, t, x, Om, acc, rd, psi, mem)
    allocate_into(s.U1, s.u2, veh.Ainv, veh.max_rotor_speed, Omc)  # Eq. (53)
    d = s.D_hat
    T = s.T_hat
    return s.U1, s.u2, s.qd, s.mem, (d[0], d[1], d[2], T[0], T[1], T[2], tilt_angle(s.f))


MODEL = register(
    Controller(
        name="indi",
        step=step,
        build=build,
        section=INDIGains,
        memory=MEMORY,
        # pd-ff's gain bounds (the same gains), and the filter's cut-off
        tune={**PDFF_TUNE, "filter_hz": (1.0, 50.0, "log")},
        columns=(
            ("D_hat_x", "m/s^2", "INDI force-disturbance estimate s_f - tau_f / m, E x"),
            ("D_hat_y", "m/s^2", "D_hat y"),
            ("D_hat_z", "m/s^2", "D_hat z"),
            ("T_hat_x", "rad/s^2", "INDI moment-disturbance estimate al_f - u2_f / J, B x"),
            ("T_hat_y", "rad/s^2", "T_hat y"),
            ("T_hat_z", "rad/s^2", "T_hat z"),
            ("tilt_cmd", "rad", "tilt of the commanded thrust vector from E z, after the limits"),
        ),
        doc="incremental NDI: filtered specific force, w' and rotor wrench (one filter)",
    )
)
