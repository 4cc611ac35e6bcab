"""A slow, obvious, plain-NumPy reference model of quadwind's physics (the test oracle).

Written from the project's reading of Bae & Kang 2025 (docs/equations.md, docs/interpretations.md),
not from the numba kernels, so that the kernels can be checked against a second,
independent implementation.  Everything here favours being evidently right over being
fast: full 3x3 matrices, skew matrices, Hamilton products written as ``a0 b + b0 a + a x b``,
and one Python-level loop per time step.

What is covered
---------------
* quaternions and rotations (Eqs. 18, 22 with the corrected pitch, 23);
* the vehicle: inertia (Eq. 8), rotor positions, thrust, thrust moment and rotor drag
  torque (Eqs. 10-13), allocation (Eq. 51), aerodynamic force and moment (Eqs. 14-15)
  from the relative wind ``W = R^T (v_wind - v) + w_turb``;
* the mean wind: piecewise-linear speed and direction schedules, power-law shear (Eq. 41);
* the equations of motion (Eqs. 16-21) and classical RK4 with a first-order motor lag;
* the PD (Eqs. 62-63) and RSMC (Eqs. 64-78, docs/interpretations.md form) laws for the hover
  and circle paths, and a closed loop :func:`fly` that mirrors
  ``quadwind.kernels.loop.run_flight`` for every configuration without Dryden turbulence.

Conventions are those of quadwind.state and docs/equations.md: E-frame z up,
``q = [e0, e1, e2, e3]`` scalar first, Hamilton, body-to-earth (``x_E = R(q) x_B``), ``w``
the body rate in B.  The state is ``x = [r (3), v (3), q (4), w (3)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

I3 = np.eye(3)
E3 = np.array([0.0, 0.0, 1.0])

# --------------------------------------------------------------------------------------
# frames and rotations (docs/equations.md, Eqs. 22-23)


def skew(x):
    """The matrix ``x~`` with ``x~ y = x cross y``."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def qmul(a, b):
    """Hamilton product ``a (x) b = [a0 b0 - a.b, a0 b + b0 a + a x b]``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1:] @ b[1:]
    out[1:] = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return out


def qconj(q):
    """Conjugate ``[q0, -q_vec]``."""
    q = np.asarray(q, dtype=float)
    return np.concatenate(([q[0]], -q[1:]))


def rotmat(q):
    """Eq. (23): ``R(q) = (2 e0^2 - 1) I + 2 (e e^T + e0 e~)``, body to earth."""
    q = np.asarray(q, dtype=float)
    e0, e = q[0], q[1:]
    return (2.0 * e0**2 - 1.0) * I3 + 2.0 * (np.outer(e, e) + e0 * skew(e))


def rot_x(a):
    """Elementary rotation about x by ``a`` (active, right-handed)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    """Elementary rotation about y by ``a``."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    """Elementary rotation about z by ``a``."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def axis_quat(axis, angle):
    """Unit quaternion of a rotation by ``angle`` about the unit vector ``axis``."""
    axis = np.asarray(axis, dtype=float)
    return np.concatenate(([math.cos(angle / 2.0)], math.sin(angle / 2.0) * axis))


def quat_from_euler(phi, theta, psi):
    """Quaternion of ``R = Rz(psi) Ry(theta) Rx(phi)``, as a product of axis rotations."""
    qz = axis_quat([0.0, 0.0, 1.0], psi)
    qy = axis_quat([0.0, 1.0, 0.0], theta)
    qx = axis_quat([1.0, 0.0, 0.0], phi)
    return qmul(qz, qmul(qy, qx))


def euler_from_quat(q):
    """Eq. (22), pitch corrected: ``[phi, theta, psi]`` of ``R = Rz(psi) Ry(theta) Rx(phi)``."""
    e0, e1, e2, e3 = (float(c) for c in q)
    phi = math.atan2(2.0 * (e2 * e3 + e0 * e1), 1.0 - 2.0 * (e1**2 + e2**2))
    theta = math.asin(min(1.0, max(-1.0, 2.0 * (e0 * e2 - e1 * e3))))
    psi = math.atan2(2.0 * (e1 * e2 + e0 * e3), 1.0 - 2.0 * (e2**2 + e3**2))
    return np.array([phi, theta, psi])


def qdot(q, w):
    """Eq. (18): ``q' = 1/2 [[0, -w^T], [w, -w~]] q`` for the body rate ``w``."""
    w = np.asarray(w, dtype=float)
    Om = np.zeros((4, 4))
    Om[0, 1:] = -w
    Om[1:, 0] = w
    Om[1:, 1:] = -skew(w)
    return 0.5 * Om @ np.asarray(q, dtype=float)


