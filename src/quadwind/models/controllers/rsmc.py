"""The paper's quaternion robust sliding-mode controller (Eqs. 64-78, Table 3).

Position (Eqs. 64-70): ``xi = v_e + Lp r_e``,
``u1 = m (r_d'' - Lp v_e - Keta_p s(xi) - Ksig_p xi - Kdel_p s(xi))``.

Attitude (Eqs. 72-78, exact form as corrected in docs/interpretations.md):
``zeta = w_e + La sgn(p0) p``,
``u2 = J [-Keta_a s(zeta) - Ksig_a zeta - Kdel_a s(zeta) - La/2 sgn(p0) (p0 I + [p]x) w_e
+ R_e^T w_d' - w_e x (R_e^T w_d)] + w x J w``, which makes
``zeta' = -Keta_a s(zeta) - Ksig_a zeta - Kdel_a s(zeta) + T`` hold exactly *when ``w_d`` is
the true body rate of the actual ``q_d``*.  With the feed-forward ``w_d`` (default) the
actual ``q_d`` also moves with the feedback in ``u1``, which leaves the residual
``eps x (R_e^T w_d) + La/2 sgn(p0) (p0 I + [p]x) eps``, ``eps = R_e^T (w_d - Omega_d)``;
tests/test_control.py checks the identity with that term measured.  ``s`` is
``tanh(x / boundary)`` (the paper, boundary 1) or ``sgn`` (``controller.switch``).

The ``[controller]`` force limits (``max_tilt_deg``, ``min_vertical_thrust``) act on
``f = u1 - f_g`` before Eqs. 29-31; off by default, so the law is as printed.  With
``controller.max_tilt_deg`` = 60-75 the loss of control of about 1 % of ``paper-s1`` seeds
goes away (docs/controllers.md).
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
    switch_fn,
)
from ...kernels.quat import RTv, cross
from ...kernels.tracking import opening
from ...schema import gain
from .. import Controller, register
from ._paper import gains, options


@dataclass(frozen=True)
class RSMCGains:
    eta_p: tuple = gain(1.0, "position K_eta (Table 3)")
    sigma_p: tuple = gain(0.5, "position K_sigma (Table 3)")
    delta_p: tuple = gain(0.2, "position K_delta, bound on |D_i| (Table 3)")
    lambda_p: tuple = gain(0.4, "position Lambda (Table 3)")
    eta_a: tuple = gain(2.0, "attitude K_eta (Table 3)")
    sigma_a: tuple = gain(2.0, "attitude K_sigma (Table 3)")
    delta_a: tuple = gain(0.5, "attitude K_delta, bound on |T_i| (Table 3)")
    lambda_a: tuple = gain(6.0, "attitude Lambda (Table 3)")


class RSMCParams(NamedTuple):
    cmd: CommandOptions  # thrust, w_d and its filter, force limits ([controller])
    switch: int  # kernels.attitude.SWITCH_*
    boundary: float  # boundary-layer width of tanh(x / boundary); 1 = the paper
    eta_p: tuple
    sigma_p: tuple
    delta_p: tuple
    lambda_p: tuple
    eta_a: tuple
    sigma_a: tuple
    delta_a: tuple
    lambda_a: tuple


class RSMCState(NamedTuple):
    """Everything the law computes at one call (for tests and diagnostics)."""

    U1: float
    u2: tuple
    qd: tuple
    wd: tuple
    wdd: tuple
    u1: tuple  # commanded E-frame force, gravity included, N
    f: tuple  # thrust vector u1 - f_g after the [controller] force limits, E, N
    xi: tuple
    zeta: tuple
    mem: tuple


def build(ctx, section) -> RSMCParams:
    return RSMCParams(**options(ctx.config), **gains(section))


@njit(cache=True, inline="always")
def _att_axis(p, i, zeta, sp0, pw, Rwdd, tr):
    """Bracket of Eq. (78), exact form, for axis ``i`` (an angular acceleration)."""
    sz = switch_fn(zeta[i], p.switch, p.boundary)
    return (
        -p.eta_a[i] * sz
        - p.sigma_a[i] * zeta[i]
        - p.delta_a[i] * sz
        - 0.5 * p.lambda_a[i] * sp0 * pw[i]
        + Rwdd[i]
        - tr[i]
    )


# compiled and cached on its own, not inlined into the law at numba's level: the copy of its
# code cost 2 s of every compile of the law, and LLVM inlines the one call all the same
# (bench/compare.py: the same steps per second)
@njit(cache=True)
def law_state(p, veh, t, x, rd, psi, mem):
    """The RSMC at state ``x`` and time ``t``: an :class:`RSMCState`."""
    m = veh.m
    J = veh.J
    re, ve, q, w = opening(x, rd)  # Eqs. (24)-(25)
    Lp = p.lambda_p
    xi = (ve[0] + Lp[0] * re[0], ve[1] + Lp[1] * re[1], ve[2] + Lp[2] * re[2])  # Eq. (64)
    s0 = switch_fn(xi[0], p.switch, p.boundary)
    s1 = switch_fn(xi[1], p.switch, p.boundary)
    s2 = switch_fn(xi[2], p.switch, p.boundary)
    ke = p.eta_p
    ks = p.sigma_p
    kd = p.delta_p
    u1 = (  # Eq. (70)
        m * (rd[2][0] - Lp[0] * ve[0] - ke[0] * s0 - ks[0] * xi[0] - kd[0] * s0),
        m * (rd[2][1] - Lp[1] * ve[1] - ke[1] * s1 - ks[1] * xi[1] - kd[1] * s1),
        m * (rd[2][2] - Lp[2] * ve[2] - ke[2] * s2 - ks[2] * xi[2] - kd[2] * s2),
    )
    qd, U1, wd, wdd, mem, f = attitude_command_opt(u1, x, t, m, veh.g, rd, psi, p.cmd, mem)
    p0, pv, Re, Rwd = attitude_error(qd, q, wd)
    we = (w[0] - Rwd[0], w[1] - Rwd[1], w[2] - Rwd[2])  # Eq. (34)
    sp0 = sgn0(p0)
    cp = cross(pv, we)
    pw = (p0 * we[0] + cp[0], p0 * we[1] + cp[1], p0 * we[2] + cp[2])  # (p0 I + [p]x) w_e
    Rwdd = RTv(Re, wdd)
    tr = cross(we, Rwd)
    gyro = cross(w, (J[0] * w[0], J[1] * w[1], J[2] * w[2]))
    La = p.lambda_a
    zeta = (  # Eq. (72)
        we[0] + La[0] * sp0 * pv[0],
        we[1] + La[1] * sp0 * pv[1],
        we[2] + La[2] * sp0 * pv[2],
    )
    u2 = (
        _att_axis(p, 0, zeta, sp0, pw, Rwdd, tr) * J[0] + gyro[0],  # Eq. (78), exact
        _att_axis(p, 1, zeta, sp0, pw, Rwdd, tr) * J[1] + gyro[1],
        _att_axis(p, 2, zeta, sp0, pw, Rwdd, tr) * J[2] + gyro[2],
    )
    return RSMCState(U1, u2, qd, wd, wdd, u1, f, xi, zeta, mem)


@njit(cache=True)
def law(p, veh, t, x, rd, psi, mem):
    """The :class:`quadwind.models.Controller` law of the RSMC."""
    s = law_state(p, veh, t, x, rd, psi, mem)
    return s.U1, s.u2, s.qd, s.mem, (s.xi[0], s.xi[1], s.xi[2], s.zeta[0], s.zeta[1], s.zeta[2])


MODEL = register(
    Controller(
        name="rsmc",
        law=law,
        build=build,
        section=RSMCGains,
        memory=NUMERICAL_MEMORY,
        # bounds for a gain search: a key is a field of [rsmc], one value for all three
        # axes.  delta_p, delta_a are left out: the law uses only eta + delta, so eta spans
        # it (delta is the disturbance bound of the proof, not a separate term of the law)
        tune={
            "eta_p": (0.05, 20.0, "log"),
            "sigma_p": (0.02, 10.0, "log"),
            "lambda_p": (0.05, 3.0, "log"),
            "eta_a": (0.1, 50.0, "log"),
            "sigma_a": (0.1, 50.0, "log"),
            "lambda_a": (0.5, 40.0, "log"),
        },
        columns=(
            ("xi_x", "m/s", "position sliding variable xi x (Eq. 64)"),
            ("xi_y", "m/s", "xi y"),
            ("xi_z", "m/s", "xi z"),
            ("zeta_x", "rad/s", "attitude sliding variable zeta x (Eq. 72)"),
            ("zeta_y", "rad/s", "zeta y"),
            ("zeta_z", "rad/s", "zeta z"),
        ),
        doc="the paper's quaternion robust sliding-mode controller (Eqs. 64-78, Table 3)",
    )
)
