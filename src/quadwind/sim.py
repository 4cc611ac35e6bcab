"""``simulate(config) -> Result``: the friendly layer around the flight kernel.

:func:`kernel_args` turns a validated :class:`~quadwind.config.Config` into the parameter
bundles of the plant and of the selected models (each model's own ``build``), the log
layout and the initial state; :func:`run_kernel` flies them with the compiled kernel of the
model combination (:mod:`quadwind.dispatch`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from . import address, memory, plugins
from . import metrics as metrics_mod
from .config import Config, ConfigError, config_hash  # noqa: F401  (sim.config_hash)
from .dispatch import (
    announce_if_compiling,
    by_address,
    compile_guard,
    flight_kernel,
    flight_specs,
    prepare,
    sensing_on,
)
from .kernels import log as log_mod
from .kernels.attitude import feedforward_state
from .kernels.params import Aero, Disturbance, Layout, Sim, Vehicle
from .kernels.quat import quat_from_euler
from .kernels.rotors import allocation_matrix, inertia_from_arms
from .kernels.rotors import hover_speed as hover_rotor_speed
from .kernels.sensing import ESTIMATE_COLUMNS, raw_columns
from .kernels.status import STATUS_LAW, STATUS_LAW_NONFINITE, STATUS_OK, STATUS_REASONS
from .models.registry import Context
from .schema import whole_number
from .state import make_state

# --------------------------------------------------------------------------------------
# config -> kernel bundles


def _f3(x) -> tuple:
    return tuple(float(v) for v in x)


def inertia(vc) -> tuple:
    """``J`` of a ``[vehicle]`` section: given, or Eq. (8) from the arms; times the factor."""
    k = vc.inertia_factor
    if vc.inertia:
        return tuple(k * j for j in vc.inertia)
    if vc.geometry != "paper":
        raise ConfigError(
            f"vehicle.inertia is empty: give [Jx, Jy, Jz] (kg m^2) for vehicle.geometry = "
            f"{vc.geometry!r} (Eq. 8 is the paper's layout)"
        )
    return tuple(k * float(j) for j in inertia_from_arms(vc.rotor_mass, vc.a, vc.b))  # Eq. (8)


def geometry(cfg: Config) -> tuple[tuple, tuple]:
    """Rotor positions (B, m) and drag-torque signs from the selected geometry model."""
    geo = cfg.selected("vehicle")
    with plugins.python_code(geo, "build"):
        positions, spin = geo.build(Context(cfg), cfg.models.get(geo.table))
    positions = tuple(_f3(p) for p in positions)
    spin = _f3(spin)
    if len(positions) != len(spin) or len(positions) < 4 or any(len(p) != 3 for p in positions):
        raise ConfigError(
            f"vehicle.geometry = {geo.name!r}: gives {len(positions)} rotor positions and "
            f"{len(spin)} spins; needs (x, y, z) and one spin a rotor, at least 4 rotors"
        )
    return positions, spin


def build_vehicle(cfg: Config) -> Vehicle:
    """The plant: geometry from the selected geometry model, the rest from ``[vehicle]``."""
    vc = cfg.vehicle
    geo = cfg.selected("vehicle")
    positions, spin = geometry(cfg)
    J = np.asarray(inertia(vc), dtype=float)
    A = allocation_matrix(positions, spin, vc.kT, vc.kR)  # Eq. (51)
    # four rotors: the exact inverse; more: the minimum-norm pseudo-inverse
    Ainv = np.linalg.inv(A) if len(spin) == 4 else np.linalg.pinv(A)
    if not np.all(np.isfinite(Ainv)) or np.linalg.matrix_rank(A) < 4:
        raise ConfigError(
            f"vehicle.geometry = {geo.name!r}: the rotors cannot produce every thrust and torque "
            "(the allocation matrix of Eq. 51 has rank < 4)"
        )
    return Vehicle(
        m=float(vc.mass),
        g=float(vc.g),
        J=_f3(J),
        Jinv=_f3(1.0 / J),
        s=positions,
        spin=spin,
        kT=float(vc.kT),
        kR=float(vc.kR),
        Ainv=tuple(_f3(row) for row in Ainv),
        max_rotor_speed=float(vc.max_rotor_speed),
        tau_motor=float(vc.motor_time_constant),
    )


_MODEL_KEYS = ("mass", "g", "kT", "kR", "a", "b", "max_rotor_speed")


def model_config(cfg: Config) -> Config:
    """``cfg`` with ``[vehicle]`` replaced by what the controller believes of it."""
    cm = cfg.controller.model
    over = {k: getattr(cm, k) for k in _MODEL_KEYS if getattr(cm, k) is not None}
    if cm.inertia:
        over.update(inertia=cm.inertia, inertia_factor=1.0)
    if not over:
        return cfg
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, **over))


def build_model_vehicle(cfg: Config, plant: Vehicle | None = None) -> Vehicle:
    """The controller's model of the vehicle: the plant, with ``[controller.model]`` applied."""
    mcfg = model_config(cfg)
    if mcfg is cfg and plant is not None:
        return plant
    return build_vehicle(mcfg)


