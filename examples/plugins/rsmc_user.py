"""The paper's RSMC (Bae & Kang 2025, Eqs. 64-78) written as a user plug-in, ``rsmc-user``.

A worked example of a controller model in one file, using only quadwind's public
interface: :mod:`quadwind.models` (the contract, the config-section helpers, ``register``)
and the numerics of :mod:`quadwind.kernels` (the paper's desired attitude, quaternion
helpers, rotor allocation).  Fly it with::

    quadwind run paper-s1 --plugin rsmc_user.py --set controller.kind=rsmc-user --out D

Its gains live in its own section ``[rsmc-user]`` (``--set rsmc-user.eta_p=1.5``); the
reading options (``controller.thrust``, ``controller.w_d``, ``controller.switch``,
``controller.boundary``) are the same as the built-in RSMC's.  It flies exactly like the
built-in ``rsmc`` (tests/test_plugins.py checks 100 s of Scenario 1 to 1e-9 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from quadwind.kernels.attitude import (
    NUMERICAL_MEMORY,
    SWITCH_SGN,
    attitude_command,
    attitude_error,
)
from quadwind.kernels.quat import RTv, cross
from quadwind.kernels.rotors import allocate_into
from quadwind.models import Controller, axis_gains, gain, register


@dataclass(frozen=True)
class Gains:
    """The ``[rsmc-user]`` section: Table 3's gains, per axis or one number for all three."""

    eta_p: tuple = gain(1.0, "position K_eta")
    sigma_p: tuple = gain(0.5, "position K_sigma")
    delta_p: tuple = gain(0.2, "position K_delta")
    lambda_p: tuple = gain(0.4, "position Lambda")
    eta_a: tuple = gain(2.0, "attitude K_eta")
    sigma_a: tuple = gain(2.0, "attitude K_sigma")
    delta_a: tuple = gain(0.5, "attitude K_delta")
    lambda_a: tuple = gain(6.0, "attitude Lambda")


class Params(NamedTuple):
    """What the step reads: the reading options as integer codes, and the gains."""

    thrust: int
    wd_mode: int
    switch: int
    boundary: float
    eta_p: tuple
    sigma_p: tuple
    delta_p: tuple
    lambda_p: tuple
    eta_a: tuple
    sigma_a: tuple
    delta_a: tuple
    lambda_a: tuple


THRUST = {"norm": 0, "projected": 1}
WD = {"feedforward": 0, "numerical": 1, "zero": 2}
SWITCH = {"tanh": 0, "sgn": 1}


def build(ctx, section: Gains) -> Params:
    """The bundle, from the ``[controller]`` options and this model's own section."""
    c = ctx.config.controller
    g = axis_gains(section, Params._fields[4:])
    return Params(THRUST[c.thrust], WD[c.w_d], SWITCH[c.switch], float(c.boundary), **g)


@njit(cache=True)
def s(x, mode, boundary):
    """The boundary-layer function: tanh(x / boundary), or sgn(x)."""
    if mode == SWITCH_SGN:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
    return math.tanh(x / boundary)


@njit(cache=True)
def step(p, veh, t, x, Om, acc, rd, psi, mem, Omc):
    """One controller call: rotor commands into ``Omc``; returns U1, u2, q_d, memory, xi+zeta."""
    m, J = veh.m, veh.J
    # position: xi = v_e + Lp r_e (Eq. 64), u1 from the sliding law (Eq. 70)
    re = (x[0] - rd[0][0], x[1] - rd[0][1], x[2] - rd[0][2])
    ve = (x[3] - rd[1][0], x[4] - rd[1][1], x[5] - rd[1][2])
    Lp, ke, ks, kd = p.lambda_p, p.eta_p, p.sigma_p, p.delta_p
    xi = (ve[0] + Lp[0] * re[0], ve[1] + Lp[1] * re[1], ve[2] + Lp[2] * re[2])
    u1 = (
        m
        * (
            rd[2][0]
            - Lp[0] * ve[0]
            - ke[0] * s(xi[0], p.switch, p.boundary)
            - ks[0] * xi[0]
            - kd[0] * s(xi[0], p.switch, p.boundary)
        ),
        m
        * (
            rd[2][1]
            - Lp[1] * ve[1]
            - ke[1] * s(xi[1], p.switch, p.boundary)
            - ks[1] * xi[1]
            - kd[1] * s(xi[1], p.switch, p.boundary)
        ),
        m
        * (
            rd[2][2]
            - Lp[2] * ve[2]
            - ke[2] * s(xi[2], p.switch, p.boundary)
            - ks[2] * xi[2]
            - kd[2] * s(xi[2], p.switch, p.boundary)
        ),
    )
    # the paper's desired attitude and rates (Eqs. 29-31, 52) from u1
    qd, U1, wd, wdd, mem = attitude_command(u1, x, t, m, veh.g, rd, psi, p.thrust, p.wd_mode, mem)
    # attitude: zeta = w_e + La sgn(p0) p (Eq. 72), u2 from the exact form of Eq. 78
    p0, pv, Re, Rwd = attitude_error(qd, (x[6], x[7], x[8], x[9]), wd)
    w = (x[10], x[11], x[12])
    we = (w[0] - Rwd[0], w[1] - Rwd[1], w[2] - Rwd[2])
    sp0 = -1.0 if p0 < 0.0 else 1.0
    cp = cross(pv, we)
    pw = (p0 * we[0] + cp[0], p0 * we[1] + cp[1], p0 * we[2] + cp[2])
    Rwdd = RTv(Re, wdd)
    tr = cross(we, Rwd)
    gyro = cross(w, (J[0] * w[0], J[1] * w[1], J[2] * w[2]))
    La = p.lambda_a
    zeta = (we[0] + La[0] * sp0 * pv[0], we[1] + La[1] * sp0 * pv[1], we[2] + La[2] * sp0 * pv[2])
    u2 = (
        _bracket(p, 0, zeta, sp0, pw, Rwdd, tr) * J[0] + gyro[0],
        _bracket(p, 1, zeta, sp0, pw, Rwdd, tr) * J[1] + gyro[1],
        _bracket(p, 2, zeta, sp0, pw, Rwdd, tr) * J[2] + gyro[2],
    )
    allocate_into(U1, u2, veh.Ainv, veh.max_rotor_speed, Omc)  # Eq. (53)
    return U1, u2, qd, mem, (xi[0], xi[1], xi[2], zeta[0], zeta[1], zeta[2])


@njit(cache=True)
def _bracket(p, i, zeta, sp0, pw, Rwdd, tr):
    """The bracket of Eq. (78) for axis ``i``: the commanded angular acceleration."""
    sz = s(zeta[i], p.switch, p.boundary)
    return (
        -p.eta_a[i] * sz
        - p.sigma_a[i] * zeta[i]
        - p.delta_a[i] * sz
        - 0.5 * p.lambda_a[i] * sp0 * pw[i]
        + Rwdd[i]
        - tr[i]
    )


register(
    Controller(
        name="rsmc-user",
        step=step,
        build=build,
        section=Gains,
        memory=NUMERICAL_MEMORY,  # what the numerical w_d option keeps between calls
        columns=(
            ("xi_x", "m/s", "position sliding variable xi x"),
            ("xi_y", "m/s", "xi y"),
            ("xi_z", "m/s", "xi z"),
            ("zeta_x", "rad/s", "attitude sliding variable zeta x"),
            ("zeta_y", "rad/s", "zeta y"),
            ("zeta_z", "rad/s", "zeta z"),
        ),
        doc="the paper's RSMC, re-implemented as a user plug-in (examples/plugins)",
    )
)
