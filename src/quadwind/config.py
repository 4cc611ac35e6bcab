"""Validated simulation configuration: frozen dataclasses, TOML files, ``--set`` overrides.

A configuration is a TOML document with the sections below (every key optional; the
defaults are the paper's values where the paper gives one).  ``base = "paper-s1"`` at the
top of a file starts from a built-in scenario (or another file) and overrides it.  Unknown
sections and keys are errors that name the key and list the valid ones.

========================  ==================================================================
section                   what it holds
========================  ==================================================================
``[scenario]``            ``name``, ``description`` (metadata, copied into results)
``[vehicle]``             mass, rotor mass, arms, rotor coefficients, limits (Table 1)
``[aero]``                air density, drag and moment coefficients, ``scale`` (Eqs. 14-15)
``[wind]``                mean wind: speed and direction schedules, shear (Eqs. 39-41)
``[turbulence]``          Dryden options (Eqs. 42-50)
``[simulation]``          ``dt``, ``duration``, ``seed``, logging, divergence guards
``[initial]``             initial state, or ``on_path = true``
``[controller]``          ``kind`` and interpretation options
``[pd]``, ``[rsmc]``      gains (Tables 2 and 3), scalar or per-axis ``[x, y, z]``
``[trajectory]``          desired path (Eqs. 79-80)
``[rotors]``              open-loop rotor speeds (``controller.kind = "none"``)
``[disturbance]``         a known injected disturbance (for tests and studies)
``[dispersions]``         per-run random parameters of a batch (see :mod:`quadwind.batch`)
========================  ==================================================================
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from . import codes


class ConfigError(ValueError):
    """A configuration value, key or file is invalid; the message names it."""


# --------------------------------------------------------------------------------------
# field helpers


def _f(default, kind="float", check=None, doc="", choices=None, n=None):
    meta = {"kind": kind, "check": check, "doc": doc, "choices": choices, "n": n}
    if isinstance(default, list | dict):
        return field(default_factory=lambda d=default: d, metadata=meta)
    return field(default=default, metadata=meta)


def _pos(v):
    return None if v > 0 else "must be > 0"


def _nonneg(v):
    return None if v >= 0 else "must be >= 0"


def _finite(v):
    return None if math.isfinite(v) else "must be finite"


def _posfinite(v):
    return None if (math.isfinite(v) and v > 0) else "must be finite and > 0"


def _nonnegfinite(v):
    return None if (math.isfinite(v) and v >= 0) else "must be finite and >= 0"


def _all(check):
    def inner(vals):
        for x in vals:
            msg = check(x)
            if msg:
                return msg
        return None

    return inner


# --------------------------------------------------------------------------------------
# sections


@dataclass(frozen=True)
class ScenarioMeta:
    name: str = _f("custom", "str", doc="scenario id")
    version: int = _f(1, "int", check=_pos, doc="scenario version")
    description: str = _f("", "str", doc="free text")


@dataclass(frozen=True)
class VehicleConfig:
    mass: float = _f(135.0, check=_posfinite, doc="total mass m, kg (Table 1)")
    rotor_mass: float = _f(15.0, check=_posfinite, doc="rotor mass m_r, kg (Table 1, Eq. 8)")
    a: float = _f(0.35, check=_posfinite, doc="lateral arm a (rotor |y|), m (Table 1)")
    b: float = _f(0.55, check=_posfinite, doc="longitudinal arm b (rotor |x|), m (Table 1)")
    kT: float = _f(0.0047, check=_posfinite, doc="thrust coefficient, N s^2 (Table 1)")
    kR: float = _f(3.93e-4, check=_posfinite, doc="rotor drag-torque coefficient, N m s^2")
    g: float = _f(9.81, check=_posfinite, doc="gravity, m/s^2 (not in the paper)")
    inertia: tuple = _f(
        [], "floatlist", check=_all(_posfinite), doc="[Jx, Jy, Jz] kg m^2; empty = Eq. 8"
    )
    inertia_factor: float = _f(1.0, check=_posfinite, doc="multiplies J (for dispersions)")
    max_rotor_speed: float = _f(math.inf, check=_pos, doc="rotor speed limit, rad/s (inf = none)")
    motor_time_constant: float = _f(
        0.0, check=_nonnegfinite, doc="first-order motor lag, s (0 = ideal, the paper)"
    )

    def __post_init__(self):
        if len(self.inertia) not in (0, 3):
            raise ConfigError(
                f"vehicle.inertia = {list(self.inertia)}: must be empty (Eq. 8) or [Jx, Jy, Jz]"
            )

    @property
    def J(self) -> tuple[float, float, float]:
        k = self.inertia_factor
        if self.inertia:
            return tuple(k * j for j in self.inertia)
        from .kernels.vehicle import inertia_from_arms  # Eq. (8), the one implementation

        return tuple(k * float(j) for j in inertia_from_arms(self.rotor_mass, self.a, self.b))

    @property
    def hover_speed(self) -> float:
        from .kernels.vehicle import hover_speed  # the one implementation

        return float(hover_speed(self.mass, self.g, self.kT))


@dataclass(frozen=True)
class AeroConfig:
    rho: float = _f(1.225, check=_posfinite, doc="air density, kg/m^3")
    C_D: float = _f(1.35, check=_nonnegfinite, doc="drag coefficient (Eq. 14; carries area)")
    C_M: float = _f(0.135, check=_nonnegfinite, doc="moment coefficient (Eq. 15)")
    scale: float = _f(1.0, check=_nonnegfinite, doc="multiplies f_a and m_a: 1 = paper, 0 = off")


@dataclass(frozen=True)
class Piece:
    """One piece of a schedule: constant, or linear from ``start`` at slope ``rate``."""

    until: float
    start: float
    rate: float


@dataclass(frozen=True)
class WindConfig:
    enabled: bool = _f(False, "bool", doc="mean wind and turbulence on")
    speed: tuple = _f(
        0.0, "schedule", doc="W_z0(t), m/s: a number or a list of pieces (see docs/config.md)"
    )
    direction_deg: tuple = _f(
        0.0, "schedule", doc="gamma(t), deg: a number or a list of pieces (Eqs. 39-40)"
    )
    speed_factor: float = _f(1.0, check=_nonnegfinite, doc="multiplies the speed schedule")
    z0: float = _f(1.0, check=_posfinite, doc="reference height of the power law, m (Eq. 41)")
    alpha: float = _f(0.143, check=_nonnegfinite, doc="shear exponent (Eq. 41)")
    min_height: float = _f(
        0.1, check=_posfinite, doc="heights below are clamped for shear and turbulence, m"
    )


@dataclass(frozen=True)
class TurbulenceConfig:
    enabled: bool = _f(True, "bool", doc="Dryden turbulence on (when the wind is on)")
    intensity_law: str = _f(
        "notes", "str", choices=tuple(codes.INTENSITY_LAWS), doc="Eqs. 45-47 reading"
    )
    airspeed: str = _f(
        "mean-relative",
        "str",
        choices=tuple(codes.AIRSPEED_MODES),
        doc="V of the frozen-turbulence hypothesis",
    )
    airspeed_value: float = _f(10.0, check=_posfinite, doc="V for airspeed = 'fixed', m/s")
    airspeed_floor: float = _f(1.0, check=_posfinite, doc="lower bound on V, m/s")
    scale: float = _f(1.0, check=_nonnegfinite, doc="multiplies the three intensities")


@dataclass(frozen=True)
class SimulationConfig:
    dt: float = _f(1e-3, check=_posfinite, doc="RK4 step, s (<= 0.02)")
    duration: float = _f(10.0, check=_posfinite, doc="simulated time, s")
    seed: int = _f(0, "int", check=_nonneg, doc="turbulence seed (numpy SeedSequence)")
    log_every: int = _f(1, "int", check=_pos, doc="log one row every N steps")
    max_position_error: float = _f(1000.0, check=_pos, doc="divergence guard on |r - r_d|, m")
    max_body_rate: float = _f(200.0, check=_pos, doc="divergence guard on |w|, rad/s")

    MAX_DT = 0.02

    def __post_init__(self):
        if self.dt > self.MAX_DT:
            raise ConfigError(
                f"simulation.dt = {self.dt}: too large, must be <= {self.MAX_DT} s "
                "(RK4 stability of the attitude loop and the turbulence sampling)"
            )
        if self.dt > self.duration:
            raise ConfigError(
                f"simulation.dt = {self.dt}: larger than simulation.duration = "
                f"{self.duration}; must be <= the duration"
            )
        n = self.duration / self.dt
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ConfigError(
                f"simulation.duration = {self.duration}: must be a whole number of steps "
                f"of dt = {self.dt}"
            )
        if round(n) > 50_000_000:
            raise ConfigError(
                f"simulation.duration / dt = {round(n)} steps: at most 50,000,000 are allowed"
            )

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class InitialConfig:
    position: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="r(0), m")
    velocity: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="v(0), m/s")
    euler_deg: tuple = _f(
        [0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="[roll, pitch, yaw](0), deg"
    )
    rates: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="w(0), rad/s")
    on_path: bool = _f(False, "bool", doc="start exactly on the path's feed-forward state")


@dataclass(frozen=True)
class ControllerConfig:
    kind: str = _f("none", "str", choices=tuple(codes.CONTROLLERS), doc="rsmc | pd | none")
    thrust: str = _f("norm", "str", choices=tuple(codes.THRUST_MODES), doc="U1 = |f| or f.b3")
    w_d: str = _f("feedforward", "str", choices=tuple(codes.WD_MODES), doc="source of w_d and w_d'")
    switch: str = _f("tanh", "str", choices=tuple(codes.SWITCHES), doc="tanh (paper) or sgn")
    boundary: float = _f(1.0, check=_posfinite, doc="tanh(x / boundary); 1 = the paper")
    rate: float = _f(0.0, check=_nonnegfinite, doc="controller rate, Hz (0 = every step)")


def _gain(default, doc):
    return _f([default] * 3, "gain", check=_all(_nonnegfinite), doc=doc)


@dataclass(frozen=True)
class PDConfig:
    Kp_p: tuple = _gain(2.0, "position proportional gain (Table 2)")
    Kd_p: tuple = _gain(8.0, "position derivative gain (Table 2)")
    Kp_a: tuple = _gain(10.0, "attitude proportional gain (Table 2)")
    Kd_a: tuple = _gain(5.0, "attitude derivative gain (Table 2)")


@dataclass(frozen=True)
class RSMCConfig:
    eta_p: tuple = _gain(1.0, "position K_eta (Table 3)")
    sigma_p: tuple = _gain(0.5, "position K_sigma (Table 3)")
    delta_p: tuple = _gain(0.2, "position K_delta, bound on |D_i| (Table 3)")
    lambda_p: tuple = _gain(0.4, "position Lambda (Table 3)")
    eta_a: tuple = _gain(2.0, "attitude K_eta (Table 3)")
    sigma_a: tuple = _gain(2.0, "attitude K_sigma (Table 3)")
    delta_a: tuple = _gain(0.5, "attitude K_delta, bound on |T_i| (Table 3)")
    lambda_a: tuple = _gain(6.0, "attitude Lambda (Table 3)")


@dataclass(frozen=True)
class TrajectoryConfig:
    kind: str = _f("circle", "str", choices=tuple(codes.TRAJECTORIES), doc="circle|hover|figure8")
    radius: float = _f(60.0, check=_nonnegfinite, doc="R, m (Eq. 79)")
    height: float = _f(5.0, check=_finite, doc="z_d, m (Eq. 79)")
    omega: float = _f(math.pi / 18.0, check=_finite, doc="omega0, rad/s (Eq. 79)")
    yaw0_deg: float = _f(90.0, check=_finite, doc="psi_d(0), deg (Eq. 80: 90)")
    center: tuple = _f([0.0, 0.0], "vec", n=2, check=_all(_finite), doc="path centre [x, y], m")


@dataclass(frozen=True)
class RotorsConfig:
    speeds: tuple = _f(
        [], "floatlist", check=_all(_nonnegfinite), doc="4 constant speeds, rad/s; empty = hover"
    )
    schedule_t: tuple = _f([], "floatlist", check=_all(_nonnegfinite), doc="start times, s")
    schedule_speeds: tuple = _f([], "matrix", doc="one row of 4 speeds per start time, rad/s")

    def __post_init__(self):
        if len(self.speeds) not in (0, 4):
            raise ConfigError(f"rotors.speeds = {list(self.speeds)}: must be empty or 4 values")
        if len(self.schedule_t) != len(self.schedule_speeds):
            raise ConfigError(
                f"rotors.schedule_t has {len(self.schedule_t)} entries but "
                f"rotors.schedule_speeds has {len(self.schedule_speeds)}: must match"
            )
        if self.schedule_t:
            if self.schedule_t[0] != 0.0:
                raise ConfigError(f"rotors.schedule_t[0] = {self.schedule_t[0]}: must be 0")
            for i in range(1, len(self.schedule_t)):
                if self.schedule_t[i] <= self.schedule_t[i - 1]:
                    raise ConfigError(
                        f"rotors.schedule_t = {list(self.schedule_t)}: must be increasing"
                    )
            for row in self.schedule_speeds:
                if len(row) != 4 or any(not (math.isfinite(v) and v >= 0) for v in row):
                    raise ConfigError(
                        f"rotors.schedule_speeds row {list(row)}: must be 4 finite values >= 0"
                    )


@dataclass(frozen=True)
class DisturbanceConfig:
    enabled: bool = _f(False, "bool", doc="add a known disturbance D_inj, T_inj")
    D0: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="constant D, m/s^2 (E)")
    D1: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="sine amplitude of D")
    T0: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="constant T, rad/s^2 (B)")
    T1: tuple = _f([0.0, 0.0, 0.0], "vec", n=3, check=_all(_finite), doc="sine amplitude of T")
    frequency: float = _f(0.0, check=_nonnegfinite, doc="sine frequency, Hz")
    phase: tuple = _f([0.0] * 6, "vec", n=6, check=_all(_finite), doc="phases of D, T, rad")


@dataclass(frozen=True)
class DispersionsConfig:
    """Per-run random parameters of a batch: ``key = {normal = [mean, sd]}`` etc."""

    spec: tuple = ()


SECTIONS: dict[str, type] = {
    "scenario": ScenarioMeta,
    "vehicle": VehicleConfig,
    "aero": AeroConfig,
    "wind": WindConfig,
    "turbulence": TurbulenceConfig,
    "simulation": SimulationConfig,
    "initial": InitialConfig,
    "controller": ControllerConfig,
    "pd": PDConfig,
    "rsmc": RSMCConfig,
    "trajectory": TrajectoryConfig,
    "rotors": RotorsConfig,
    "disturbance": DisturbanceConfig,
}


@dataclass(frozen=True)
class Config:
    """A complete, validated simulation description."""

    scenario: ScenarioMeta = field(default_factory=ScenarioMeta)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    aero: AeroConfig = field(default_factory=AeroConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    turbulence: TurbulenceConfig = field(default_factory=TurbulenceConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    pd: PDConfig = field(default_factory=PDConfig)
    rsmc: RSMCConfig = field(default_factory=RSMCConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    rotors: RotorsConfig = field(default_factory=RotorsConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    dispersions: dict = field(default_factory=dict)

    def __post_init__(self):
        dur = self.simulation.duration
        for key in ("speed", "direction_deg"):
            pieces = getattr(self.wind, key)
            if self.wind.enabled and pieces[-1].until < dur:
                raise ConfigError(
                    f"wind.{key}: the schedule ends at t = {pieces[-1].until} s but "
                    f"simulation.duration = {dur} s; extend the last piece (until = inf is allowed)"
                )
        if self.wind.enabled:
            _check_schedule_nonneg(self.wind.speed, dur)
        rate = self.controller.rate
        if rate > 0:
            steps = 1.0 / (rate * self.simulation.dt)
            if steps < 1.0 - 1e-9 or abs(steps - round(steps)) > 1e-6 * steps:
                raise ConfigError(
                    f"controller.rate = {rate:g} Hz: must hold the command for a whole number "
                    f"of steps of simulation.dt = {self.simulation.dt:g} s (1/(rate dt) = "
                    f"{steps:.4g}); e.g. {1.0 / self.simulation.dt:g} / n Hz"
                )
        if self.controller.kind != "none" and math.isfinite(self.vehicle.max_rotor_speed):
            hov = self.vehicle.hover_speed
            if self.vehicle.max_rotor_speed < hov:
                raise ConfigError(
                    f"vehicle.max_rotor_speed = {self.vehicle.max_rotor_speed}: below the hover "
                    f"speed {hov:.1f} rad/s, the vehicle cannot fly; must be >= {hov:.1f}"
                )

    def to_dict(self) -> dict:
        """The fully resolved configuration as plain TOML-ready data."""
        out: dict[str, Any] = {}
        for name in SECTIONS:
            sec = getattr(self, name)
            d = {}
            for f in dataclasses.fields(sec):
                v = getattr(sec, f.name)
                if f.metadata.get("kind") == "schedule":
                    v = [_piece_to_dict(p) for p in v]
                elif isinstance(v, tuple):
                    v = [list(x) if isinstance(x, tuple) else x for x in v]
                d[f.name] = v
            out[name] = d
        if self.dispersions:
            out["dispersions"] = dict(self.dispersions)
        return out

    def replace(self, **overrides) -> Config:
        """A new config with ``"section.key": value`` overrides applied and validated."""
        data = self.to_dict()
        for k, v in overrides.items():
            _set_dotted(data, k, v)
        return from_dict(data)


def with_values(cfg: Config, values: dict) -> Config:
    """``cfg`` with ``{"section.key": value}`` applied, each value validated like a file's.

    Faster than :meth:`Config.replace` (no round trip through dicts): used per run of a
    batch.
    """
    by_sec: dict[str, dict] = {}
    for dotted, v in values.items():
        sec, _, key = dotted.partition(".")
        if sec not in SECTIONS:
            raise ConfigError(f"{dotted}: unknown section [{sec}]")
        fields = {f.name: f for f in dataclasses.fields(SECTIONS[sec]) if f.init}
        if key not in fields:
            raise ConfigError(f"{dotted}: unknown key; valid keys in [{sec}]: {', '.join(fields)}")
        by_sec.setdefault(sec, {})[key] = _coerce(sec, key, fields[key], v)
    secs = {sec: dataclasses.replace(getattr(cfg, sec), **kv) for sec, kv in by_sec.items()}
    return dataclasses.replace(cfg, **secs)


def _check_schedule_nonneg(pieces, dur):
    t0 = 0.0
    for i, pc in enumerate(pieces):
        t1 = pc.until if math.isfinite(pc.until) else max(dur, t0)
        t1 = min(t1, max(dur, t0))
        v0 = pc.start
        v1 = pc.start + pc.rate * (t1 - t0)
        if v0 < 0 or v1 < 0:
            raise ConfigError(
                f"wind.speed[{i}]: the speed goes negative ({min(v0, v1):g} m/s) between "
                f"t = {t0:g} and {t1:g} s; wind speeds must be >= 0"
            )
        t0 = pc.until


def _piece_to_dict(p: Piece) -> dict:
    return {"until": p.until, "start": p.start, "rate": p.rate}


# --------------------------------------------------------------------------------------
# parsing


def _coerce(section: str, key: str, f: dataclasses.Field, value: Any):
    kind = f.metadata.get("kind", "float")
    name = f"{section}.{key}"
    choices = f.metadata.get("choices")
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name} = {value!r}: must be a number")
        v = float(value)
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{name} = {value!r}: must be a whole number")
        v = int(value)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: must be true or false")
        v = value
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r}: must be a string")
        if choices and value not in choices:
            raise ConfigError(
                f"{name} = {value!r}: unknown; allowed: {', '.join(repr(c) for c in choices)}"
            )
        v = value
    elif kind in ("vec", "floatlist", "gain"):
        if kind == "gain" and isinstance(value, int | float) and not isinstance(value, bool):
            value = [value] * 3
        if not isinstance(value, list | tuple) or any(
            isinstance(x, bool) or not isinstance(x, int | float) for x in value
        ):
            raise ConfigError(f"{name} = {value!r}: must be a list of numbers")
        n = f.metadata.get("n") or (3 if kind == "gain" else None)
        if n is not None and len(value) != n:
            what = "a number or " if kind == "gain" else ""
            raise ConfigError(f"{name} = {list(value)}: must be {what}{n} numbers")
        v = tuple(float(x) for x in value)
    elif kind == "matrix":
        if not isinstance(value, list | tuple) or any(
            not isinstance(r, list | tuple) for r in value
        ):
            raise ConfigError(f"{name} = {value!r}: must be a list of lists of numbers")
        try:
            v = tuple(tuple(float(x) for x in r) for r in value)
        except (TypeError, ValueError):
            raise ConfigError(f"{name} = {value!r}: must be a list of lists of numbers") from None
    elif kind == "schedule":
        v = parse_schedule(name, value, degrees=key.endswith("_deg"))
    else:  # pragma: no cover
        raise AssertionError(kind)
    check = f.metadata.get("check")
    if check is not None:
        msg = check(v)
        if msg:
            shown = list(v) if isinstance(v, tuple) else v
            raise ConfigError(f"{name} = {shown}: {msg}")
    return v


def parse_schedule(name: str, value: Any, degrees: bool = False) -> tuple[Piece, ...]:
    """Parse a schedule: a number (constant) or a list of pieces.

    Each piece is a table with ``until`` (end time, s; ``inf`` allowed) and one of
    ``value = c`` (constant), ``rate = r`` (linear, continuing from the previous piece's
    end value), or ``start = a, rate = r`` (linear from ``a``; may jump).  Units: the
    quantity's (m/s or deg) and per second.  Returned in the same units; the simulation
    layer converts degrees to radians.
    """
    if isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ConfigError(f"{name} = {value}: must be finite")
        return (Piece(math.inf, float(value), 0.0),)
    if isinstance(value, tuple) and all(isinstance(p, Piece) for p in value) and value:
        return value
    if not isinstance(value, list | tuple) or not value:
        raise ConfigError(
            f"{name} = {value!r}: must be a number or a non-empty list of pieces "
            "like {until = 30, value = 0}"
        )
    pieces = []
    prev_end_t = 0.0
    prev_end_v = None
    for i, pc in enumerate(value):
        where = f"{name}[{i}]"
        if isinstance(pc, Piece):
            pc = _piece_to_dict(pc)
        if not isinstance(pc, dict):
            raise ConfigError(f"{where} = {pc!r}: must be a table like {{until = 30, value = 0}}")
        allowed = {"until", "value", "rate", "start"}
        unknown = set(pc) - allowed
        if unknown:
            raise ConfigError(
                f"{where}: unknown key {sorted(unknown)[0]!r}; allowed: until, value, rate, start"
            )
        if "until" not in pc:
            raise ConfigError(f"{where}: missing 'until' (the piece's end time, s)")
        for k2, v2 in pc.items():
            if isinstance(v2, bool) or not isinstance(v2, int | float):
                raise ConfigError(f"{where}.{k2} = {v2!r}: must be a number")
        until = float(pc["until"])
        if not until > prev_end_t:
            raise ConfigError(
                f"{where}.until = {until:g}: breakpoints must increase (previous end "
                f"{prev_end_t:g} s)"
            )
        if "value" in pc:
            if "rate" in pc or "start" in pc:
                raise ConfigError(f"{where}: give either 'value' or 'rate' (with optional 'start')")
            start, rate = float(pc["value"]), 0.0
        elif "rate" in pc:
            rate = float(pc["rate"])
            if "start" in pc:
                start = float(pc["start"])
            elif prev_end_v is None:
                raise ConfigError(f"{where}: the first piece with a 'rate' needs a 'start'")
            else:
                start = prev_end_v
        else:
            raise ConfigError(f"{where}: needs 'value' or 'rate'")
        if not (math.isfinite(start) and math.isfinite(rate)):
            raise ConfigError(f"{where}: start and rate must be finite")
        pieces.append(Piece(until, start, rate))
        prev_end_v = start + rate * (until - prev_end_t) if math.isfinite(until) else None
        prev_end_t = until
    return tuple(pieces)


def _build_section(section: str, cls: type, data: dict):
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if k not in fields:
            raise ConfigError(
                f"unknown key {section}.{k}; valid keys in [{section}]: {', '.join(fields)}"
            )
    kwargs = {k: _coerce(section, k, fields[k], v) for k, v in data.items()}
    # defaults for list-kind fields are lists: coerce them too so every value is a tuple
    for name, f in fields.items():
        if name not in kwargs and f.default is dataclasses.MISSING:
            kwargs[name] = _coerce(section, name, f, f.default_factory())
        elif name not in kwargs and f.metadata.get("kind") == "schedule":
            kwargs[name] = _coerce(section, name, f, f.default)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - defensive
        raise ConfigError(f"[{section}]: {exc}") from None


DISPERSION_KINDS = {"normal": 2, "uniform": 2, "lognormal": 2}


def _check_dispersions(data: dict) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f"[dispersions] must be a table, got {data!r}")
    out = {}
    for key, spec in data.items():
        sec, _, name = key.partition(".")
        if sec not in SECTIONS or not name:
            raise ConfigError(
                f"dispersions.{key}: must name a parameter as 'section.key', e.g. 'vehicle.mass'"
            )
        if sec == "simulation":
            raise ConfigError(
                f"dispersions.{key}: [simulation] settings (step, duration, logging, guards) "
                "cannot vary per run; disperse a physical parameter instead"
            )
        fields = {f.name: f for f in dataclasses.fields(SECTIONS[sec])}
        if name not in fields or fields[name].metadata.get("kind") not in ("float", "gain"):
            numeric = [n for n, f in fields.items() if f.metadata.get("kind") in ("float", "gain")]
            raise ConfigError(
                f"dispersions.{key}: not a numeric parameter; numeric keys in [{sec}]: "
                f"{', '.join(numeric)}"
            )
        if not isinstance(spec, dict) or len(spec) != 1:
            raise ConfigError(
                f"dispersions.{key} = {spec!r}: must be one of {{normal = [mean, sd]}}, "
                "{uniform = [low, high]}, {lognormal = [mu, sigma]}"
            )
        ((dist, par),) = spec.items()
        if dist not in DISPERSION_KINDS:
            raise ConfigError(
                f"dispersions.{key}: unknown distribution {dist!r}; allowed: "
                f"{', '.join(DISPERSION_KINDS)}"
            )
        if (
            not isinstance(par, list)
            or len(par) != 2
            or any(isinstance(x, bool) or not isinstance(x, int | float) for x in par)
            or not all(math.isfinite(x) for x in par)
        ):
            raise ConfigError(f"dispersions.{key}.{dist} = {par!r}: must be two finite numbers")
        if dist in ("normal", "lognormal") and par[1] < 0:
            raise ConfigError(f"dispersions.{key}.{dist} = {par}: the spread must be >= 0")
        if dist == "uniform" and par[1] < par[0]:
            raise ConfigError(f"dispersions.{key}.uniform = {par}: needs low <= high")
        out[key] = {dist: [float(par[0]), float(par[1])]}
    return out


def from_dict(data: dict) -> Config:
    """Build and validate a :class:`Config` from parsed TOML data."""
    data = dict(data)
    data.pop("base", None)
    kwargs = {}
    for sec, val in data.items():
        if sec == "dispersions":
            kwargs["dispersions"] = _check_dispersions(val)
            continue
        if sec not in SECTIONS:
            raise ConfigError(
                f"unknown section [{sec}]; valid sections: {', '.join(SECTIONS)}, dispersions"
            )
        kwargs[sec] = _build_section(sec, SECTIONS[sec], val)
    for sec, cls in SECTIONS.items():
        if sec not in kwargs:
            kwargs[sec] = _build_section(sec, cls, {})
    return Config(**kwargs)


def _set_dotted(data: dict, dotted: str, value: Any) -> None:
    sec, dot, key = dotted.partition(".")
    if sec == "dispersions" and key:
        data.setdefault("dispersions", {})[key] = value
        return
    if not dot or not key or "." in key:
        raise ConfigError(f"--set {dotted}: must be section.key=value, e.g. simulation.dt=0.001")
    if sec not in SECTIONS:
        raise ConfigError(
            f"--set {dotted}: unknown section [{sec}]; valid sections: {', '.join(SECTIONS)}"
        )
    fields = [f.name for f in dataclasses.fields(SECTIONS[sec]) if f.init]
    if key not in fields:
        raise ConfigError(
            f"--set {dotted}: unknown key {sec}.{key}; valid keys in [{sec}]: {', '.join(fields)}"
        )
    data.setdefault(sec, {})[key] = value


def parse_set_value(text: str) -> Any:
    """Parse the value of ``--set k=v`` as a TOML value; a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_sets(data: dict, sets: list[str]) -> dict:
    """Apply ``section.key=value`` overrides to parsed TOML data (a copy)."""
    data = _deepcopy(data)
    for s in sets or []:
        if "=" not in s:
            raise ConfigError(f"--set {s}: must be section.key=value")
        k, v = s.split("=", 1)
        _set_dotted(data, k.strip(), parse_set_value(v.strip()))
    return data


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