# --------------------------------------------------------------------------------------
# the vehicle (docs/equations.md, Eqs. 4-13, 51)


def inertia(m_r, a, b):
    """Eq. (8): ``J = diag(4 m_r a^2, 4 m_r b^2, 4 m_r (a^2 + b^2))`` as a 3x3 matrix."""
    return np.diag([4.0 * m_r * a**2, 4.0 * m_r * b**2, 4.0 * m_r * (a**2 + b**2)])


def rotor_positions(a, b):
    """``s_i`` in B: rotor 1 front-right, counter-clockwise seen from above (4x3)."""
    return np.array([[b, -a, 0.0], [b, a, 0.0], [-b, a, 0.0], [-b, -a, 0.0]])


def spin_signs():
    """``(-1)^i`` for i = 1..4, the sign of each rotor's drag torque (Eq. 13)."""
    return np.array([(-1.0) ** i for i in range(1, 5)])


def rotor_wrench(Omega2, s, kT, kR):
    """Eqs. (10)-(13): body thrust ``f_p``, thrust moment ``m_p`` and drag torque ``m_r``."""
    f_p = np.zeros(3)
    m_p = np.zeros(3)
    for i in range(4):
        f_i = np.array([0.0, 0.0, kT * Omega2[i]])  # Eq. (12)
        f_p += f_i  # Eq. (10)
        m_p += np.cross(s[i], f_i)  # Eq. (11)
    m_r = np.array([0.0, 0.0, sum(spin_signs()[i] * kR * Omega2[i] for i in range(4))])
    return f_p, m_p, m_r


def allocation_matrix(s, kT, kR):
    """Eq. (51): rows ``kT [1..]``, ``kT [y_i]``, ``-kT [x_i]``, ``kR [-1, 1, -1, 1]``."""
    return np.array(
        [
            kT * np.ones(4),
            kT * s[:, 1],
            -kT * s[:, 0],
            kR * np.array([-1.0, 1.0, -1.0, 1.0]),
        ]
    )


def allocate(U1, u2, A, max_speed=math.inf):
    """Eq. (53): ``Omega_i = sqrt(max((A^-1 [U1, u2])_i, 0))``, limited to ``max_speed``."""
    om2 = np.linalg.solve(A, np.concatenate(([U1], u2)))
    return np.minimum(np.sqrt(np.maximum(om2, 0.0)), max_speed)


def aero_wrench(W, rho, C_D, C_M, scale=1.0):
    """Eqs. (14)-(15): ``f_a = 1/2 rho C_D |W| W``, ``m_a = 1/2 rho C_M |W| W`` (in B)."""
    W = np.asarray(W, dtype=float)
    n = np.linalg.norm(W)
    return scale * 0.5 * rho * C_D * n * W, scale * 0.5 * rho * C_M * n * W


# --------------------------------------------------------------------------------------
# mean wind (docs/equations.md, Eqs. 39-41) and injected disturbance


def schedule_value(pieces, t):
    """A piecewise-linear schedule of ``(until, start, rate)`` pieces at time ``t``.

    Piece ``k`` covers ``[until_{k-1}, until_k)`` starting from ``until_{-1} = 0``; after
    the last end the last piece continues.
    """
    begin = 0.0
    for k, (until, start, rate) in enumerate(pieces):
        if t < until or k == len(pieces) - 1:
            return start + rate * (t - begin)
        begin = until
    raise AssertionError("empty schedule")


@dataclass
class MeanWind:
    """Mean wind field: ``v_wind = Rz(gamma) [W(z), 0, 0]``, ``W = W_z0 (z/z0)^alpha``."""

    speed: list  # pieces (until, start, rate) of W_z0, m/s
    direction: list  # pieces of gamma, rad
    z0: float
    alpha: float
    min_height: float

    def __call__(self, t, z):
        W0 = schedule_value(self.speed, t)
        gamma = schedule_value(self.direction, t)
        W = W0 * (max(z, self.min_height) / self.z0) ** self.alpha  # Eq. (41)
        return rot_z(gamma) @ np.array([W, 0.0, 0.0])  # Eqs. (39)-(40)


