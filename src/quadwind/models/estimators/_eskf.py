"""The numerics of the ``ekf`` estimator (:mod:`.ekf` has the equations and their sources).

The state tuple's arrays, the error-state covariance prediction, the scalar updates, the
injection and reset, the fix store and the roll-back-and-replay of late fixes.  Every helper
takes the arrays themselves (taking them from the state tuple in each helper cost a reference
count each time) and the small ones are inlined into ``update`` (a call with seven arrays cost
about as much as the integration step it made).  The prediction and the replay are called:
inlined in its four places, the prediction doubled the compile time (18 s instead of 10 s)
for no measured gain.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...kernels.quat import qmul, qnormalize, rot
from ...measurement import CH_BARO, CH_POS, CH_VEL
from ._imu import heading, qexp, strapdown, wrap

DIVERGED_NONFINITE = 1  # a non-finite state or covariance, or a negative variance
DIVERGED_INNOVATION = 2  # the gate refused a channel max_refused times in a row, resets spent

# an IMU axis whose sample is within this fraction of its range is taken as clipped
SAT_HAIR = 1e-3

# floors of the bias walks and of the initial bias sigmas (a zero would make P singular);
# the white-noise and fix floors are the [ekf] section's min_* (ekf.py)
GYRO_WALK_FLOOR = 1e-7  # rad/s^2/sqrt(Hz)
ACCEL_WALK_FLOOR = 1e-6  # m/s^3/sqrt(Hz)
BIAS_INIT_FLOOR = 1e-4  # rad/s and m/s^2

# nominal state e[0]: position, velocity, quaternion, gyro bias, accelerometer bias (16)
N_P, N_V, N_Q, N_BG, N_BA, NN = 0, 3, 6, 10, 13, 16
# error state: dp, dv, dth, dbg, dba (15)
E_P, E_V, E_TH, E_BG, E_BA, NE = 0, 3, 6, 9, 12, 15
# scalars e[2]
S_NS = 0  # IMU samples received (a counter; the ring holds the last nb)
S_NSNAP = 1  # snapshots taken
S_NM = 2  # fixes stored
S_ACN = 3  # samples in the open prediction interval
S_ACT = 4  # its length, s
S_QS = 5  # 4: the quaternion at its start
S_DV = 9  # 3: its velocity increment without gravity, E
S_RM = 12  # 9: its sum of h R
S_BAD = 21  # 4: refused fixes in a row, by channel (CH_POS ... CH_BARO at S_BAD + ch - 1)
S_NREF = 25  # refused fixes in all
S_NIS = 26  # normalised innovation of the last scalar fused
S_DROP = 27  # fixes older than the buffer (not fused)
S_Z0 = 28  # the barometer's zero
S_CODE = 29  # the first divergence code (sticky)
S_CUR = 30  # the IMU sample (counter) the nominal state is at
S_SATA = 31  # 3: the open interval's sum of sat_a h over clipped accelerometer samples, B
S_SATG = 34  # 3: the same for the gyroscope
S_NRES = 37  # gate resets made
S_KOK = 38  # 4: step of the last fix accepted, by channel (as S_BAD)
NS_ = 42


@njit(cache=True, inline="always")
def _snapshot(p, nom, P, st, imu, snx, snP):
    c = int(st[S_NSNAP])
    s = c & p.mb
    cur = int(st[S_CUR])
    snx[s, 0] = cur
    snx[s, 1] = imu[cur & p.mb, 0]
    # element loops: an array assignment here cost more than the covariance arithmetic
    for i in range(NN):
        snx[s, 2 + i] = nom[i]
    for i in range(NE):
        for j in range(NE):
            snP[s, i, j] = P[i, j]
    st[S_NSNAP] = c + 1


@njit(cache=True, inline="always")
def _open_interval(nom, st):
    st[S_ACN] = 0.0
    st[S_ACT] = 0.0
    for i in range(4):
        st[S_QS + i] = nom[N_Q + i]
    for i in range(12):
        st[S_DV + i] = 0.0
    for i in range(6):
        st[S_SATA + i] = 0.0


@njit(cache=True, inline="always")
def _minus_skew_times(d, R):
    """``-[d]x R`` for a 9-tuple ``R``, as a 9-tuple."""
    return (
        d[2] * R[3] - d[1] * R[6],
        d[2] * R[4] - d[1] * R[7],
        d[2] * R[5] - d[1] * R[8],
        d[0] * R[6] - d[2] * R[0],
        d[0] * R[7] - d[2] * R[1],
        d[0] * R[8] - d[2] * R[2],
        d[1] * R[0] - d[0] * R[3],
        d[1] * R[1] - d[0] * R[4],
        d[1] * R[2] - d[0] * R[5],
    )


@njit(cache=True)
def _predict(p, nom, P, st, imu, snx, snP):
    """Sola Eq. (269) over the open interval, with Eq. (270) read over it; then a snapshot."""
    T = st[S_ACT]
    qs = (st[S_QS], st[S_QS + 1], st[S_QS + 2], st[S_QS + 3])
    q = (nom[N_Q], nom[N_Q + 1], nom[N_Q + 2], nom[N_Q + 3])
    Rs = rot(qs)
    Rr = rot(qmul((qs[0], -qs[1], -qs[2], -qs[3]), q))  # R(q_s)^T R(q)
    # F_vth = -[dv_E]x R(q_s)  (Eq. (270): -R [a_m - a_b]x T = -[R (a_m - a_b) T]x R)
    Mvt = _minus_skew_times((st[S_DV], st[S_DV + 1], st[S_DV + 2]), Rs)
    # F_vba = -sum h R, as locals: stores into P might alias st for the compiler
    M = (st[S_RM], st[S_RM + 1], st[S_RM + 2], st[S_RM + 3], st[S_RM + 4], st[S_RM + 5],
         st[S_RM + 6], st[S_RM + 7], st[S_RM + 8])  # fmt: skip
    # rows 0-8 of A = F P (rows 9-14 of F are those of I)
    for c in range(NE):
        P[0, c] += T * P[3, c]  # Sola 2017 Eq. (270), F_pv = I T
        P[1, c] += T * P[4, c]
        P[2, c] += T * P[5, c]
        t0, t1, t2 = P[6, c], P[7, c], P[8, c]
        g0, g1, g2 = P[9, c], P[10, c], P[11, c]
        b0, b1, b2 = P[12, c], P[13, c], P[14, c]
        for i in range(3):
            P[3 + i, c] += (
                Mvt[3 * i] * t0  # F_vth
                + Mvt[3 * i + 1] * t1
                + Mvt[3 * i + 2] * t2
                - M[3 * i] * b0  # F_vba
                - M[3 * i + 1] * b1
                - M[3 * i + 2] * b2
            )
        # F_thth = Rr^T, F_thbg = -I T
        P[6, c] = Rr[0] * t0 + Rr[3] * t1 + Rr[6] * t2 - T * g0
        P[7, c] = Rr[1] * t0 + Rr[4] * t1 + Rr[7] * t2 - T * g1
        P[8, c] = Rr[2] * t0 + Rr[5] * t1 + Rr[8] * t2 - T * g2
    # columns 0-8 of P = A F^T, rows 0-8; rows 9-14 are the transpose of columns 9-14
    for r in range(9):
        P[r, 0] += T * P[r, 3]
        P[r, 1] += T * P[r, 4]
        P[r, 2] += T * P[r, 5]
        t0, t1, t2 = P[r, 6], P[r, 7], P[r, 8]
        g0, g1, g2 = P[r, 9], P[r, 10], P[r, 11]
        b0, b1, b2 = P[r, 12], P[r, 13], P[r, 14]
        for i in range(3):
            P[r, 3 + i] += (
                Mvt[3 * i] * t0
                + Mvt[3 * i + 1] * t1
                + Mvt[3 * i + 2] * t2
                - M[3 * i] * b0
                - M[3 * i + 1] * b1
                - M[3 * i + 2] * b2
            )
        P[r, 6] = Rr[0] * t0 + Rr[3] * t1 + Rr[6] * t2 - T * g0
        P[r, 7] = Rr[1] * t0 + Rr[4] * t1 + Rr[7] * t2 - T * g1
        P[r, 8] = Rr[2] * t0 + Rr[5] * t1 + Rr[8] * t2 - T * g2
    for r in range(9, NE):
        for c in range(9):
            P[r, c] = P[c, r]
    for i in range(3):
        P[E_V + i, E_V + i] += p.q_a * T  # Sola 2017 Eq. (262): V_i, white noise over T
        P[E_TH + i, E_TH + i] += p.q_g * T  # Sola 2017 Eq. (263): Theta_i
        P[E_BG + i, E_BG + i] += p.q_bg * T  # Sola 2017 Eq. (265): Omega_i
        P[E_BA + i, E_BA + i] += p.q_ba * T  # Sola 2017 Eq. (264): A_i
    sa = (st[S_SATA], st[S_SATA + 1], st[S_SATA + 2])
    if sa[0] + sa[1] + sa[2] > 0.0:
        # a clipped accelerometer axis: its unknown excess, held over the interval (so the
        # sum of sat_a h, squared), enters dv along that body axis, R(q_s) diag(sa^2) R^T;
        # PX4 EKF2 (covariance.cpp, predictCovariance) likewise swaps the accelerometer
        # noise of an axis whose delta velocity clipped for a large one (BADACC_BIAS_PNOISE)
        for i in range(3):
            for j in range(3):
                P[E_V + i, E_V + j] += (  # Eq. (E14)
                    Rs[3 * i] * Rs[3 * j] * sa[0] * sa[0]
                    + Rs[3 * i + 1] * Rs[3 * j + 1] * sa[1] * sa[1]
                    + Rs[3 * i + 2] * Rs[3 * j + 2] * sa[2] * sa[2]
                )
    for i in range(3):  # a clipped gyro axis: the same into dth (a body-frame error)
        P[E_TH + i, E_TH + i] += st[S_SATG + i] * st[S_SATG + i]  # Eq. (E14)
    for r in range(9):  # rounding leaves the 9 x 9 block a little asymmetric
        for c in range(r + 1, 9):
            m = 0.5 * (P[r, c] + P[c, r])
            P[r, c] = m
            P[c, r] = m
    _open_interval(nom, st)
    _snapshot(p, nom, P, st, imu, snx, snP)


@njit(cache=True, inline="always")
def _integrate(p, nom, P, st, imu, snx, snP, c):
    """Integrate the nominal state to IMU sample ``c`` (a counter) and extend the interval;
    True when the interval is due for its covariance prediction."""
    st[S_CUR] = c
    i1 = c & p.mb
    i0 = (c - 1) & p.mb
    h = (imu[i1, 0] - imu[i0, 0]) * p.dt
    # tuples, not slices: each array view costs a reference count on the hot path
    p1, v1, q1, dvE, Rm = strapdown(
        (nom[N_P], nom[N_P + 1], nom[N_P + 2]),
        (nom[N_V], nom[N_V + 1], nom[N_V + 2]),
        (nom[N_Q], nom[N_Q + 1], nom[N_Q + 2], nom[N_Q + 3]),
        (nom[N_BG], nom[N_BG + 1], nom[N_BG + 2]),
        (nom[N_BA], nom[N_BA + 1], nom[N_BA + 2]),
        (imu[i0, 1], imu[i0, 2], imu[i0, 3]),
        (imu[i0, 4], imu[i0, 5], imu[i0, 6]),
        (imu[i1, 1], imu[i1, 2], imu[i1, 3]),
        (imu[i1, 4], imu[i1, 5], imu[i1, 6]),
        h,
        p.g,
    )
    for i in range(3):
        nom[N_P + i] = p1[i]
        nom[N_V + i] = v1[i]
        st[S_DV + i] += dvE[i]
    for i in range(4):
        nom[N_Q + i] = q1[i]
    for i in range(9):
        st[S_RM + i] += Rm[i]
    for i in range(3):
        # a sample at its range says only that the truth is at least there: Eq. (S4) of
        # docs/sensors.md clips it
        if abs(imu[i1, 4 + i]) >= p.a_clip:
            st[S_SATA + i] += p.sat_a * h  # Eq. (E14)
        if abs(imu[i1, 1 + i]) >= p.g_clip:
            st[S_SATG + i] += p.sat_g * h  # Eq. (E14)
    st[S_ACT] += h
    st[S_ACN] += 1.0
    # the caller predicts: inlined here, the prediction made every sample's step slower
    return st[S_ACN] >= p.n_pred


@njit(cache=True, inline="always")
def _scalar(p, P, W, st, idx, hv, nh, nu, r):
    """One scalar of Sola Eqs. (274)-(276) with ``H`` nonzero at ``idx[:nh]``; the error
    ``W[1]`` of the fix so far enters the innovation, ``W[0]`` holds ``P H^T``.  Returns
    False if the gate refuses it."""
    for j in range(nh):
        nu -= hv[j] * W[1, idx[j]]
    for i in range(NE):
        s = 0.0
        for j in range(nh):
            s += P[i, idx[j]] * hv[j]
        W[0, i] = s
    S = r
    for j in range(nh):
        S += hv[j] * W[0, idx[j]]
    nis = nu * nu / S
    st[S_NIS] = nis
    if not nis <= p.gate:
        return False
    k = nu / S
    for i in range(NE):
        W[1, i] += W[0, i] * k  # Sola 2017 Eqs. (274)-(275)
    inv = 1.0 / S
    for i in range(NE):
        a = W[0, i] * inv
        for j in range(NE):
            P[i, j] -= a * W[0, j]  # Sola 2017 Eq. (276), (I - K H) P = P - PH PH^T / S
    return True


@njit(cache=True, inline="always")
def _inject(nom, P, W):
    """Sola Eq. (283) and the reset Eqs. (286), (288) of the error ``W[1]``."""
    for i in range(3):
        nom[N_P + i] += W[1, E_P + i]  # Sola 2017 Eq. (283a)
        nom[N_V + i] += W[1, E_V + i]  # Sola 2017 Eq. (283b)
        nom[N_BG + i] += W[1, E_BG + i]  # Sola 2017 Eq. (283e)
        nom[N_BA + i] += W[1, E_BA + i]  # Sola 2017 Eq. (283d)
    q = (nom[N_Q], nom[N_Q + 1], nom[N_Q + 2], nom[N_Q + 3])
    th = (W[1, E_TH], W[1, E_TH + 1], W[1, E_TH + 2])
    qn = qnormalize(qmul(q, qexp(th)))  # Sola 2017 Eq. (283c)
    for i in range(4):
        nom[N_Q + i] = qn[i]
    # Sola 2017 Eq. (288): G_thth = I - [dth / 2]x, applied to the rows then the columns of P
    x, y, z = 0.5 * th[0], 0.5 * th[1], 0.5 * th[2]
    for c in range(NE):
        a, b, d = P[6, c], P[7, c], P[8, c]
        P[6, c] = a + z * b - y * d
        P[7, c] = -z * a + b + x * d
        P[8, c] = y * a - x * b + d
    for r in range(NE):
        a, b, d = P[r, 6], P[r, 7], P[r, 8]
        P[r, 6] = a + z * b - y * d
        P[r, 7] = -z * a + b + x * d
        P[r, 8] = y * a - x * b + d


@njit(cache=True, inline="always")
def _vector_fix(p, ch):
    """Where a position (``CH_POS``) or velocity fix goes: its offsets in the nominal and the
    error state, and its horizontal and vertical noise variances."""
    if ch == CH_POS:
        return N_P, E_P, p.r_ph, p.r_pv
    return N_V, E_V, p.r_vh, p.r_vv


@njit(cache=True, inline="always")
def _fuse(p, nom, P, st, imu, snx, snP, fx, W, m):
    """Fuse the stored fix number ``m`` into the state at its time."""
    if st[S_ACN] > 0.0:  # close the interval at the fix's sample
        _predict(p, nom, P, st, imu, snx, snP)
    j = m & p.mm
    ch = int(fx[j, 1])
    for i in range(NE):
        W[1, i] = 0.0
    one = (1.0, 0.0, 0.0)
    ok = True
    if ch == CH_POS or ch == CH_VEL:
        o, eo, rh, rv = _vector_fix(p, ch)
        for i in range(3):
            nu = fx[j, 2 + i] - nom[o + i]
            r = rh if i < 2 else rv
            ok = _scalar(p, P, W, st, (eo + i, 0, 0), one, 1, nu, r) and ok
    elif ch == CH_BARO:
        nu = fx[j, 2] + st[S_Z0] - nom[N_P + 2]
        ok = _scalar(p, P, W, st, (E_P + 2, 0, 0), one, 1, nu, p.r_baro)
    else:  # heading: d psi / d dth from R_true = R (I + [dth]x), Sola Eq. (239)
        q = (nom[N_Q], nom[N_Q + 1], nom[N_Q + 2], nom[N_Q + 3])
        R = rot(q)
        x, y = R[0], R[3]
        n2 = x * x + y * y
        if n2 > 1e-12:  # body x vertical: the heading is undefined, the fix says nothing
            hv = (0.0, (-x * R[5] + y * R[2]) / n2, (x * R[4] - y * R[1]) / n2)
            nu = wrap(fx[j, 2] - heading(q))
            ok = _scalar(p, P, W, st, (E_TH, E_TH + 1, E_TH + 2), hv, 3, nu, p.r_head)
    _inject(nom, P, W)
    b = S_BAD + ch - 1  # the count is per channel: a heading accepted says nothing of a
    if ok:  # position refused
        st[b] = 0.0
        st[S_KOK + ch - 1] = fx[j, 0]
    else:
        st[b] += 1.0
        st[S_NREF] += 1.0
        if p.max_refused > 0 and st[b] >= p.max_refused and st[S_NRES] < p.max_resets:
            _reset(p, nom, P, st, fx, j, ch)


@njit(cache=True)
def _zero_cross(P, r, var):
    """Row and column ``r`` of ``P`` zero but the variance ``var``: a state reset from a
    fix is independent of everything the filter had (a PSD ``P`` stays PSD)."""
    for i in range(NE):
        P[r, i] = 0.0
        P[i, r] = 0.0
    P[r, r] = var


@njit(cache=True)
def _reset(p, nom, P, st, fx, j, ch):
    """The gate refused ``max_refused`` fixes of channel ``ch`` in a row: the filter, not the
    fix, is lost.  As PX4 EKF2 does when a GNSS fix's fusion has timed out (``gps_control.cpp``:
    ``resetHorizontalPositionToGnss``, ``resetVelocityToGnss`` after ``reset_timeout_max``
    without a fused fix), the state takes the fix: position,
    velocity or height from fix ``j``, its variance the fix's, its correlations zero.  A
    position reset also raises the velocity variance by ``(2 nu / dt_ok)^2`` per axis
    (``nu`` the position innovation, ``dt_ok`` the time since a position fix last passed the
    gate: the velocity error that a constant acceleration error would leave), so the next
    fixes correct the velocity too.  A heading is not reset: its innovation ``nu`` goes into
    the attitude variance about E's z, ``P_th += nu^2 u u^T``, ``u = R^T e3``."""
    st[S_NRES] += 1.0
    st[S_BAD + ch - 1] = 0.0
    since = max((fx[j, 0] - st[S_KOK + ch - 1]) * p.dt, p.dt)
    st[S_KOK + ch - 1] = fx[j, 0]
    if ch == CH_POS or ch == CH_VEL:
        o, eo, rh, rv = _vector_fix(p, ch)
        for i in range(3):
            nu = fx[j, 2 + i] - nom[o + i]
            nom[o + i] = fx[j, 2 + i]  # Eq. (E13): the state takes the fix
            _zero_cross(P, eo + i, rh if i < 2 else rv)
            if ch == CH_POS:
                d = 2.0 * nu / since
                P[E_V + i, E_V + i] += d * d  # Eq. (E13)
    elif ch == CH_BARO:
        nom[N_P + 2] = fx[j, 2] + st[S_Z0]  # Eq. (E13)
        _zero_cross(P, E_P + 2, p.r_baro)
    else:
        q = (nom[N_Q], nom[N_Q + 1], nom[N_Q + 2], nom[N_Q + 3])
        nu = wrap(fx[j, 2] - heading(q))
        R = rot(q)
        for a in range(3):
            for c in range(3):
                P[E_TH + a, E_TH + c] += nu * nu * R[6 + a] * R[6 + c]  # Eq. (E13)


