"""A validated config's kernel bundles: the plant, the models' parameters, the layout, the
initial state, and the random streams of a flight.

:func:`kernel_args` turns a validated :class:`~quadwind.config.Config` into the parameter
bundles of the plant and of the selected models (each model's own ``build``), the log
layout and the initial state; :func:`check` and :func:`load` refuse a config that cannot fly
(and estimate its memory) before anything is built.  :mod:`quadwind.sim` flies them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from . import memory, plugins
from .config import Config, ConfigError
from .dispatch import (
    sensing_on,
)
from .kernels import log as log_mod
from .kernels.attitude import feedforward_state
from .kernels.params import Aero, Disturbance, Layout, Sim, Vehicle
from .kernels.quat import quat_from_euler
from .kernels.rotors import allocation_matrix, inertia_from_arms
from .kernels.rotors import hover_speed as hover_rotor_speed
from .kernels.sensing import ESTIMATE_COLUMNS, raw_columns
from .models.registry import Context
from .state import make_state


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


def n_log_rows(cfg: Config) -> int:
    """The rows of a flight's log: the initial state's and one every ``log_every`` steps."""
    return cfg.simulation.n_steps // cfg.simulation.log_every + 1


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