@dataclass
class Injected:
    """``D(t) = D0 + D1 sin(2 pi f t + phase[:3])`` (E, m/s^2); ``T`` likewise (B, rad/s^2)."""

    D0: np.ndarray
    D1: np.ndarray
    T0: np.ndarray
    T1: np.ndarray
    freq: float
    phase: np.ndarray

    def __call__(self, t):
        arg = 2.0 * math.pi * self.freq * t + self.phase
        return self.D0 + self.D1 * np.sin(arg[:3]), self.T0 + self.T1 * np.sin(arg[3:])


# --------------------------------------------------------------------------------------
# parameters


@dataclass
class Params:
    """Everything the equations of motion need (SI units)."""

    m: float
    g: float
    J: np.ndarray  # 3x3
    s: np.ndarray  # 4x3 rotor positions
    kT: float
    kR: float
    rho: float = 1.225
    C_D: float = 1.35
    C_M: float = 0.135
    aero_scale: float = 1.0
    wind: MeanWind | None = None
    injected: Injected | None = None
    tau_motor: float = 0.0
    max_rotor_speed: float = math.inf

    @property
    def A(self):
        return allocation_matrix(self.s, self.kT, self.kR)

    @property
    def hover_speed(self):
        return math.sqrt(self.m * self.g / (4.0 * self.kT))


def _pieces(sched, factor=1.0):
    return [(p.until, p.start * factor, p.rate * factor) for p in sched]


def params_from_config(cfg) -> Params:
    """Build :class:`Params` from a ``quadwind.config.Config`` (reads only its fields)."""
    v = cfg.vehicle
    J = np.diag(v.inertia) if v.inertia else inertia(v.rotor_mass, v.a, v.b)
    wind = None
    if cfg.wind.enabled:
        w = cfg.wind
        wind = MeanWind(
            _pieces(w.speed), _pieces(w.direction_deg, math.pi / 180.0), w.z0, w.alpha, w.min_height
        )
    inj = None
    d = cfg.disturbance
    if d.enabled:
        D0, D1, T0, T1 = (np.array(a, dtype=float) for a in (d.D0, d.D1, d.T0, d.T1))
        inj = Injected(D0, D1, T0, T1, d.frequency, np.array(d.phase, dtype=float))
    return Params(
        m=v.mass,
        g=v.g,
        J=J,
        s=rotor_positions(v.a, v.b),
        kT=v.kT,
        kR=v.kR,
        rho=cfg.aero.rho,
        C_D=cfg.aero.C_D,
        C_M=cfg.aero.C_M,
        aero_scale=cfg.aero.scale,
        wind=wind,
        injected=inj,
        tau_motor=v.motor_time_constant,
        max_rotor_speed=v.max_rotor_speed,
    )


# --------------------------------------------------------------------------------------
# equations of motion (docs/equations.md, Eqs. 16-21)


def relative_wind(x, t, P: Params, turb_B=None):
    """``W = R^T (v_wind - v) + w_turb`` in B."""
    v_wind = P.wind(t, x[2]) if P.wind is not None else np.zeros(3)
    W = rotmat(x[6:10]).T @ (v_wind - x[3:6])
    if turb_B is not None:
        W = W + turb_B
    return W


def rhs(x, t, Omega2, P: Params, turb_B=None):
    """State derivative for squared rotor speeds ``Omega2`` (Eqs. 16-21).

    ``r' = v``; ``m v' = f_g + R f_p + R f_a``; ``q' = 1/2 q (x) (0, w)``;
    ``J w' + w x J w = m_p + m_r + m_a``; plus an injected ``D`` on ``v'`` and ``T`` on
    ``w'`` when configured.
    """
    x = np.asarray(x, dtype=float)
    v, q, w = x[3:6], x[6:10], x[10:13]
    R = rotmat(q)
    f_p, m_p, m_r = rotor_wrench(Omega2, P.s, P.kT, P.kR)
    f_a, m_a = aero_wrench(relative_wind(x, t, P, turb_B), P.rho, P.C_D, P.C_M, P.aero_scale)
    f_g = np.array([0.0, 0.0, -P.m * P.g])  # Eq. (9)
    D = np.zeros(3)
    T = np.zeros(3)
    if P.injected is not None:
        D, T = P.injected(t)
    vdot = (f_g + R @ f_p + R @ f_a) / P.m + D
    wdot = np.linalg.solve(P.J, m_p + m_r + m_a - np.cross(w, P.J @ w)) + T
    return np.concatenate((v, vdot, qdot(q, w), wdot))


def motor_speed(Om0, Omc, h, tau):
    """Exact solution of ``tau Omega' = Omega_c - Omega`` after ``h`` s (ideal if tau = 0)."""
    if tau <= 0.0:
        return np.array(Omc, dtype=float)
    return Omc + (Om0 - Omc) * math.exp(-h / tau)