def model_sets(cfg: Config) -> dict:
    """``{"controller.model.KEY": value}`` for every unset key: the plant's nominal values."""
    vc = cfg.vehicle
    cm = cfg.controller.model
    vals = {f"controller.model.{k}": getattr(vc, k) for k in _MODEL_KEYS if getattr(cm, k) is None}
    if not cm.inertia:
        vals["controller.model.inertia"] = list(inertia(vc))
    return vals


def freeze_model(cfg: Config) -> Config:
    """``cfg`` with every unset ``[controller.model]`` key set to the plant's nominal value.

    A batch freezes its base config before drawing dispersions, so that a dispersed plant
    meets a controller that keeps the nominal model.
    """
    from .config import with_values

    return with_values(cfg, model_sets(cfg))


def build_aero(cfg: Config) -> Aero:
    a = cfg.aero
    kd, kz = float(a.rotor_kd), float(a.rotor_kz)
    return Aero(
        rho=a.rho,
        C_D=a.C_D,
        C_M=a.C_M,
        scale=a.scale,
        # None, not False, when off: the kernels then compile without that code (params.Aero)
        rotor_drag=True if kd != 0.0 or kz != 0.0 else None,
        kd=kd,
        kz=kz,
        moment_by_mass=True if a.moment_divisor == "mass" else None,
        anisotropic=None if all(f == 1.0 for f in a.drag_axes) else True,
        drag_axes=tuple(float(f) for f in a.drag_axes),
        lift=True if a.translational_lift != 0.0 else None,
        kh=float(a.translational_lift),
    )


def build_gusts(cfg: Config) -> np.ndarray:
    """One row ``(t0, T, v_m, dx, dy, dz, full)`` per ``[[gusts]]`` table (E-frame unit ``d``)."""
    rows = []
    for g in cfg.gusts:
        d = np.asarray(g.direction, dtype=float)
        d = d / np.linalg.norm(d)
        rows.append([g.start, g.rise_time, g.amplitude, *d, 1.0 if g.shape == "full" else 0.0])
    return np.ascontiguousarray(np.reshape(rows, (len(rows), 7)), dtype=float)


def build_faults(cfg: Config, n_rotors: int) -> np.ndarray:
    """One row ``(rotor, first step, kind, effectiveness)`` per ``[[faults]]`` table."""
    rows = []
    dt = cfg.simulation.dt
    for f in cfg.faults:
        if not 1 <= f.rotor <= n_rotors:
            raise ConfigError(f"faults: rotor = {f.rotor}: the vehicle has rotors 1 .. {n_rotors}")
        step = int(math.ceil(f.time / dt - 1e-9))  # the first step at or after the fault
        rows.append([f.rotor - 1, step, 0.0 if f.kind == "loss" else 1.0, f.effectiveness])
    return np.ascontiguousarray(np.reshape(rows, (len(rows), 4)), dtype=float)


def build_disturbance(cfg: Config) -> Disturbance:
    d = cfg.disturbance
    return Disturbance(
        on=bool(d.enabled),
        D0=_f3(d.D0),
        D1=_f3(d.D1),
        T0=_f3(d.T0),
        T1=_f3(d.T1),
        freq=d.frequency,
        phase=_f3(d.phase),
    )


def build_sim(cfg: Config, angles: bool = True) -> Sim:
    s = cfg.simulation
    rate = cfg.controller.rate
    hold = max(1, int(round(1.0 / (rate * s.dt)))) if rate > 0 else 1
    return Sim(
        dt=s.dt,
        n_steps=s.n_steps,
        hold=hold,
        log_every=s.log_every,
        max_pos_error=s.max_position_error,
        max_rate=s.max_body_rate,
        angles=angles,
    )


def build_model(cfg: Config, family: str, plant=None, model=None):
    """The parameter bundle of the model ``cfg`` selects in ``family``."""
    spec = cfg.selected(family)
    with plugins.python_code(spec, "build"):
        bundle = spec.build(Context(cfg, plant, model), cfg.models.get(spec.table))
    if not spec.source.get("builtin", True):
        import numba

        try:  # the kernel's argument: a bundle numba cannot type fails its compile, obscurely
            numba.typeof(bundle)
        except ValueError:
            raise ConfigError(
                f"plug-in {spec.source.get('file')}: {spec.family} model {spec.name!r}: build "
                f"returned a {type(bundle).__name__}; it must return a NamedTuple of floats, "
                "ints, bools and tuples of floats"
            ) from None
    return bundle


