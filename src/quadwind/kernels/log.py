"""The flight log: its core columns, and the writer of one row.

A row holds the core columns of :func:`core_columns` (their layout depends only on the
rotor count ``n``), then the diagnostic columns of the controller, the mean-wind model
and the turbulence model, each as the model declares them (:class:`.params.Layout` says
where each block starts).  Every column has a name, a unit and a description.
"""

from __future__ import annotations

import math

from numba import njit, types
from numba.extending import overload

from .dynamics import injected, relative_wind
from .quat import euler, qconjmul
from .rotors import aero_wrench, rotor_drag, translational_lift

_HEAD = (
    ("t", "s", "time"),
    ("x", "m", "position E x"),
    ("y", "m", "position E y"),
    ("z", "m", "position E z (up)"),
    ("vx", "m/s", "velocity E x"),
    ("vy", "m/s", "velocity E y"),
    ("vz", "m/s", "velocity E z"),
    ("qw", "1", "quaternion e0 (scalar, body-to-earth)"),
    ("qx", "1", "quaternion e1"),
    ("qy", "1", "quaternion e2"),
    ("qz", "1", "quaternion e3"),
    ("p", "rad/s", "body rate about body x"),
    ("q", "rad/s", "body rate about body y"),
    ("r", "rad/s", "body rate about body z"),
    ("roll", "rad", "roll phi (Eq. 22)"),
    ("pitch", "rad", "pitch theta (Eq. 22)"),
    ("yaw", "rad", "yaw psi (Eq. 22)"),
)
_TAIL = (
    ("x_d", "m", "desired position x"),
    ("y_d", "m", "desired position y"),
    ("z_d", "m", "desired position z"),
    ("vx_d", "m/s", "desired velocity x"),
    ("vy_d", "m/s", "desired velocity y"),
    ("vz_d", "m/s", "desired velocity z"),
    ("roll_d", "rad", "desired roll (from q_d)"),
    ("pitch_d", "rad", "desired pitch (from q_d)"),
    ("yaw_d", "rad", "desired yaw (from q_d)"),
    ("psi_d", "rad", "desired heading psi_d, unwrapped (Eq. 80)"),
    ("ex", "m", "position error r_e x (Eq. 24)"),
    ("ey", "m", "position error r_e y"),
    ("ez", "m", "position error r_e z"),
    ("pos_err", "m", "|r_e|"),
    ("att_err", "rad", "attitude error angle 2 acos|p0| (Eq. 32)"),
    ("U1", "N", "total thrust command"),
    ("u2_x", "N m", "body torque command x"),
    ("u2_y", "N m", "body torque command y"),
    ("u2_z", "N m", "body torque command z"),
    ("wind_bx", "m/s", "wind velocity in B x, mean + turbulence (Eq. 38)"),
    ("wind_by", "m/s", "wind velocity in B y"),
    ("wind_bz", "m/s", "wind velocity in B z"),
    ("turb_u", "m/s", "turbulence u (body x)"),
    ("turb_v", "m/s", "turbulence v (body y)"),
    ("turb_w", "m/s", "turbulence w (body z)"),
    ("rel_u", "m/s", "relative wind W in B x (Eq. 38)"),
    ("rel_v", "m/s", "relative wind W in B y"),
    ("rel_w", "m/s", "relative wind W in B z"),
    ("fa_x", "N", "aerodynamic force f_a in B x (Eq. 14)"),
    ("fa_y", "N", "f_a y"),
    ("fa_z", "N", "f_a z"),
    ("ma_x", "N m", "aerodynamic moment m_a in B x (Eq. 15)"),
    ("ma_y", "N m", "m_a y"),
    ("ma_z", "N m", "m_a z"),
    (
        "D_x",
        "m/s^2",
        "disturbance acceleration D in E x (Eq. 27; with the rotors' drag and lift if on)",
    ),
    ("D_y", "m/s^2", "D y"),
    ("D_z", "m/s^2", "D z"),
    ("T_x", "rad/s^2", "disturbance angular acceleration T in B x (Eq. 37)"),
    ("T_y", "rad/s^2", "T y"),
    ("T_z", "rad/s^2", "T z"),
)
NHEAD = len(_HEAD)  # the state block starts at column 1, the rotors at NHEAD


def core_columns(n: int) -> tuple:
    """The core columns of a vehicle with ``n`` rotors: ``(name, unit, description)``."""
    rot = tuple((f"rotor_{i}", "rad/s", f"actual rotor speed {i}") for i in range(1, n + 1))
    cmd = tuple((f"rotor_cmd_{i}", "rad/s", f"commanded rotor speed {i}") for i in range(1, n + 1))
    return _HEAD + rot + cmd + _TAIL