def rk4_step(x, t, dt, Om0, Omc, P: Params, turb_B=None):
    """One classical RK4 step (rotor speeds follow the motor lag), then ``q / |q|``."""
    O1 = motor_speed(Om0, Omc, 0.0, P.tau_motor) ** 2
    Oh = motor_speed(Om0, Omc, dt / 2.0, P.tau_motor) ** 2
    O2 = motor_speed(Om0, Omc, dt, P.tau_motor) ** 2
    k1 = rhs(x, t, O1, P, turb_B)
    k2 = rhs(x + dt / 2.0 * k1, t + dt / 2.0, Oh, P, turb_B)
    k3 = rhs(x + dt / 2.0 * k2, t + dt / 2.0, Oh, P, turb_B)
    k4 = rhs(x + dt * k3, t + dt, O2, P, turb_B)
    xn = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[6:10] /= np.linalg.norm(xn[6:10])
    return xn


# --------------------------------------------------------------------------------------
# path and controllers (docs/equations.md, Eqs. 24-37, 52, 62-78)


def path(cfg, t):
    """``(r_d, r_d', r_d'', psi_d)`` of the configured trajectory (Eqs. 79-80)."""
    tr = cfg.trajectory
    psi0 = math.radians(tr.yaw0_deg)
    cx, cy = tr.center
    R, w, z = tr.radius, tr.omega, tr.height
    if tr.kind == "hover":
        return np.array([cx, cy, z]), np.zeros(3), np.zeros(3), psi0
    if tr.kind == "circle":
        c, s = math.cos(w * t), math.sin(w * t)
        rd = np.array([cx + R * c, cy + R * s, z])
        return rd, R * w * np.array([-s, c, 0.0]), -R * w * w * np.array([c, s, 0.0]), w * t + psi0
    if tr.kind == "figure8":
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        rd = np.array([cx + R * s1, cy + R / 2 * s2, z])
        vd = np.array([R * w * c1, R * w * c2, 0.0])
        ad = np.array([-R * w * w * s1, -2.0 * R * w * w * s2, 0.0])
        return rd, vd, ad, psi0
    raise NotImplementedError(tr.kind)


def desired_attitude(f, psi):
    """``q_d = i (x) w``: yaw ``psi`` then the minimal tilt putting body z along ``f``.

    With ``a = Rz(psi)^T f`` and ``U = |f|``: ``w = [U + a3, -a2, a1, 0] / sqrt(2 U (U + a3))``.
    """
    a = rot_z(psi).T @ f
    U = float(np.linalg.norm(f))
    w = np.array([U + a[2], -a[1], a[0], 0.0]) / math.sqrt(2.0 * U * (U + a[2]))
    return qmul(axis_quat(E3, psi), w), U


def feedforward(cfg, t, P: Params):
    """Feed-forward attitude ``q_ff``, body rate ``w_d`` and ``w_d'`` of the path.

    Hover: level at the heading, ``w_d = w_d' = 0``.  Circle: the thrust ``m r_d'' - f_g``
    is constant in the frame yawed by ``psi_d = omega0 t + psi0``, so the tilt is constant,
    ``q_ff = qz(psi_d) (x) w`` turns at ``omega0`` about E z and ``w_d = R(w)^T [0, 0, omega0]``,
    ``w_d' = 0`` (docs/interpretations.md: ``omega0 [0, sin phi_d, cos phi_d]`` for
    ``psi0 = pi/2``).
    """
    rd, vd, ad, psi = path(cfg, t)
    f = P.m * ad + np.array([0.0, 0.0, P.m * P.g])
    q_ff, _ = desired_attitude(f, psi)
    kind = cfg.trajectory.kind
    if kind == "hover":
        return q_ff, np.zeros(3), np.zeros(3)
    if kind == "circle":
        tilt = qmul(qconj(axis_quat(E3, psi)), q_ff)
        return q_ff, rotmat(tilt).T @ (cfg.trajectory.omega * E3), np.zeros(3)
    raise NotImplementedError(f"oracle has no analytic feed-forward rate for {kind!r}")


def _switch(x, cfg):
    if cfg.controller.switch == "sgn":
        return np.sign(x)
    return np.tanh(x / cfg.controller.boundary)