def hover_speed(cfg: Config) -> float:
    """The plant's hover rotor speed ``sqrt(m g / (n kT))`` (Eqs. 9, 12)."""
    v = cfg.vehicle
    return float(hover_rotor_speed(v.mass, v.g, v.kT, len(geometry(cfg)[1])))


def columns(cfg: Config) -> tuple:
    """The logged columns of ``cfg``'s runs: ``(name, unit, description)``, in row order."""
    n = len(geometry(cfg)[1])
    out = log_mod.core_columns(n)
    for fam in ("controller", "wind", "turbulence"):
        out += tuple(cfg.selected(fam).columns)
    if cfg.gusts:
        out += tuple((f"gust_{a}", "m/s", f"discrete gusts' wind, E {a}") for a in "xyz")
    if cfg.faults:
        out += tuple(
            (f"eta_{i}", "1", f"effectiveness of rotor {i} (1 = healthy)") for i in range(1, n + 1)
        )
    if sensing_on(cfg):
        est = cfg.selected("estimator")
        if not est.exact:
            out += ESTIMATE_COLUMNS + tuple(est.columns)
        if cfg.sensors.log:
            out += raw_columns(n)
    return out


def layout(cfg: Config, n_rotors: int) -> Layout:
    """Where each model's diagnostic columns start in a log row."""
    base = len(log_mod.core_columns(n_rotors))
    nc, nw, nt = (len(cfg.selected(f).columns) for f in ("controller", "wind", "turbulence"))
    end = base + nc + nw + nt
    gust = end
    end += 3 if cfg.gusts else 0
    fault = end
    end += n_rotors if cfg.faults else 0
    end = len(columns(cfg)) if sensing_on(cfg) else end
    return Layout(end, base, nc, base + nc, nw, base + nc + nw, nt, gust, fault)


def build_sensing(cfg: Config, lay: Layout, veh: Vehicle, cveh: Vehicle) -> tuple | None:
    """The sensing loop's argument of the flight kernel, or ``None`` (the exact-state loop).

    ``(sensor bundle, estimator bundle, delay steps, first raw-reading column, first
    estimate-error column, first estimator column)``, a column -1 when not logged.
    """
    delay = cfg.controller.delay
    if not sensing_on(cfg) and delay <= 0:
        return None
    steps = int(round(delay / cfg.simulation.dt))
    if not sensing_on(cfg):
        return (None, None, steps, -1, -1, -1)
    n = len(veh.spin)
    sp = build_model(cfg, "sensors", veh, cveh)
    est = cfg.selected("estimator")
    ep = None if est.exact else build_model(cfg, "estimator", veh, cveh)
    col = lay.ncol - (len(raw_columns(n)) if cfg.sensors.log else 0)
    raw = col if cfg.sensors.log else -1
    if est.exact:
        return (sp, ep, steps, raw, -1, -1)
    first = col - len(ESTIMATE_COLUMNS) - len(est.columns)
    return (sp, ep, steps, raw, first, first + len(ESTIMATE_COLUMNS))


class KernelArgs(NamedTuple):
    """Everything the flight kernel needs but the noise and the log."""

    veh: Vehicle
    cveh: Vehicle
    aero: Aero
    dist: Disturbance
    sim: Sim
    lay: Layout
    cp: tuple
    mem0: tuple
    tp: tuple
    wp: tuple
    qp: tuple
    x0: np.ndarray
    Om0: np.ndarray
    gusts: np.ndarray | None  # None: no [[gusts]]
    faults: np.ndarray | None  # None: no [[faults]]
    sense: tuple | None = None  # None: the exact-state loop (build_sensing)


def initial_state(cfg: Config, veh: Vehicle, tp) -> np.ndarray:
    """Initial state vector: from ``[initial]``, or the path's feed-forward state at t = 0."""
    ini = cfg.initial
    if ini.on_path:
        rd, psi = cfg.selected("trajectory").desired(tp, 0.0)
        q_ff, wd, _wdd, _c, _s, _iq = feedforward_state(rd, psi, veh.m, veh.g, True)
        return make_state(rd[0], rd[1], q_ff, wd)
    e = [math.radians(a) for a in ini.euler_deg]
    q = quat_from_euler(e[0], e[1], e[2])
    return make_state(ini.position, ini.velocity, q, ini.rates)


