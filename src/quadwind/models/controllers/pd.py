"""The paper's PD baseline (Eqs. 62-63, Table 2).

``u1 = m (-Kp_p r_e - Kd_p v_e)`` (an E-frame force; gravity is added by the desired-attitude
construction, Eq. 52) and ``u2 = J (-Kp_a sgn(p0) p - Kd_a w_e)``, with the same desired
attitude, thrust and ``w_d`` options as the RSMC.  As printed it has no feed-forward of
``r_d''``; ``docs/interpretations.md`` (PD baseline) and ``docs/controllers.md`` derive
when it is stable: at hover, ``s^4 + 5 s^3 + 5 s^2 + 40 s + 10`` (unstable) when ``w_d``
ignores the feedback (``controller.w_d = feedforward | zero``) and
``s^4 + 5 s^3 + 45 s^2 + 50 s + 10`` (stable) when ``w_d`` is the rate of the actual
``q_d`` (``numerical``).  The ``[controller]`` force limits apply (off by default).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from ...kernels.attitude import (
    NUMERICAL_MEMORY,
    CommandOptions,
    attitude_command_opt,
    attitude_error,
    sgn0,
)
from ...kernels.tracking import opening
from ...schema import gain
from .. import Controller, register
from ._paper import gains, options


@dataclass(frozen=True)
class PDGains:
    Kp_p: tuple = gain(2.0, "position proportional gain (Table 2)")
    Kd_p: tuple = gain(8.0, "position derivative gain (Table 2)")
    Kp_a: tuple = gain(10.0, "attitude proportional gain (Table 2)")
    Kd_a: tuple = gain(5.0, "attitude derivative gain (Table 2)")


class PDParams(NamedTuple):
    cmd: CommandOptions  # thrust, w_d and its filter, force limits ([controller])
    switch: int  # unused by PD (kept so both laws read the same options)
    boundary: float
    Kp_p: tuple
    Kd_p: tuple
    Kp_a: tuple
    Kd_a: tuple


class PDState(NamedTuple):
    """Everything the law computes at one call (for tests and diagnostics)."""

    U1: float
    u2: tuple
    qd: tuple
    wd: tuple
    wdd: tuple
    u1: tuple  # commanded E-frame force, gravity excluded, N
    f: tuple  # thrust vector u1 - f_g after the [controller] force limits, E, N
    mem: tuple


def build(ctx, section) -> PDParams:
    return PDParams(**options(ctx.config), **gains(section))


# compiled and cached on its own, not inlined into the law at numba's level: the copy of its
# code cost 2 s of every compile of the law, and LLVM inlines the one call all the same
# (bench/compare.py: the same steps per second)
@njit(cache=True)
def law_state(p, veh, t, x, rd, psi, mem):
    """The PD at state ``x`` and time ``t``: a :class:`PDState`."""
    m = veh.m
    J = veh.J
    re, ve, q, w = opening(x, rd)  # Eqs. (24)-(25)
    kp = p.Kp_p
    kv = p.Kd_p
    u1 = (  # Eq. (62)
        m * (-kp[0] * re[0] - kv[0] * ve[0]),
        m * (-kp[1] * re[1] - kv[1] * ve[1]),
        m * (-kp[2] * re[2] - kv[2] * ve[2]),
    )
    qd, U1, wd, wdd, mem, f = attitude_command_opt(u1, x, t, m, veh.g, rd, psi, p.cmd, mem)
    p0, pv, _Re, Rwd = attitude_error(qd, q, wd)
    we = (w[0] - Rwd[0], w[1] - Rwd[1], w[2] - Rwd[2])  # Eq. (34)
    sp0 = sgn0(p0)
    kp = p.Kp_a
    kv = p.Kd_a
    u2 = (  # Eq. (63)
        J[0] * (-kp[0] * sp0 * pv[0] - kv[0] * we[0]),
        J[1] * (-kp[1] * sp0 * pv[1] - kv[1] * we[1]),
        J[2] * (-kp[2] * sp0 * pv[2] - kv[2] * we[2]),
    )
    return PDState(U1, u2, qd, wd, wdd, u1, f, mem)


@njit(cache=True)
def law(p, veh, t, x, rd, psi, mem):
    """The :class:`quadwind.models.Controller` law of the PD."""
    s = law_state(p, veh, t, x, rd, psi, mem)
    return s.U1, s.u2, s.qd, s.mem, ()


MODEL = register(
    Controller(
        name="pd",
        law=law,
        build=build,
        section=PDGains,
        memory=NUMERICAL_MEMORY,
        # bounds for a gain search: a key is a field of [pd], one value for all three axes
        tune={
            "Kp_p": (0.05, 10.0, "log"),
            "Kd_p": (0.1, 20.0, "log"),
            "Kp_a": (1.0, 2000.0, "log"),
            "Kd_a": (0.5, 100.0, "log"),
        },
        doc="the paper's PD baseline (Eqs. 62-63, Table 2)",
    )
)
