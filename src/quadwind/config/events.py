"""Events of a run, as arrays of tables: discrete gusts (``[[gusts]]``) and motor faults
(``[[faults]]``).  Any number of each; none by default."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..schema import REQUIRED, ConfigError, build_section, each, finite, param, section_to_dict


def _nonneg(v):
    return None if math.isfinite(v) and v >= 0 else "must be finite and >= 0"


def _optpos(v):
    return None if v is None or (math.isfinite(v) and v > 0) else "must be finite and > 0"


@dataclass(frozen=True)
class Gust:
    """A 1-cosine discrete gust (MIL-F-8785C 3.7.4; the MathWorks Discrete Wind Gust block)."""

    start: float = param(0.0, check=_nonneg, doc="time the gust begins, s")
    duration: float | None = param(
        None, "optfloat", check=_optpos, doc="rise time d_m / V, s (or give length and airspeed)"
    )
    length: float | None = param(None, "optfloat", check=_optpos, doc="gust length d_m, m")
    airspeed: float | None = param(
        None, "optfloat", check=_optpos, doc="speed V the gust length is flown at, m/s"
    )
    amplitude: float = param(0.0, check=finite, doc="gust amplitude v_m, m/s")
    direction: tuple = param(
        [1.0, 0.0, 0.0], "vec", n=3, check=each(finite), doc="direction in E (normalised)"
    )
    shape: str = param(
        "rise", "str", choices=("rise", "full"), doc="rise then hold v_m, or up and back down"
    )

    def __post_init__(self):
        given = (self.duration is not None, self.length is not None or self.airspeed is not None)
        if given[0] == given[1]:
            raise ConfigError("gusts: give either duration (s) or length (m) with airspeed (m/s)")
        if given[1] and (self.length is None or self.airspeed is None):
            raise ConfigError("gusts: length needs airspeed (and airspeed needs length)")
        if math.hypot(*self.direction) == 0.0:
            raise ConfigError(f"gusts: direction = {list(self.direction)}: must not be zero")

    @property
    def rise_time(self) -> float:
        """``d_m / V``, s: the time the 1-cosine takes to rise."""
        return self.duration if self.duration is not None else self.length / self.airspeed


@dataclass(frozen=True)
class Fault:
    """A motor fault: rotor ``rotor`` loses effectiveness, or sticks, from ``time`` on.

    ``rotor`` has no default: an empty ``[[faults]]`` table used to fail rotor 1 at t = 0.
    """

    rotor: int = param(
        REQUIRED,
        "int",
        check=lambda v: None if v >= 1 else "must be >= 1",
        doc="the rotor that fails, 1..n",
    )
    time: float = param(0.0, check=_nonneg, doc="time the fault happens, s")
    kind: str = param(
        "loss", "str", choices=("loss", "stuck"), doc="loss of effectiveness, or stuck"
    )
    effectiveness: float = param(
        0.0,
        check=lambda v: None if 0.0 <= v <= 1.0 else "must be in [0, 1]",
        doc="share of thrust and drag torque left (loss; 0 = failed)",
    )


EVENTS = {"gusts": Gust, "faults": Fault}


def parse_events(name: str, value) -> tuple:
    """A validated tuple of events from a list of tables."""
    if isinstance(value, tuple) and all(isinstance(e, EVENTS[name]) for e in value):
        return value
    if not isinstance(value, list | tuple) or any(not isinstance(e, dict) for e in value):
        raise ConfigError(f"{name} = {value!r}: must be a list of tables ([[{name}]] in TOML)")
    return tuple(build_section(f"{name}[{i}]", EVENTS[name], e) for i, e in enumerate(value))


def events_to_list(events) -> list:
    return [section_to_dict(e) for e in events]