def kernel_args(cfg: Config, angles: bool = True) -> KernelArgs:
    """The bundles of the plant and the selected models, the layout and the initial state.

    ``angles=False``: the kernel leaves the Euler-angle columns NaN (see :func:`run_kernel`).
    """
    veh = build_vehicle(cfg)
    n = len(veh.spin)
    hov = hover_rotor_speed(veh.m, veh.g, veh.kT, n)
    if cfg.controller.kind != "none" and veh.max_rotor_speed < hov:
        raise ConfigError(
            f"vehicle.max_rotor_speed = {veh.max_rotor_speed}: below the hover speed "
            f"{hov:.1f} rad/s, the vehicle cannot fly; must be >= {hov:.1f}"
        )
    cveh = build_model_vehicle(cfg, veh)
    if len(cveh.spin) != n:
        raise ConfigError(
            f"controller.model: its geometry has {len(cveh.spin)} rotors, the plant {n}"
        )
    cspec = cfg.selected("controller")
    cp = build_model(cfg, "controller", veh, cveh)
    with plugins.python_code(cspec, "memory"):
        mem0 = cspec.memory(cp) if callable(cspec.memory) else cspec.memory
        mem0 = tuple(float(v) for v in mem0)
    tp = build_model(cfg, "trajectory", veh, cveh)
    lay = layout(cfg, n)
    return KernelArgs(
        veh=veh,
        cveh=cveh,
        aero=build_aero(cfg),
        dist=build_disturbance(cfg),
        sim=build_sim(cfg, angles),
        lay=lay,
        cp=cp,
        mem0=mem0,
        tp=tp,
        wp=build_model(cfg, "wind", veh, cveh),
        qp=build_model(cfg, "turbulence", veh, cveh),
        x0=initial_state(cfg, veh, tp),
        Om0=np.full(n, hov),
        # None when there are none: the flight kernel then compiles without the event code
        # (kernels.loop.has_rows)
        gusts=build_gusts(cfg) if cfg.gusts else None,
        faults=build_faults(cfg, n) if cfg.faults else None,
        sense=build_sensing(cfg, lay, veh, cveh),
    )


def check(cfg: Config, max_memory: int | None = None, flight_log: bool = True) -> Config:
    """Refuse a config whose derived quantities make no flight: build every bundle once.

    The config layer validates each value on its own; this checks what follows from them
    together (the rotor geometry, the allocation, the hover speed against the rotor limit,
    each model's own ``build``, the log's memory against ``max_memory`` bytes or the memory
    available; not with ``flight_log=False``: the caller does not fly), before any flight.
    Returns ``cfg``.
    """
    check_replay_memory(cfg, max_memory)
    if flight_log:
        check_memory(cfg, max_memory=max_memory)
    kernel_args(cfg)
    return cfg


def check_replay_memory(cfg: Config, max_memory: int | None = None) -> int:
    """Refuse a measured-wind file too large to read into memory; return the bytes needed.

    The estimate comes from the file's size (or a Parquet file's metadata), before it is
    read: a count of its lines read the whole file, and a 2-GB line of it at once.
    """
    if not cfg.wind.replay or cfg.selected("wind").name != "replay":
        return 0
    from .models.wind.replay import memory_needed

    need, rows, cols = memory_needed(cfg.wind.replay)
    limit, where = memory.budget(max_memory)
    if limit is not None and need > limit:
        raise ConfigError(
            f"wind.replay = {cfg.wind.replay!r}: reading it needs about {memory.fmt(need)} "
            f"(up to {rows:,} samples x {cols} columns), more than {memory.fmt(limit)} ({where}); "
            "thin the record (fewer samples) or cut it to the flight"
        )
    return need


def check_memory(cfg: Config, copies: int = 1, max_memory: int | None = None) -> int:
    """Refuse a flight whose log (``copies`` of it) does not fit; return the bytes needed."""
    return memory.check_log(
        n_log_rows(cfg), len(columns(cfg)), copies, max_memory, cfg.simulation.log_every
    )


def load(
    source: str,
    sets: list[str] | None = None,
    *,
    max_memory: int | None = None,
    flight_log: bool = True,
    **kwargs,
) -> Config:
    """:func:`quadwind.config.load`, then :func:`check`: a config that can fly."""
    from .config import load as load_config

    cfg = load_config(source, sets, **kwargs)
    return check(cfg, max_memory=max_memory, flight_log=flight_log)


def turbulence_rng(cfg: Config, seed_seq: np.random.SeedSequence | None = None):
    """The generator of a run's turbulence normals, and its one-row buffer ``(1, dim)``.

    ``SeedSequence(seed)`` -> PCG64, drawn inside the kernel a row a step: the same numbers as
    :func:`turbulence_noise`, without a ``(n_steps + 1, dim)`` array.
    """
    ss = seed_seq if seed_seq is not None else np.random.SeedSequence(cfg.simulation.seed)
    return np.random.Generator(np.random.PCG64(ss)), np.zeros((1, cfg.selected("turbulence").noise))


#: The sensors' stream: a child of the run's ``SeedSequence`` by this spawn key, so the
#: turbulence's numbers (the run's own stream) are those of a flight without sensors.
SENSOR_STREAM = 0x5E5


