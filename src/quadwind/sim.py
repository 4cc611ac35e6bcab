"""``simulate(config) -> Result``: the friendly layer around the flight kernel."""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import codes
from .config import Config, ConfigError
from .kernels import loop
from .kernels.control import feedforward_state
from .kernels.params import (
    MAX_PIECES,
    Aero,
    Control,
    Disturbance,
    Sim,
    Trajectory,
    Vehicle,
    Wind,
)
from .kernels.quat import quat_from_euler
from .kernels.vehicle import allocation_matrix, rotor_positions, spin_signs
from .state import make_state

COLUMN_NAMES = tuple(c[0] for c in loop.COLUMNS)
COLUMN_UNITS = {c[0]: c[1] for c in loop.COLUMNS}
COLUMN_DOCS = {c[0]: c[2] for c in loop.COLUMNS}


# --------------------------------------------------------------------------------------
# config -> kernel bundles


def _tup(x):
    """A float tuple (nested for 2-D input): kernel bundles carry no arrays."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 2:
        return tuple(tuple(float(v) for v in row) for row in a)
    return tuple(float(v) for v in a.ravel())


def _arr(x, shape=None):
    a = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    if shape is not None:
        a = a.reshape(shape)
    return a


def build_vehicle(cfg: Config) -> Vehicle:
    vc = cfg.vehicle
    J = np.asarray(vc.J, dtype=float)
    s = rotor_positions(vc.a, vc.b)
    spin = spin_signs()
    A = allocation_matrix(s, spin, vc.kT, vc.kR)
    return Vehicle(
        m=float(vc.mass),
        g=float(vc.g),
        J=_tup(J),
        Jinv=_tup(1.0 / J),
        s=_tup(s),
        spin=_tup(spin),
        kT=float(vc.kT),
        kR=float(vc.kR),
        A=_tup(A),
        Ainv=_tup(np.linalg.inv(A)),
        max_rotor_speed=float(vc.max_rotor_speed),
        tau_motor=float(vc.motor_time_constant),
    )


def build_aero(cfg: Config) -> Aero:
    a = cfg.aero
    return Aero(rho=a.rho, C_D=a.C_D, C_M=a.C_M, scale=a.scale)


def _schedule_arrays(pieces, factor=1.0):
    """Pad a schedule to MAX_PIECES; the last real piece extends to t = inf.

    The config layer has checked that the schedule covers the run, so extending its last
    piece changes no value inside the run and the padding is never reached.
    """
    n = len(pieces)
    if n > MAX_PIECES:
        raise ConfigError(f"a wind schedule has {n} pieces; at most {MAX_PIECES} are allowed")
    ends = [p.until for p in pieces]
    ends[-1] = math.inf
    v0 = [p.start * factor for p in pieces]
    rate = [p.rate * factor for p in pieces]
    pad = MAX_PIECES - n
    return (
        _tup(ends + [math.inf] * pad),
        _tup(v0 + [v0[-1]] * pad),
        _tup(rate + [0.0] * pad),
    )


def build_wind(cfg: Config) -> Wind:
    w = cfg.wind
    tb = cfg.turbulence
    se, sv, sr = _schedule_arrays(w.speed, w.speed_factor)
    de, dv, dr = _schedule_arrays(w.direction_deg, math.pi / 180.0)
    return Wind(
        enabled=bool(w.enabled),
        z0=w.z0,
        alpha=w.alpha,
        min_height=w.min_height,
        sp_end=se,
        sp_v0=sv,
        sp_rate=sr,
        dir_end=de,
        dir_v0=dv,
        dir_rate=dr,
        turb_on=bool(tb.enabled),
        law=codes.INTENSITY_LAWS[tb.intensity_law],
        v_mode=codes.AIRSPEED_MODES[tb.airspeed],
        v_fixed=tb.airspeed_value,
        v_floor=tb.airspeed_floor,
        turb_scale=tb.scale,
    )


def build_trajectory(cfg: Config) -> Trajectory:
    t = cfg.trajectory
    kind = codes.TRAJECTORIES[t.kind]
    yaw0 = math.radians(t.yaw0_deg)
    if kind == codes.TRAJ_HOVER:
        p = [t.center[0], t.center[1], t.height, yaw0, 0.0, 0.0]
    else:
        p = [t.radius, t.height, t.omega, yaw0, t.center[0], t.center[1]]
    return Trajectory(kind=kind, p=_tup(p))


def build_control(cfg: Config) -> Control:
    c = cfg.controller
    dt = cfg.simulation.dt
    if c.rate > 0:
        hold = max(1, int(round(1.0 / (c.rate * dt))))
    else:
        hold = 1
    rot = cfg.rotors
    hov = cfg.vehicle.hover_speed
    if rot.schedule_t:
        open_t = _arr(rot.schedule_t)
        open_w = _arr(rot.schedule_speeds, (len(rot.schedule_t), 4))
    else:
        speeds = rot.speeds if rot.speeds else (hov,) * 4
        open_t = _arr([0.0])
        open_w = _arr(speeds, (1, 4))
    pd, sm = cfg.pd, cfg.rsmc
    return Control(
        kind=codes.CONTROLLERS[c.kind],
        thrust=codes.THRUST_MODES[c.thrust],
        wd_mode=codes.WD_MODES[c.w_d],
        switch=codes.SWITCHES[c.switch],
        hold=hold,
        Kp_p=_tup(pd.Kp_p),
        Kd_p=_tup(pd.Kd_p),
        Kp_a=_tup(pd.Kp_a),
        Kd_a=_tup(pd.Kd_a),
        eta_p=_tup(sm.eta_p),
        sigma_p=_tup(sm.sigma_p),
        delta_p=_tup(sm.delta_p),
        lambda_p=_tup(sm.lambda_p),
        eta_a=_tup(sm.eta_a),
        sigma_a=_tup(sm.sigma_a),
        delta_a=_tup(sm.delta_a),
        lambda_a=_tup(sm.lambda_a),
        boundary=c.boundary,
        open_t=open_t,
        open_w=open_w,
    )


def build_disturbance(cfg: Config) -> Disturbance:
    d = cfg.disturbance
    return Disturbance(
        on=bool(d.enabled),
        D0=_tup(d.D0),
        D1=_tup(d.D1),
        T0=_tup(d.T0),
        T1=_tup(d.T1),
        freq=d.frequency,
        phase=_tup(d.phase),
    )


def build_sim(cfg: Config) -> Sim:
    s = cfg.simulation
    return Sim(
        dt=s.dt,
        n_steps=s.n_steps,
        log_every=s.log_every,
        max_pos_error=s.max_position_error,
        max_rate=s.max_body_rate,
    )


def initial_state(cfg: Config, veh: Vehicle | None = None, traj: Trajectory | None = None):
    """Initial state vector: from ``[initial]``, or the path's feed-forward state at t = 0."""
    ini = cfg.initial
    if ini.on_path:
        veh = veh or build_vehicle(cfg)
        traj = traj or build_trajectory(cfg)
        rd, _psi, q_ff, wd, _wdd = feedforward_state(traj, 0.0, veh.m, veh.g)
        return make_state(rd[0], rd[1], q_ff, wd)
    e = [math.radians(a) for a in ini.euler_deg]
    q = quat_from_euler(e[0], e[1], e[2])
    return make_state(ini.position, ini.velocity, q, ini.rates)