@njit(cache=True)
def write_core(row, t, x, Om, Omc, qd, U1, u2, rd, psi, veh, aero, turbB, dist, vw, aw, angles):
    """Fill the core columns of ``row`` for time ``t``, all but the time (column 0).

    The caller writes the time once the whole row is written: a row whose time is
    written is whole, so the rows of a flight that a plug-in's exception stopped mid-row
    can be told from the one it left half written (``quadwind.sim.run_kernel``).

    ``rd`` is the path's output at ``t`` (position and its derivatives), ``psi`` the heading,
    ``qd``, ``U1``, ``u2`` what the controller commanded, ``vw`` the mean wind (E) at ``x``,
    ``aw`` what the right-hand side at ``x`` returned (:func:`.dynamics.rhs_into`: ``R``, the
    relative wind and the body's aerodynamic wrench; the RK4 step's first stage is at this
    state, so the row takes them from it instead of computing them a second time).
    ``angles`` false leaves the six Euler-angle columns NaN (a batch that keeps only metrics).
    """
    n = len(veh.spin)  # a compile-time constant: the rotor loops unroll
    for i in range(13):
        row[1 + i] = x[i]
    q = (x[6], x[7], x[8], x[9])
    eul = euler(q) if angles else (math.nan, math.nan, math.nan)
    for i in range(3):
        row[14 + i] = eul[i]
    for i in range(n):
        row[NHEAD + i] = Om[i]
        row[NHEAD + n + i] = Omc[i]
    c = NHEAD + 2 * n  # first column of _TAIL
    euld = euler(qd) if angles else (math.nan, math.nan, math.nan)
    pe2 = 0.0
    for i in range(3):
        row[c + i] = rd[0][i]
        row[c + 3 + i] = rd[1][i]
        row[c + 6 + i] = euld[i]
        e = x[i] - rd[0][i]
        row[c + 10 + i] = e
        pe2 += e * e
        row[c + 16 + i] = u2[i]
    row[c + 9] = psi
    row[c + 13] = math.sqrt(pe2)
    qe = qconjmul(qd, q)
    ca = abs(qe[0])
    row[c + 14] = 2.0 * math.acos(ca if ca < 1.0 else 1.0)
    row[c + 15] = U1
    R = aw[0]
    if aero.scale != 0.0:
        Wb = aw[1]  # Eq. (38)
        f_a = aw[2]
        m_a = aw[3]
    else:  # the right-hand side skipped them; the row still reports the relative wind
        Wb = relative_wind(x, R, vw, turbB)  # Eq. (38)
        # zeros (scale 0): aero.drag_axes, factors >= 0, would leave them as they are
        f_a, m_a = aero_wrench(Wb, aero.rho, aero.C_D, aero.C_M, aero.scale)
    Dinj, Tinj = injected(dist, t)
    m_b = m_a  # the moment that goes through J^-1
    if aero.moment_by_mass:  # T holds m_a / m, as the plant feels it (kernels.dynamics)
        im_a = 1.0 / veh.m
        Tinj = (Tinj[0] + m_a[0] * im_a, Tinj[1] + m_a[1] * im_a, Tinj[2] + m_a[2] * im_a)
        m_b = (0.0, 0.0, 0.0)
    if aero.rotor_drag:  # D and T hold every aerodynamic effect; fa, ma the body's alone
        w = (x[10], x[11], x[12])
        f_r, m_r = rotor_drag(w, Wb, Om, False, veh.s, aero.kd, aero.kz)
        f_t = (f_a[0] + f_r[0], f_a[1] + f_r[1], f_a[2] + f_r[2])
        m_t = (m_b[0] + m_r[0], m_b[1] + m_r[1], m_b[2] + m_r[2])
    else:
        f_t, m_t = f_a, m_b
    if aero.lift:  # like the rotors' drag: in D and T, not in the body's fa, ma
        f_l, m_l = translational_lift((x[10], x[11], x[12]), Wb, veh.s, aero.kh)
        f_t = (f_t[0] + f_l[0], f_t[1] + f_l[1], f_t[2] + f_l[2])
        m_t = (m_t[0] + m_l[0], m_t[1] + m_l[1], m_t[2] + m_l[2])
    im = 1.0 / veh.m
    for i in range(3):
        row[c + 19 + i] = R[i] * vw[0] + R[3 + i] * vw[1] + R[6 + i] * vw[2] + turbB[i]
        row[c + 22 + i] = turbB[i]
        row[c + 25 + i] = Wb[i]
        row[c + 28 + i] = f_a[i]
        row[c + 31 + i] = m_a[i]
        fe = R[3 * i] * f_t[0] + R[3 * i + 1] * f_t[1] + R[3 * i + 2] * f_t[2]
        row[c + 34 + i] = fe * im + Dinj[i]  # Eq. (27): D = R f_a / m
        row[c + 37 + i] = m_t[i] * veh.Jinv[i] + Tinj[i]  # Eq. (37): T = J^-1 m_a (Eq. 77: m_a/m)


def write_block(row, start, values):
    """Write a model's diagnostic tuple of floats into ``row`` from column ``start``."""
    for i in range(len(values)):
        row[start + i] = values[i]


@overload(write_block, inline="always")
def _write_block(row, start, values):
    # an empty tuple cannot be indexed, even in a loop that never runs: dispatch on its type
    # (an array, a law's diagnostics called by address, is indexed at run time)
    if not isinstance(values, types.Array) and len(values) == 0:
        return lambda row, start, values: None
    return write_block