def sensor_rng(cfg: Config, seed_seq: np.random.SeedSequence | None = None):
    """The sensors' ``numpy.random.Generator`` of a run, or ``None`` without sensors."""
    if not sensing_on(cfg):
        return None
    ss = seed_seq if seed_seq is not None else np.random.SeedSequence(cfg.simulation.seed)
    child = np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, SENSOR_STREAM))
    return np.random.Generator(np.random.PCG64(child))


def turbulence_noise(cfg: Config, seed_seq: np.random.SeedSequence | None = None):
    """All the standard normals of a run's turbulence at once: ``(n_steps + 1, model.noise)``.

    What the kernel draws row by row (:func:`turbulence_rng`); for tests and analysis.

    A pure function of the seed (``numpy.random.SeedSequence`` -> PCG64): the same seed
    gives the same wind whatever the logging grid.
    """
    dim = cfg.selected("turbulence").noise
    if not (cfg.wind.enabled and cfg.turbulence.enabled):
        return np.zeros((1, dim))
    ss = seed_seq if seed_seq is not None else np.random.SeedSequence(cfg.simulation.seed)
    rng = np.random.Generator(np.random.PCG64(ss))
    return rng.standard_normal((cfg.simulation.n_steps + 1, dim))


# --------------------------------------------------------------------------------------
# result


@dataclass
class Status:
    """Outcome of a run: ``ok``, ``diverged`` or ``error``, with the time and the reason.

    ``diverged``: a guard stopped the flight at ``time``.  ``error``: a plug-in's compiled
    code raised (the reason names the file, the model and the exception); ``time`` is that
    of the last row logged before it, which the result keeps.
    """

    state: str
    time: float = math.nan
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def __str__(self) -> str:
        if self.ok:
            return "ok"
        if self.state == "error":
            return f"stopped by an error after t = {self.time:.4f} s: {self.reason}"
        return f"diverged at t = {self.time:.4f} s: {self.reason}"