def kernel_args(cfg: Config):
    """Everything :func:`quadwind.kernels.loop.run_flight` needs except noise and log."""
    veh = build_vehicle(cfg)
    traj = build_trajectory(cfg)
    x0 = initial_state(cfg, veh, traj)
    om0 = np.full(4, cfg.vehicle.hover_speed)
    return (
        veh,
        build_aero(cfg),
        build_wind(cfg),
        build_control(cfg),
        traj,
        build_disturbance(cfg),
        build_sim(cfg),
        x0,
        om0,
    )


def turbulence_noise(cfg: Config, seed_seq: np.random.SeedSequence | None = None):
    """Standard normals driving the Dryden filters: ``(n_steps + 1, 5)``.

    A pure function of the seed (``numpy.random.SeedSequence`` -> PCG64): the same seed
    gives the same wind whatever the logging grid.
    """
    if not (cfg.wind.enabled and cfg.turbulence.enabled):
        return np.zeros((1, 5))
    ss = seed_seq if seed_seq is not None else np.random.SeedSequence(cfg.simulation.seed)
    rng = np.random.Generator(np.random.PCG64(ss))
    return rng.standard_normal((cfg.simulation.n_steps + 1, 5))


def config_hash(cfg: Config) -> str:
    """A stable hash of the fully resolved config (seed included)."""
    text = json.dumps(cfg.to_dict(), sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------
# result


@dataclass
class Status:
    """Outcome of a run: ``ok`` or ``diverged`` with the time and the reason."""

    state: str
    time: float = math.nan
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def __str__(self) -> str:
        if self.ok:
            return "ok"
        return f"diverged at t = {self.time:.4f} s: {self.reason}"


@dataclass
class Result:
    """Logged time series of one run, with named arrays and the run's status.

    ``result["x"]`` is one column; the properties group them: ``t``, ``position`` (N, 3),
    ``velocity``, ``quaternion`` (N, 4), ``euler`` (roll, pitch, yaw), ``rates``,
    ``rotor_speeds`` (N, 4), ``aero_force`` and ``aero_moment`` (body), ``wind_body``,
    ``desired_position``, ``D`` (E) and ``T`` (body).
    """

    data: np.ndarray
    config: Config
    status: Status
    wall_time: float = 0.0
    meta: dict = field(default_factory=dict)

    columns = COLUMN_NAMES
    units = COLUMN_UNITS

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            j = COLUMN_NAMES.index(name)
        except ValueError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(COLUMN_NAMES)}") from None
        return self.data[:, j]

    def _block(self, first: str, n: int) -> np.ndarray:
        j = COLUMN_NAMES.index(first)
        return self.data[:, j : j + n]

    def __len__(self) -> int:
        return self.data.shape[0]

    t = property(lambda self: self["t"])
    position = property(lambda self: self._block("x", 3))
    velocity = property(lambda self: self._block("vx", 3))
    quaternion = property(lambda self: self._block("qw", 4))
    rates = property(lambda self: self._block("p", 3))
    euler = property(lambda self: self._block("roll", 3))
    rotor_speeds = property(lambda self: self._block("rotor_1", 4))
    rotor_commands = property(lambda self: self._block("rotor_cmd_1", 4))
    desired_position = property(lambda self: self._block("x_d", 3))
    desired_euler = property(lambda self: self._block("roll_d", 3))
    wind_body = property(lambda self: self._block("wind_bx", 3))
    relative_wind = property(lambda self: self._block("rel_u", 3))
    aero_force = property(lambda self: self._block("fa_x", 3))
    aero_moment = property(lambda self: self._block("ma_x", 3))
    D = property(lambda self: self._block("D_x", 3))
    T = property(lambda self: self._block("T_x", 3))
    xi = property(lambda self: self._block("xi_x", 3))
    zeta = property(lambda self: self._block("zeta_x", 3))

    @property
    def final_state(self) -> np.ndarray:
        return self.data[-1, 1:14].copy()