class Controller:
    """PD (Eqs. 62-63) or RSMC (Eqs. 64-78) with the corrections of docs/interpretations.md;
    keeps the memory of the numerical ``w_d`` option."""

    def __init__(self, cfg, P: Params):
        self.cfg = cfg
        self.P = P
        self.A = P.A
        self.prev = None  # (t, q_d, w_d) of the previous call, numerical w_d
        self.ncalls = 0

    def desired_rates(self, t, qd):
        mode = self.cfg.controller.w_d
        if mode == "feedforward":
            _, wd, wdd = feedforward(self.cfg, t, self.P)
        elif mode == "zero":
            wd, wdd = np.zeros(3), np.zeros(3)
        else:  # backward differences of q_d between calls
            wd, wdd = np.zeros(3), np.zeros(3)
            if self.ncalls >= 1:
                tp, qp, wp = self.prev
                h = t - tp
                dq = qmul(qconj(qp), qd)
                wd = 2.0 * (1.0 if dq[0] >= 0 else -1.0) * dq[1:] / h
                if self.ncalls >= 2:
                    wdd = (wd - wp) / h
            self.prev = (t, qd, wd)
            self.ncalls += 1
        return wd, wdd

    def __call__(self, x, t):
        """Rotor speeds and diagnostics ``(Omega, info)`` at state ``x`` and time ``t``."""
        cfg, P = self.cfg, self.P
        m, J = P.m, P.J
        r, v, q, w = x[0:3], x[3:6], x[6:10], x[10:13]
        rd, vd, ad, psi = path(cfg, t)
        re, ve = r - rd, v - vd  # Eqs. (24)-(25)
        xi = np.zeros(3)
        zeta = np.zeros(3)
        if cfg.controller.kind == "rsmc":
            s = cfg.rsmc
            Lp = np.diag(s.lambda_p)
            xi = ve + Lp @ re  # Eq. (64)
            sw = _switch(xi, cfg)
            Ke, Ks, Kd = np.diag(s.eta_p), np.diag(s.sigma_p), np.diag(s.delta_p)
            u1 = m * (ad - Lp @ ve - Ke @ sw - Ks @ xi - Kd @ sw)  # Eq. (70)
        else:
            u1 = m * (-np.diag(cfg.pd.Kp_p) @ re - np.diag(cfg.pd.Kd_p) @ ve)  # Eq. (62)
        f = u1 - np.array([0.0, 0.0, -m * P.g])  # f = u1 - f_g
        qd, U1 = desired_attitude(f, psi)
        R = rotmat(q)
        if cfg.controller.thrust == "projected":
            U1 = max(float(f @ R[:, 2]), 0.0)
        wd, wdd = self.desired_rates(t, qd)
        qe = qmul(qconj(qd), q)  # Eq. (33)
        p0, p = qe[0], qe[1:]
        Re = rotmat(qd).T @ R  # Eq. (32)
        we = w - Re.T @ wd  # Eq. (34)
        sg = -1.0 if p0 < 0 else 1.0
        if cfg.controller.kind == "rsmc":
            s = cfg.rsmc
            La = np.diag(s.lambda_a)
            zeta = we + sg * La @ p  # Eq. (72)
            sz = _switch(zeta, cfg)
            acc = (
                -np.diag(s.eta_a) @ sz
                - np.diag(s.sigma_a) @ zeta
                - np.diag(s.delta_a) @ sz
                - 0.5 * sg * La @ ((p0 * I3 + skew(p)) @ we)
                + Re.T @ wdd
                - np.cross(we, Re.T @ wd)
            )
            u2 = J @ acc + np.cross(w, J @ w)  # Eq. (78), docs/interpretations.md form
        else:
            u2 = J @ (-sg * np.diag(cfg.pd.Kp_a) @ p - np.diag(cfg.pd.Kd_a) @ we)  # Eq. (63)
        Om = allocate(U1, u2, self.A, P.max_rotor_speed)
        return Om, {"rd": rd, "qd": qd, "U1": U1, "u2": u2, "xi": xi, "zeta": zeta}


def open_loop(cfg, t, P: Params):
    """The ``[rotors]`` schedule at time ``t`` (zero-order hold; empty = hover speed)."""
    rot = cfg.rotors
    if rot.schedule_t:
        k = max(i for i, ts in enumerate(rot.schedule_t) if ts <= t)
        Om = np.array(rot.schedule_speeds[k], dtype=float)
    elif rot.speeds:
        Om = np.array(rot.speeds, dtype=float)
    else:
        Om = np.full(4, P.hover_speed)
    return np.minimum(Om, P.max_rotor_speed)