@dataclass
class Result:
    """Logged time series of one run, with named columns and the run's status.

    ``result["x"]`` is one column; ``result.columns`` names them all and ``result.units``
    gives each one's unit.  The properties group them: ``t``, ``position`` (N, 3),
    ``velocity``, ``quaternion`` (N, 4), ``euler`` (roll, pitch, yaw), ``rates``,
    ``rotor_speeds`` (N, n), ``aero_force`` and ``aero_moment`` (body), ``wind_body``,
    ``desired_position``, ``D`` (E) and ``T`` (body).

    ``wall_time`` is the run's seconds; ``timing`` splits them for :func:`simulate`'s runs:
    ``compile_s``, the flight kernel's compile or cache load (0 when it was in memory),
    ``compile`` (``"compiled"``, ``"loaded"`` or ``""``) and ``flight_s``, the rest, the
    flight's own time.
    """

    data: np.ndarray
    config: Config
    status: Status
    wall_time: float = 0.0
    meta: dict = field(default_factory=dict)
    schema: tuple = ()  # (name, unit, description) of every column; default: the config's
    timing: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.schema:
            self.schema = columns(self.config)
        self._index = {c[0]: j for j, c in enumerate(self.schema)}

    @property
    def columns(self) -> tuple:
        return tuple(c[0] for c in self.schema)

    @property
    def units(self) -> dict:
        return {c[0]: c[1] for c in self.schema}

    def __getitem__(self, name: str) -> np.ndarray:
        if not isinstance(name, str):  # res[0:10], res[["x", "y"]]: "unhashable type" before
            raise TypeError(
                f"Result[{name!r}]: a Result is indexed by a column name (Result.columns); "
                "rows are Result.data[rows] or Result.to_pandas().iloc[rows]"
            )
        try:
            j = self._index[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns)}") from None
        return self.data[:, j]

    # without these, ``"x" in res`` and ``list(res)`` fell back to res[0], res[1] ...
    def __contains__(self, name) -> bool:
        return name in self._index

    def __iter__(self):
        return iter(self.columns)

    def _block(self, first: str, n: int) -> np.ndarray:
        j = self._index[first]
        return self.data[:, j : j + n]

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def n_rotors(self) -> int:
        return sum(1 for c in self.schema if c[0].startswith("rotor_cmd_"))

    t = property(lambda self: self["t"])
    position = property(lambda self: self._block("x", 3))
    velocity = property(lambda self: self._block("vx", 3))
    quaternion = property(lambda self: self._block("qw", 4))
    rates = property(lambda self: self._block("p", 3))
    euler = property(lambda self: self._block("roll", 3))
    rotor_speeds = property(lambda self: self._block("rotor_1", self.n_rotors))
    rotor_commands = property(lambda self: self._block("rotor_cmd_1", self.n_rotors))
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
        """The state of the last logged row (position, velocity, quaternion, rates)."""
        if not len(self):  # a plug-in raised before the first row: IndexError, index -1
            raise ValueError(f"final_state: the run logged no row; status: {self.status}")
        return self.data[-1, 1:14].copy()

    @property
    def simulated_time(self) -> float:
        """Seconds flown: the duration, the time a guard stopped a diverged run, or (an
        error) the last logged time.  Not the last row's time for every run: with
        ``log_every`` N the last row may come before the end (a 25-s flight logged every
        3,000 steps said "simulated: 24.00 s")."""
        if self.status.ok:
            return float(self.config.simulation.duration)
        if self.status.state == "diverged" and math.isfinite(self.status.time):
            return float(self.status.time)
        return float(self.data[-1, 0]) if len(self) else 0.0

    @property
    def hover_speed(self) -> float:
        """The plant's hover rotor speed (rad/s), the reference of ``power_ratio``."""
        return hover_speed(self.config)

    def metrics(self, tol: float = 1.0) -> dict:
        """The run's metrics (``docs/metrics.md`` defines each, with its unit)."""
        # a tol <= 0 made every convergence metric NaN without a word; "a" failed in float()
        ok = isinstance(tol, numbers.Real) and not isinstance(tol, bool)
        key = float(tol) if ok else math.nan
        if not (math.isfinite(key) and key > 0):
            raise ConfigError(
                f"metrics(tol={tol!r}): tol is a position error (m) and must be finite and > 0"
            )
        cache = self.__dict__.setdefault("_metrics", {})
        if key not in cache:
            cache[key] = metrics_mod.of_result(self, key)
        return dict(cache[key])

    def headline(self) -> list[str]:
        """Status, simulated time and the headline metrics, a line each."""
        return metrics_mod.headline_lines(self.metrics(), str(self.status), self.simulated_time)

    def _label(self) -> str:
        c = self.config
        name = c.scenario.name or "run"
        return f"{name}: {c.selected('controller').name}, seed {c.simulation.seed}"

    def __repr__(self) -> str:
        lines = self.headline()
        return f"<quadwind.Result {self._label()}; " + "; ".join(lines) + ">"

    def _repr_html_(self) -> str:
        from html import escape

        rows = "".join(
            "<tr><td>{}</td><td>{}</td></tr>".format(*map(escape, ln.split(": ", 1)))
            for ln in self.headline()
        )
        return (
            f"<b>quadwind.Result</b> {escape(self._label())}, {len(self)} rows x "
            f"{len(self.columns)} columns<table>{rows}</table>"
        )

    def to_pandas(self):
        """The time series as a pandas DataFrame; ``df.attrs["units"]`` maps column -> unit.

        ``df.attrs`` also holds ``status`` and ``seed``.  Needs pandas
        (``pip install "quadwind[analysis]"``).
        """
        from .optional import require

        pd = require("pandas", "analysis")
        df = pd.DataFrame(self.data, columns=list(self.columns))
        df.attrs.update(units=self.units, status=str(self.status), seed=self.config.simulation.seed)
        return df

    def save(self, out, *, format: str = "parquet", force: bool = False):
        """Write the run into the folder ``out`` as ``quadwind run --out`` writes it.

        ``timeseries.parquet`` (or ``timeseries.csv`` with ``columns.json`` for
        ``format="csv"``), ``config.toml``, ``meta.json`` and ``metrics.json``;
        :func:`quadwind.read` reads the table back with its units.  A folder that holds
        anything is refused unless ``force`` is true and quadwind wrote it (it is then
        replaced); a file quadwind did not write is never overwritten.  Returns the folder.
        """
        from .output import RUN_FORMATS, write_run  # pyarrow loads only when a run is saved

        if not isinstance(out, str | os.PathLike):
            raise ConfigError(f"Result.save(out={out!r}): out is a folder's path (str or Path)")
        if format not in RUN_FORMATS:
            allowed = ", ".join(map(repr, RUN_FORMATS))
            raise ConfigError(f"Result.save(format={format!r}): allowed: {allowed}")
        if not isinstance(force, bool):
            raise ConfigError(f"Result.save(force={force!r}): allowed: True, False")
        # a refusal names the argument, not the command line's --out and --force ('' is
        # refused as empty, not taken for the working directory as Path('') is)
        return write_run(
            out, self, fmt=format, force=force, command="Result.save", what="Result.save(out)"
        )

    def plot(self, out=None):
        """The standard run figures (path, states, errors, rotors, wind, disturbance).

        Without ``out``: ``{name: matplotlib Figure}`` to show; with ``out`` (a folder): the
        PNG and SVG files written there.  As ``quadwind plot``, it writes only into a new
        folder or one quadwind wrote, and never over a file it did not write.
        """
        from .optional import require
        from .report import runs as run_figures  # a convenience that calls up a layer
        from .report.figures import guest_of_the_user

        require("matplotlib", "plot")  # the pip command, not a ModuleNotFoundError mid-figure

        cols = {c: self.data[:, j] for j, c in enumerate(self.columns)}
        cols["_status"] = self.status.state
        runs = {self._label(): cols}
        with guest_of_the_user():  # the user's backend, figures and style stay
            if out is None:
                return run_figures.figures(runs, self._label())
            from . import outdir

            # it wrote over a user's path.png: the folder is claimed as the CLI's plot claims it
            with outdir.claim(out, "figures", run_figures.is_figure_file, "Result.plot(out)") as (
                where,
                _,
            ):
                return run_figures.standard_figures(runs, self._label(), where)