# --------------------------------------------------------------------------------------
# files and built-ins


def builtin_names() -> list[str]:
    """Ids of the built-in scenarios shipped with the package."""
    files = resources.files("quadwind") / "scenarios"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    path = resources.files("quadwind") / "scenarios" / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(
            f"unknown built-in scenario {name!r}; built-ins: {', '.join(builtin_names())}"
        )
    return path.read_text()


def _parse_toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None


def load_data(source: str, _depth: int = 0) -> dict:
    """Parsed TOML of a file path or built-in id, with ``base = ...`` resolved."""
    if _depth > 8:
        raise ConfigError(f"{source}: 'base' chain is deeper than 8 (a cycle?)")
    p = Path(source)
    # a path only if it says so: a folder named like a built-in (e.g. --out hover) must not hide it
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise ConfigError(f"{source}: no such file")
        data = _parse_toml(p.read_text(), str(p))
        here = p.parent
    else:
        data = _parse_toml(builtin_text(source), f"built-in {source}")
        here = None
    base = data.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"{source}: base = {base!r} must be a scenario id or a file path")
        bpath = base
        if here is not None and base.endswith(".toml") and not Path(base).is_absolute():
            bpath = str(here / base)
        merged = load_data(bpath, _depth + 1)
        for sec, val in data.items():
            if isinstance(val, dict) and isinstance(merged.get(sec), dict):
                merged[sec] = {**merged[sec], **val}
            else:
                merged[sec] = val
        data = merged
    return data


def load(source: str, sets: list[str] | None = None) -> Config:
    """Load a config from a TOML file or built-in id, apply ``--set`` overrides, validate."""
    return from_dict(apply_sets(load_data(source), sets or []))


# --------------------------------------------------------------------------------------
# TOML writer (tomllib only reads)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


_BARE = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")


def set_literal(v: Any) -> str:
    """A ``--set`` value that parses back to exactly ``v`` (simple strings as bare words)."""
    if isinstance(v, str) and _BARE.fullmatch(v) and v not in ("true", "false", "inf", "nan"):
        return v  # parse_set_value returns a bare word as a string
    try:
        return _toml_value(v)
    except TypeError:
        raise ConfigError(f"cannot use {v!r} as a parameter value") from None


def dumps_toml(data: dict) -> str:
    """Write nested dict data (one level of tables) as TOML text."""
    lines = []
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    for k, v in top.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for sec, tbl in data.items():
        if not isinstance(tbl, dict):
            continue
        if lines:
            lines.append("")
        lines.append(f"[{sec}]")
        for k, v in tbl.items():
            key = k if k.replace("_", "").isalnum() else f'"{k}"'
            lines.append(f"{key} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"