def initial_state(cfg, P: Params):
    """``x(0)`` from ``[initial]``, or on the path's feed-forward state."""
    ini = cfg.initial
    if ini.on_path:
        rd, vd, _, _ = path(cfg, 0.0)
        q_ff, wd, _ = feedforward(cfg, 0.0, P)
        return np.concatenate((rd, vd, q_ff, wd))
    q = quat_from_euler(*(math.radians(a) for a in ini.euler_deg))
    return np.concatenate((ini.position, ini.velocity, q / np.linalg.norm(q), ini.rates))


# --------------------------------------------------------------------------------------
# closed loop


@dataclass
class Flight:
    """Logged rows of :func:`fly` (one per ``log_every`` steps)."""

    t: np.ndarray  # (N,)
    x: np.ndarray  # (N, 13) states
    rotor: np.ndarray  # (N, 4) actual rotor speeds
    rotor_cmd: np.ndarray  # (N, 4) commanded rotor speeds
    U1: np.ndarray  # (N,) total thrust command (0 open loop)
    u2: np.ndarray  # (N, 3) body torque command
    xi: np.ndarray  # (N, 3)
    zeta: np.ndarray  # (N, 3)
    status: str = "ok"  # or "position", "rate", "nonfinite"
    fail_time: float = math.nan


def fly(cfg, n_steps=None) -> Flight:
    """Fly ``cfg`` (a ``quadwind.config.Config``) in plain NumPy, mirroring ``run_flight``.

    Parameters
    ----------
    cfg : quadwind.config.Config
        Any open-loop (``controller.kind = "none"``) configuration, or PD / RSMC on the
        hover or circle path (any figure-8 with ``w_d = "zero"`` or ``"numerical"``).
        Dryden turbulence is not modelled: it must be off (or ``turbulence.scale = 0``).
    n_steps : int, optional
        Number of RK4 steps; default ``cfg.simulation.n_steps``.

    Returns
    -------
    Flight
        The logged rows; on a guard the rows up to the failing state are kept.

    Notes
    -----
    Step ``k`` at ``t_k = k dt``: the controller sees ``x_k`` (every ``hold`` steps), the
    row of ``t_k`` is logged, the guards check ``x_k``, then RK4 advances to ``x_{k+1}``.
    """
    if cfg.wind.enabled and cfg.turbulence.enabled and cfg.turbulence.scale != 0.0:
        raise NotImplementedError("the oracle has no Dryden turbulence; disable it")
    P = params_from_config(cfg)
    sim = cfg.simulation
    dt = sim.dt
    n = sim.n_steps if n_steps is None else int(n_steps)
    rate = cfg.controller.rate
    hold = max(1, int(round(1.0 / (rate * dt)))) if rate > 0 else 1
    ctrl = Controller(cfg, P) if cfg.controller.kind != "none" else None
    x = initial_state(cfg, P)
    Om = np.full(4, P.hover_speed)
    Omc = Om.copy()
    info = {"U1": 0.0, "u2": np.zeros(3), "xi": np.zeros(3), "zeta": np.zeros(3)}
    rows = {k: [] for k in ("t", "x", "rotor", "rotor_cmd", "U1", "u2", "xi", "zeta")}
    status, fail_time = "ok", math.nan
    for k in range(n + 1):
        t = k * dt
        if k % hold == 0:
            if ctrl is None:
                Omc = open_loop(cfg, t, P)
                rd = path(cfg, t)[0]
            else:
                Omc, info = ctrl(x, t)
                rd = info["rd"]
        if P.tau_motor <= 0.0:
            Om = Omc
        if k % sim.log_every == 0:
            for key, val in (("t", t), ("x", x), ("rotor", Om), ("rotor_cmd", Omc)):
                rows[key].append(np.copy(val))
            for key in ("U1", "u2", "xi", "zeta"):
                rows[key].append(np.copy(info[key]))
        if np.linalg.norm(x[0:3] - rd) > sim.max_position_error:
            status, fail_time = "position", t
            break
        if np.linalg.norm(x[10:13]) > sim.max_body_rate:
            status, fail_time = "rate", t
            break
        if k == n:
            break
        xn = rk4_step(x, t, dt, Om, Omc, P)
        if not np.all(np.isfinite(xn)):
            status, fail_time = "nonfinite", t + dt
            break
        Om = motor_speed(Om, Omc, dt, P.tau_motor)
        x = xn
    return Flight(**{k: np.array(v) for k, v in rows.items()}, status=status, fail_time=fail_time)