def status_of(code: int, fail_time: float) -> Status:
    """The :class:`Status` of a kernel's return code."""
    if code == STATUS_OK:
        return Status("ok")
    return Status("diverged", float(fail_time), STATUS_REASONS[code])


def n_log_rows(cfg: Config) -> int:
    return cfg.simulation.n_steps // cfg.simulation.log_every + 1


def run_kernel(
    cfg: Config,
    seed_seq=None,
    log: np.ndarray | None = None,
    angles: bool = True,
    args: KernelArgs | None = None,
    timing: dict | None = None,
):
    """Run the kernel for ``cfg``; return ``(log_rows, status)``. Releases the GIL.

    A plug-in whose compiled code raises in flight gives the rows logged before it and a
    status of ``error`` naming the exception (a plug-in numba cannot compile raises
    :class:`ConfigError`).

    ``angles=False`` leaves the Euler-angle columns (``roll`` .. ``yaw_d``) NaN, for a caller
    that keeps only the metrics (a batch); every other column is the same, bit for bit.
    ``args``: ``kernel_args(cfg, angles)`` built already (a batch whose runs differ only in
    their seed); the kernel does not write into them.
    ``timing``: a dict that gets ``compile_s``, the seconds spent compiling the kernel for
    this call's types or loading it from numba's cache (waiting for another process's
    compile of it included; 0 when it was in memory), ``compile`` (``"compiled"``,
    ``"loaded"`` or ``""``) and ``kernel_s``, the compiled flight's own seconds.
    """
    if args is None:
        args = kernel_args(cfg, angles)
    rng, nbuf = turbulence_rng(cfg, seed_seq)
    if log is None:
        log = np.empty((n_log_rows(cfg), args.lay.ncol))
    law_timing: dict = {}
    fn, fargs = flight(cfg, args, timing=law_timing)
    specs = list(flight_specs(cfg).values())
    users = plugins.user_specs(specs)
    if users:  # the kernel writes a row's time last: a row with its time is whole
        log[:, 0] = math.nan
    call = (*fargs, sensor_rng(cfg, seed_seq), rng, nbuf, log)
    compiled = _with_law(_compile(fn, call, specs), law_timing)
    t1 = time.perf_counter()
    try:
        with plugins.compiling(specs):
            code, nrow, fail_time = fn(*call)
    except plugins.RaisedInFlight as exc:
        # the data flown up to the exception is kept, as a divergence keeps its own
        unwritten = np.flatnonzero(np.isnan(log[:, 0]))
        nrow = int(unwritten[0]) if len(unwritten) else len(log)
        last = float(log[nrow - 1, 0]) if nrow else 0.0
        return log[:nrow], Status("error", last, str(exc))
    if timing is not None:
        timing.update(compiled, kernel_s=time.perf_counter() - t1)
    if code in (STATUS_LAW, STATUS_LAW_NONFINITE):
        return log[:nrow], _law_failed(cfg.selected("controller"), code, fail_time)
    return log[:nrow], status_of(code, fail_time)


def flight(
    cfg: Config,
    args: KernelArgs,
    compile: bool = True,
    timing: dict | None = None,
    announce: bool = True,
):
    """``(kernel, arguments)`` of ``cfg``'s flight: a short-form law called by its address.

    The law is compiled alone (or loaded) here, and its bundle
    (:class:`quadwind.kernels.address.LawByAddress`) takes the place of the controller's
    parameters, its memory an array; ``compile=False``: the arguments' types only (the
    law's address 0).  ``announce``: say on stderr that the law compiles.  A law whose
    parameters cannot cross a buffer, a full-form controller, or a run with numba's JIT off:
    the kernel with the controller in it, and ``args``.
    """
    spec = cfg.selected("controller")
    if not by_address(spec):
        return flight_kernel(cfg), args
    if not address.addressable(args.cp):
        return flight_kernel(cfg, inline=True), args
    bundle = address.law_bundle(
        spec, args.cp, args.cveh, args.mem0, args.lay.n_ctrl, compile, timing, announce
    )
    return flight_kernel(cfg), args._replace(cp=bundle, mem0=np.array(args.mem0, dtype=float))