@njit(cache=True, inline="always")
def _store(p, st, fx, ks, ch, a, b, c):
    """Insert a fix into the time-ordered store (by step, then channel)."""
    nm = int(st[S_NM])
    lo = max(0, nm - p.nmb + 1)
    key = ks * 8.0 + ch
    j = nm
    while j > lo:
        i0 = (j - 1) & p.mm
        if fx[i0, 0] * 8.0 + fx[i0, 1] <= key:
            break
        i1 = j & p.mm
        for i in range(5):
            fx[i1, i] = fx[i0, i]
        j -= 1
    i1 = j & p.mm
    fx[i1, 0] = ks
    fx[i1, 1] = ch
    fx[i1, 2] = a
    fx[i1, 3] = b
    fx[i1, 4] = c
    st[S_NM] = nm + 1


@njit(cache=True)
def _replay(p, nom, P, st, imu, snx, snP, fx, W, kmin):
    """Roll back to the last snapshot at or before step ``kmin``, then replay to now."""
    ns = int(st[S_NS])
    nsnap = int(st[S_NSNAP])
    s = nsnap - 1
    lo = max(0, nsnap - p.nb)
    while s >= lo:
        if snx[s & p.mb, 1] <= kmin and snx[s & p.mb, 0] >= ns - p.nb:
            break
        s -= 1
    if s < lo or snx[s & p.mb, 0] < ns - p.nb:
        return False
    i0 = s & p.mb
    c0 = int(snx[i0, 0])
    k0 = snx[i0, 1]
    for i in range(NN):
        nom[i] = snx[i0, 2 + i]
    for i in range(NE):
        for j in range(NE):
            P[i, j] = snP[i0, i, j]
    st[S_NSNAP] = s + 1
    st[S_CUR] = c0
    _open_interval(nom, st)
    nm = int(st[S_NM])
    m = nm
    mlo = max(0, nm - p.nmb)
    while m > mlo and fx[(m - 1) & p.mm, 0] >= k0:
        m -= 1
    for c in range(c0, ns):
        if c > c0:
            if _integrate(p, nom, P, st, imu, snx, snP, c):
                _predict(p, nom, P, st, imu, snx, snP)
        knext = imu[(c + 1) & p.mb, 0] if c + 1 < ns else np.inf
        while m < nm and fx[m & p.mm, 0] < knext:
            _fuse(p, nom, P, st, imu, snx, snP, fx, W, m)
            m += 1
    return True


@njit(cache=True, inline="always")
def _healthy(nom, P):
    for i in range(NN):
        if not math.isfinite(nom[i]):
            return False
    for i in range(NE):
        if not (P[i, i] >= 0.0 and P[i, i] < np.inf):
            return False
    return True