def _status_of(code: int, fail_time: float) -> Status:
    if code == codes.STATUS_OK:
        return Status("ok")
    return Status("diverged", float(fail_time), codes.STATUS_REASONS[code])


def n_log_rows(cfg: Config) -> int:
    return cfg.simulation.n_steps // cfg.simulation.log_every + 1


def run_kernel(cfg: Config, seed_seq=None, log: np.ndarray | None = None):
    """Run the kernel for ``cfg``; return ``(log_rows, status)``. Releases the GIL."""
    args = kernel_args(cfg)
    noise = turbulence_noise(cfg, seed_seq)
    if log is None:
        log = np.empty((n_log_rows(cfg), loop.NCOL))
    code, nrow, fail_time = loop.run_flight(*args, noise, log)
    return log[:nrow], _status_of(code, fail_time)


def simulate(config: Config, *, seed: int | None = None) -> Result:
    """Fly one run of ``config`` and return its :class:`Result`.

    Parameters
    ----------
    config : Config
        A validated configuration (see :func:`quadwind.load`).
    seed : int, optional
        Overrides ``config.simulation.seed``.

    Returns
    -------
    Result
        Logged time series and status.  A run that diverges returns what it computed up
        to the divergence, with ``status.state == "diverged"``.
    """
    if not isinstance(config, Config):
        raise ConfigError(f"simulate() needs a quadwind Config, got {type(config).__name__}")
    if seed is not None:
        config = config.replace(**{"simulation.seed": int(seed)})
    t0 = time.perf_counter()
    data, status = run_kernel(config)
    wall = time.perf_counter() - t0
    return Result(data=data, config=config, status=status, wall_time=wall)