def law_of(cfg: Config, args: KernelArgs) -> tuple[str | None, bool]:
    """The generated module of ``cfg``'s law compiled alone (``None``: the controller is in
    the kernel), and whether its machine code is in memory or cached."""
    spec = cfg.selected("controller")
    if not by_address(spec) or not address.addressable(args.cp):
        return None, True
    shape = (spec, args.cp, args.cveh, len(args.mem0), args.lay.n_ctrl)
    return address.shim_stem(*shape), address.shim_cached(*shape)


def _with_law(compiled: dict, law: dict) -> dict:
    """The kernel's compile timing with the law's (compiled alone) added to it."""
    if not law.get("law"):
        return compiled
    hows = (compiled["compile"], law["law"])
    how = "compiled" if "compiled" in hows else "loaded"
    return {"compile_s": compiled["compile_s"] + law["law_s"], "compile": how}


def _law_failed(spec, code: int, fail_time: float) -> Status:
    """The status of a flight whose controller law (compiled alone) raised, or whose
    plug-in law returned a non-finite command from a finite state."""
    who = f"controller model {spec.name!r}"
    if not spec.source.get("builtin", True):
        who = f"plug-in {spec.source.get('file')}: {who}"
    what = (
        "its law raised an exception in the flight"
        if code == STATUS_LAW
        else f"its law returned a non-finite thrust, torque or attitude at t = {fail_time:.4f} s "
        "from a finite state"
    )
    hint = "NUMBA_DISABLE_JIT=1 runs it as Python, with a traceback"
    return Status("error", float(fail_time), f"{who}: {what} ({hint})")


def _compile(fn, call: tuple, specs, announce: bool = True) -> dict:
    """Give ``fn`` machine code for the types of ``call`` (compiled, or loaded from numba's
    cache), waiting for another process compiling it; return :func:`run_kernel`'s timing."""
    t0 = time.perf_counter()
    with compile_guard(fn, call):  # another process compiling it: wait, then load
        if announce:
            announce_if_compiling(fn, args=call)
        with plugins.compiling(specs):
            _, how = prepare(fn, call)
    return {"compile_s": time.perf_counter() - t0 if how else 0.0, "compile": how}


def kernel_call(cfg: Config, args: KernelArgs | None = None) -> tuple:
    """``cfg``'s flight kernel and arguments of its types, for a compile without a flight.

    The log is one row: numba's type of an array is its element type, rank and layout, not
    its length, so the kernel compiled for it is the one every flight of ``cfg`` calls.
    """
    if args is None:
        args = kernel_args(cfg)
    log = np.empty((1, args.lay.ncol))
    fn, fargs = flight(cfg, args, compile=False)
    return fn, (*fargs, sensor_rng(cfg), *turbulence_rng(cfg), log)


def compile_kernel(cfg: Config, args: KernelArgs | None = None, announce: bool = True) -> dict:
    """Compile ``cfg``'s flight kernel (or load it from the cache) without flying.

    Parameters
    ----------
    cfg : Config
        A validated configuration; its models and its switches (rotor count, gusts, faults)
        decide which kernel and which of its signatures.
    args : KernelArgs, optional
        ``kernel_args(cfg)`` built already.
    announce : bool
        Say on stderr that a compile starts (:func:`quadwind.dispatch.announce_if_compiling`).

    Returns
    -------
    dict
        ``compile_s`` (0 when the kernel was in memory) and ``compile`` (``"compiled"``,
        ``"loaded"`` or ``""``), as :func:`run_kernel`'s ``timing``.
    """
    if args is None:
        args = kernel_args(cfg)
    law: dict = {}
    # the law alone first (no lock: another law's worker may hold the loop's)
    flight(cfg, args, timing=law, announce=announce)
    fn, call = kernel_call(cfg, args)
    return _with_law(_compile(fn, call, list(flight_specs(cfg).values()), announce), law)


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
        to the divergence, with ``status.state == "diverged"``; one whose plug-in raised in
        flight, what it logged before that, with ``status.state == "error"``.
    """
    if not isinstance(config, Config):
        raise ConfigError(f"simulate() needs a quadwind Config, got {type(config).__name__}")
    if seed is not None:
        # int(seed) took 1.5 as 1 and True as 1: another run than the one asked for
        config = config.replace(**{"simulation.seed": whole_number("seed", seed)})
    check_memory(config)  # a clear refusal, not a MemoryError from the log allocation
    t0 = time.perf_counter()
    timing: dict = {}
    data, status = run_kernel(config, timing=timing)
    wall = time.perf_counter() - t0
    timing = {
        "compile_s": timing.get("compile_s", 0.0),
        "compile": timing.get("compile", ""),
        "flight_s": wall - timing.get("compile_s", 0.0),
    }
    return Result(data=data, config=config, status=status, wall_time=wall, timing=timing)
