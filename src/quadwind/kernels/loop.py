"""The closed-loop flight kernel: controller, wind, turbulence, RK4, logging, guards.

One step ``k`` (time ``t_k = k dt``):

1. evaluate the controller at ``x_k`` (every ``hold`` steps; zero-order hold between);
2. evaluate the turbulence at the current height and airspeed (Eqs. 42-50), held over the
   step in body axes (Eq. 38);
3. log the row of ``t_k`` (every ``log_every`` steps);
4. advance ``x`` by RK4 (Eqs. 16-21), then the Dryden filters by their exact transition;
5. check the divergence guards.

The logged columns are listed once, in :data:`COLUMNS`, with their units.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..codes import (
    CTRL_NONE,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_POSITION,
    STATUS_RATE,
)
from ..state import IQ, IR, NX
from .control import (
    A_PSID,
    A_QD,
    A_RD,
    A_U1,
    A_U2,
    A_VD,
    A_XI,
    A_ZETA,
    NAUX,
    NMEM,
    _controller,
    _open_loop_speeds,
    reference_only,
)
from .dynamics import _injected, _motor_advance, _rk4_into
from .quat import _euler, _qconjmul, _rot, _RTv
from .trajectory import _desired
from .vehicle import _aero_wrench
from .wind import (
    _dryden_output,
    _mean_wind,
    dryden_init,
    dryden_output,
    dryden_step,
    dryden_step_row,
    intensities,
    mean_wind_E,
    scale_lengths,
    schedule_eval,
    turbulence_airspeed,
)

#: Logged columns: (name, unit, description), in row order.
COLUMNS = (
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
    ("rotor_1", "rad/s", "actual rotor speed 1"),
    ("rotor_2", "rad/s", "actual rotor speed 2"),
    ("rotor_3", "rad/s", "actual rotor speed 3"),
    ("rotor_4", "rad/s", "actual rotor speed 4"),
    ("rotor_cmd_1", "rad/s", "commanded rotor speed 1"),
    ("rotor_cmd_2", "rad/s", "commanded rotor speed 2"),
    ("rotor_cmd_3", "rad/s", "commanded rotor speed 3"),
    ("rotor_cmd_4", "rad/s", "commanded rotor speed 4"),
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
    ("xi_x", "m/s", "position sliding variable xi x (Eq. 64)"),
    ("xi_y", "m/s", "xi y"),
    ("xi_z", "m/s", "xi z"),
    ("zeta_x", "rad/s", "attitude sliding variable zeta x (Eq. 72)"),
    ("zeta_y", "rad/s", "zeta y"),
    ("zeta_z", "rad/s", "zeta z"),
    ("U1", "N", "total thrust command"),
    ("u2_x", "N m", "body torque command x"),
    ("u2_y", "N m", "body torque command y"),
    ("u2_z", "N m", "body torque command z"),
    ("wind_speed", "m/s", "mean wind speed W(z) at the vehicle (Eq. 41)"),
    ("wind_dir", "rad", "mean wind direction gamma (Eqs. 39-40)"),
    ("wind_bx", "m/s", "wind velocity in B x, mean + turbulence (Eq. 38)"),
    ("wind_by", "m/s", "wind velocity in B y"),
    ("wind_bz", "m/s", "wind velocity in B z"),
    ("turb_u", "m/s", "Dryden turbulence u (body x)"),
    ("turb_v", "m/s", "Dryden turbulence v (body y)"),
    ("turb_w", "m/s", "Dryden turbulence w (body z)"),
    ("rel_u", "m/s", "relative wind W in B x (Eq. 38)"),
    ("rel_v", "m/s", "relative wind W in B y"),
    ("rel_w", "m/s", "relative wind W in B z"),
    ("fa_x", "N", "aerodynamic force f_a in B x (Eq. 14)"),
    ("fa_y", "N", "f_a y"),
    ("fa_z", "N", "f_a z"),
    ("ma_x", "N m", "aerodynamic moment m_a in B x (Eq. 15)"),
    ("ma_y", "N m", "m_a y"),
    ("ma_z", "N m", "m_a z"),
    ("D_x", "m/s^2", "disturbance acceleration D in E x (Eq. 27)"),
    ("D_y", "m/s^2", "D y"),
    ("D_z", "m/s^2", "D z"),
    ("T_x", "rad/s^2", "disturbance angular acceleration T in B x (Eq. 37)"),
    ("T_y", "rad/s^2", "T y"),
    ("T_z", "rad/s^2", "T z"),
)
NCOL = len(COLUMNS)
_NAMES = [c[0] for c in COLUMNS]
C_T = _NAMES.index("t")
C_STATE = _NAMES.index("x")
C_EUL = _NAMES.index("roll")
C_ROT = _NAMES.index("rotor_1")
C_ROTC = _NAMES.index("rotor_cmd_1")
C_RD = _NAMES.index("x_d")
C_VD = _NAMES.index("vx_d")
C_EULD = _NAMES.index("roll_d")
C_PSID = _NAMES.index("psi_d")
C_E = _NAMES.index("ex")
C_PERR = _NAMES.index("pos_err")
C_AERR = _NAMES.index("att_err")
C_XI = _NAMES.index("xi_x")
C_ZETA = _NAMES.index("zeta_x")
C_U1 = _NAMES.index("U1")
C_U2 = _NAMES.index("u2_x")
C_WS = _NAMES.index("wind_speed")
C_WD = _NAMES.index("wind_dir")
C_WB = _NAMES.index("wind_bx")
C_TU = _NAMES.index("turb_u")
C_REL = _NAMES.index("rel_u")
C_FA = _NAMES.index("fa_x")
C_MA = _NAMES.index("ma_x")
C_D = _NAMES.index("D_x")
C_TT = _NAMES.index("T_x")


@njit(cache=True)
def write_row(log, j, t, x, Om, Omc, aux, veh, aero, wind, turbB, dist, vw):
    """Fill row ``j`` of ``log`` for time ``t`` from the state, rotor speeds and diagnostics.

    ``vw`` is the mean wind (E) at ``x`` and ``t``, already computed by the loop.
    """
    row = log[j]
    row[C_T] = t
    for i in range(13):
        row[C_STATE + i] = x[i]
    q = (x[6], x[7], x[8], x[9])
    eul = _euler(q)
    qd = (aux[A_QD], aux[A_QD + 1], aux[A_QD + 2], aux[A_QD + 3])
    euld = _euler(qd)
    for i in range(3):
        row[C_EUL + i] = eul[i]
        row[C_EULD + i] = euld[i]
    for i in range(4):
        row[C_ROT + i] = Om[i]
        row[C_ROTC + i] = Omc[i]
    pe2 = 0.0
    for i in range(3):
        row[C_RD + i] = aux[A_RD + i]
        row[C_VD + i] = aux[A_VD + i]
        e = x[i] - aux[A_RD + i]
        row[C_E + i] = e
        pe2 += e * e
        row[C_XI + i] = aux[A_XI + i]
        row[C_ZETA + i] = aux[A_ZETA + i]
        row[C_U2 + i] = aux[A_U2 + i]
    row[C_PSID] = aux[A_PSID]
    row[C_PERR] = math.sqrt(pe2)
    qe = _qconjmul(qd, q)
    c = abs(qe[0])
    row[C_AERR] = 2.0 * math.acos(c if c < 1.0 else 1.0)
    row[C_U1] = aux[A_U1]
    R = _rot(q)
    if wind.enabled:
        row[C_WS] = math.sqrt(vw[0] * vw[0] + vw[1] * vw[1])  # W(z): the mean wind is horizontal
        row[C_WD] = schedule_eval(t, wind.dir_end, wind.dir_v0, wind.dir_rate)
    else:
        row[C_WS] = 0.0
        row[C_WD] = 0.0
    d = _RTv(R, (vw[0] - x[3], vw[1] - x[4], vw[2] - x[5]))
    Wb = (d[0] + turbB[0], d[1] + turbB[1], d[2] + turbB[2])  # Eq. (38)
    f_a, m_a = _aero_wrench(Wb, aero.rho, aero.C_D, aero.C_M, aero.scale)
    Dinj, Tinj = _injected(dist, t)
    im = 1.0 / veh.m
    for i in range(3):
        row[C_WB + i] = R[i] * vw[0] + R[3 + i] * vw[1] + R[6 + i] * vw[2] + turbB[i]
        row[C_TU + i] = turbB[i]
        row[C_REL + i] = Wb[i]
        row[C_FA + i] = f_a[i]
        row[C_MA + i] = m_a[i]
        fe = R[3 * i] * f_a[0] + R[3 * i + 1] * f_a[1] + R[3 * i + 2] * f_a[2]
        row[C_D + i] = fe * im + Dinj[i]  # Eq. (27): D = R f_a / m
        row[C_TT + i] = m_a[i] * veh.Jinv[i] + Tinj[i]  # Eq. (37): T = J^-1 m_a


@njit(cache=True)
def turbulence_params(wind, t, x, vw):
    """Intensities, scale lengths and airspeed at the vehicle (Eqs. 41, 45-50).

    ``vw`` is the mean wind (E) at the vehicle.
    """
    W_local = math.sqrt(vw[0] * vw[0] + vw[1] * vw[1])
    su, sv, sw = intensities(W_local, x[2], wind.law, wind.min_height)
    # Eqs. 48-50 are fits with z in metres (z0 = 1 m), not the power law's reference height
    Lu, Lv, Lw = scale_lengths(x[2], 1.0, wind.min_height)
    V = turbulence_airspeed(wind, vw, x[3:6], W_local)
    k = wind.turb_scale
    return su * k, sv * k, sw * k, Lu, Lv, Lw, V


@njit(cache=True, nogil=True)
def run_flight(veh, aero, wind, ctrl, traj, dist, sim, x0, Om_init, noise, log):
    """Fly one run; write rows into ``log``; return ``(status, n_rows, fail_time)``.

    ``noise`` holds ``n_steps + 1`` rows of five standard normals (row 0 draws the
    stationary initial turbulence state).  ``log`` must have at least
    ``n_steps // log_every + 1`` rows of ``NCOL``.  On divergence the rows up to the last
    finite state are kept and ``fail_time`` is the time at which a guard fired.
    """
    dt = sim.dt
    n = sim.n_steps
    # the loop indexes without bounds checks: refuse buffers that are too small
    if log.shape[0] < n // sim.log_every + 1 or log.shape[1] < NCOL:
        raise ValueError("run_flight: log buffer too small for n_steps // log_every + 1 rows")
    if wind.enabled and wind.turb_on and noise.shape[0] < n + 1:
        raise ValueError("run_flight: noise needs n_steps + 1 rows")
    x = x0.copy()
    xn = np.empty(NX)
    kbuf = np.empty((5, NX))
    k1, k2, k3, k4, xs = kbuf[0], kbuf[1], kbuf[2], kbuf[3], kbuf[4]
    aux = np.zeros(NAUX)
    mem = np.zeros(NMEM)
    turb_on = wind.enabled and wind.turb_on
    ts = np.zeros(5)
    if turb_on:
        ts = dryden_init(noise[0])  # once: a row view is fine here
    turbB = (0.0, 0.0, 0.0)
    Lu = Lv = Lw = V = 1.0
    Om = (Om_init[0], Om_init[1], Om_init[2], Om_init[3])
    Omc = Om
    open_t = ctrl.open_t  # hoisted: touching tuple-held arrays in the loop costs refcounts
    open_w = ctrl.open_w
    ideal = veh.tau_motor <= 0.0
    maxw = veh.max_rotor_speed
    nrow = 0
    status = STATUS_OK
    fail_time = math.nan
    pe_max2 = sim.max_pos_error * sim.max_pos_error
    rate_max2 = sim.max_rate * sim.max_rate
    for k in range(n + 1):
        t = k * dt
        if k % ctrl.hold == 0:
            if ctrl.kind == CTRL_NONE:
                o = _open_loop_speeds(open_t, open_w, t)
                Omc = (min(o[0], maxw), min(o[1], maxw), min(o[2], maxw), min(o[3], maxw))
                reference_only(traj, t, veh.m, veh.g, aux)
            else:
                Omc = _controller(ctrl, veh, traj, x, t, mem, aux)
        else:
            # the command is held, but the path's reference (logged, and the guard) is r_d(t_k)
            rdk, psik = _desired(traj, t)
            for i in range(3):
                aux[A_RD + i] = rdk[0][i]
                aux[A_VD + i] = rdk[1][i]
            aux[A_PSID] = psik[0]
        if ideal:
            Om = Omc
        logging = k % sim.log_every == 0
        vw = _mean_wind(wind, t, x[2])  # shared by turbulence, log row and RK4 stage 1
        if turb_on:
            su, sv, sw, Lu, Lv, Lw, V = turbulence_params(wind, t, x, vw)
            turbB = _dryden_output(ts, su, sv, sw)
        if logging:
            write_row(log, nrow, t, x, Om, Omc, aux, veh, aero, wind, turbB, dist, vw)
            nrow += 1
        # guards on the state at t_k (after logging it, so the data up to it is kept)
        d0 = x[0] - aux[A_RD]
        d1 = x[1] - aux[A_RD + 1]
        d2 = x[2] - aux[A_RD + 2]
        if d0 * d0 + d1 * d1 + d2 * d2 > pe_max2:
            status = STATUS_POSITION
            fail_time = t
            break
        if x[10] * x[10] + x[11] * x[11] + x[12] * x[12] > rate_max2:
            status = STATUS_RATE
            fail_time = t
            break
        if k == n:
            break
        _rk4_into(x, t, dt, Om, Omc, veh, aero, wind, vw, turbB, dist, k1, k2, k3, k4, xs, xn)
        finite = True
        for i in range(NX):
            if not math.isfinite(xn[i]):
                finite = False
        if not finite:
            status = STATUS_NONFINITE
            fail_time = t + dt
            break
        if not ideal:
            Om = _motor_advance(Om, Omc, dt, veh.tau_motor)
        x, xn = xn, x
        if turb_on:
            dryden_step_row(ts, V, Lu, Lv, Lw, dt, noise, k + 1)
    return status, nrow, fail_time


#: Width of a row of :func:`sample_wind` (``quadwind.windrun.WIND_COLUMNS`` names them).
NWCOL = 12


@njit(cache=True)
def sample_wind(wind, z, dt, n_steps, noise, out):
    """Fill ``out`` (``n_steps + 1`` rows, ``NWCOL`` wide) with the wind at height ``z``.

    The columns are ``quadwind.windrun.WIND_COLUMNS``; used by ``quadwind wind``.

    Mirrors the flight loop (:func:`quadwind.kernels.loop.run_flight`): row ``k`` is time
    ``k dt``; the turbulence of row ``k`` is the output of the normalised Dryden state
    scaled by the intensities at ``t_k``; the state then advances over ``dt`` with the
    scale lengths and airspeed of ``t_k`` and the noise row ``k + 1`` (row 0 draws the
    stationary initial state).
    """
    turb_on = wind.enabled and wind.turb_on
    ts = np.zeros(5)
    if turb_on:
        ts = dryden_init(noise[0])
    x = np.zeros(NX)  # a point at height z that does not move, body axes = E axes
    x[IR + 2] = z
    x[IQ] = 1.0
    for k in range(n_steps + 1):
        t = k * dt
        row = out[k]
        row[0] = t
        vw = mean_wind_E(wind, t, z)
        row[1] = math.sqrt(vw[0] * vw[0] + vw[1] * vw[1])  # W(z): the mean wind is horizontal
        row[2] = schedule_eval(t, wind.dir_end, wind.dir_v0, wind.dir_rate) if wind.enabled else 0.0
        su = sv = sw = 0.0
        turb = np.zeros(3)
        if turb_on:
            # the flight loop's own function, so the sampler cannot drift from it
            su, sv, sw, Lu, Lv, Lw, V = turbulence_params(wind, t, x, vw)
            turb = dryden_output(ts, su, sv, sw)
        for i in range(3):
            row[3 + i] = vw[i] + turb[i]  # q = 1: body axes are E axes
            row[6 + i] = turb[i]
        row[9] = su
        row[10] = sv
        row[11] = sw
        if turb_on and k < n_steps:
            dryden_step(ts, V, Lu, Lv, Lw, dt, noise[k + 1])
