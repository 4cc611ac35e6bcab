"""The allowed range of every number in a configuration, and the checks of derived values.

Each field's own check (:mod:`.sections`, a model's section) says what a value must be on
its own (finite, > 0 ...).  On top of that, every number must lie in a physically
meaningful range, so that whatever is accepted either flies or is refused up front: a
subnormal step, a 400-digit mass or a gravity of 1e-300 used to reach the kernel and die
there (overflow, division by zero).  :data:`RANGES` gives the range of the keys that have a
physical scale; every other number is bounded by :data:`GENERIC`.  docs/config.md lists
them (``python -m quadwind.config.ranges`` prints that table).
"""

from __future__ import annotations

import dataclasses
import math
import threading

from ..schema import ConfigError

#: Any number not in :data:`RANGES`: a magnitude of at most ``hi`` (inf where the key's own
#: check allows it, e.g. ``vehicle.max_rotor_speed = inf``: no limit), and at least ``lo``
#: when its own check refuses 0 (a scale or a divisor; see :func:`positive_only`).
GENERIC = (1e-12, 1e12)
#: The largest integer any integer key may hold (numba and NumPy work in int64).
INT_MAX = 2**63 - 1

#: ``"section.key": (lo, hi)``, both inclusive.  ``lo = 0`` means 0, or from ``GENERIC[0]``
#: to ``hi``: a subnormal (5e-324) is never a meaningful setting, and dividing by it is
#: where the old crashes came from.
RANGES: dict[str, tuple[float, float]] = {
    "scenario.version": (1, 1e9),
    "vehicle.mass": (1e-3, 1e5),
    "vehicle.rotor_mass": (1e-6, 1e5),
    "vehicle.a": (1e-3, 100.0),
    "vehicle.b": (1e-3, 100.0),
    "vehicle.kT": (1e-12, 1.0),
    "vehicle.kR": (1e-14, 1.0),
    "vehicle.g": (0.1, 100.0),
    "vehicle.inertia": (1e-9, 1e6),
    "vehicle.inertia_factor": (1e-3, 1e3),
    "vehicle.max_rotor_speed": (1.0, 1e6),
    "vehicle.motor_time_constant": (0.0, 10.0),
    "aero.rho": (1e-4, 100.0),
    "aero.C_D": (0.0, 1e4),
    "aero.C_M": (0.0, 1e4),
    "aero.scale": (0.0, 1e3),
    "aero.drag_axes": (0.0, 1e3),
    "aero.translational_lift": (0.0, 1.0),
    "wind.speed_factor": (0.0, 100.0),
    "wind.z0": (1e-3, 1e4),
    "wind.alpha": (0.0, 1.0),
    "wind.min_height": (1e-3, 1e4),
    "wind.replay_height": (1e-3, 1e4),
    "turbulence.airspeed_value": (1e-3, 1e4),
    "turbulence.airspeed_floor": (1e-3, 1e4),
    "turbulence.scale": (0.0, 100.0),
    "turbulence.roughness": (1e-6, 10.0),
    "simulation.dt": (1e-6, 0.02),
    "simulation.duration": (1e-6, 1e7),
    "simulation.seed": (0, INT_MAX),
    "simulation.log_every": (1, 1e9),
    "controller.boundary": (1e-9, 1e9),
    "controller.rate": (0.0, 1e7),
    "controller.w_d_filter": (0.0, 1e3),
    "controller.model.mass": (1e-3, 1e5),
    "controller.model.g": (0.1, 100.0),
    "controller.model.inertia": (1e-9, 1e6),
    "controller.model.kT": (1e-12, 1.0),
    "controller.model.kR": (1e-14, 1.0),
    "controller.model.a": (1e-3, 100.0),
    "controller.model.b": (1e-3, 100.0),
    "controller.model.max_rotor_speed": (1.0, 1e6),
    "disturbance.frequency": (0.0, 1e4),
}

_NUMERIC = ("float", "optfloat", "gain", "vec", "floatlist", "matrix", "int")


def range_of(name: str) -> tuple[float, float]:
    """The ``(lo, hi)`` of key ``name``; :data:`GENERIC` if it has no range of its own."""
    return RANGES.get(name, GENERIC)


def positive_only(f: dataclasses.Field) -> bool:
    """Whether the field's own check refuses 0 (a scale or a divisor: ``pos``, ``posfinite``)."""
    key = id(f)
    if key not in _POSITIVE:
        check = f.metadata.get("check")
        kind = f.metadata.get("kind", "float")
        zero = (0.0,) if kind in ("vec", "floatlist", "gain") else 0.0
        try:
            _POSITIVE[key] = check is not None and kind != "int" and bool(check(zero))
        except (TypeError, ValueError):
            _POSITIVE[key] = False
    return _POSITIVE[key]


_POSITIVE: dict[int, bool] = {}


def describe(name: str, kind: str = "float", positive: bool = False) -> str:
    """The range of ``name`` in words, e.g. ``"0.1 to 100"`` or ``"1e-12 to 1e+12"``.

    ``positive``: the key's own check refuses 0 (then a key without a range of its own must
    be at least ``GENERIC[0]``: such a key scales or divides).
    """
    lo, hi = range_of(name)
    if name not in RANGES:
        if kind == "int":
            return f"at most {INT_MAX} in magnitude"
        if positive:
            return f"{lo:g} to {hi:g}"
        return f"magnitude at most {hi:g}"
    if kind == "int":
        return f"{int(lo)} to {int(hi)}"
    if lo == 0:
        return f"0, or {GENERIC[0]:g} to {hi:g}"
    return f"{lo:g} to {hi:g}"


def _flat(v):
    if isinstance(v, tuple):
        for x in v:
            yield from _flat(x)
    elif isinstance(v, int | float) and not isinstance(v, bool):
        yield v


def check_value(name: str, kind: str, value, positive: bool = False) -> None:
    """Refuse a value of ``name`` outside its range: one line naming key, value, range.

    A key without a range of its own: a magnitude of at most ``GENERIC[1]``, and at least
    ``GENERIC[0]`` if ``positive`` (a signed quantity such as an initial angle may be as
    small as it likes: a computed -8e-16 is a zero).
    """
    lo, hi = range_of(name)
    specific = name in RANGES
    for x in _flat(value):
        if isinstance(x, float) and not math.isfinite(x):
            continue  # inf passed the field's own check: it means "no limit"
        if specific:
            bad = not (lo <= x <= hi) or (lo == 0 and kind != "int" and 0 < x < GENERIC[0])
        elif kind == "int":
            bad = abs(x) > INT_MAX
        else:
            bad = abs(x) > hi or (positive and abs(x) < lo)
        if bad:
            shown = list(value) if isinstance(value, tuple) else value
            raise ConfigError(
                f"{name} = {shown}: out of range; allowed: {describe(name, kind, positive)}"
            )


# sections already found in range, by identity: sections are frozen, and a config derived
# from another (a batch run's seed and dispersions, the controller's model of the vehicle)
# shares every section it does not change, which need not be checked again (it was 9 % of a
# batch flight's time).  Bounded, and holding the section so that its id is not reused.
_CHECKED: dict[int, tuple[str, object]] = {}
_CHECKED_MAX = 4096
_CHECKED_LOCK = threading.Lock()


def check_section(table: str, sec) -> None:
    """Check every number of the section ``[table]`` against its range."""
    hit = _CHECKED.get(id(sec))
    if hit is not None and hit[1] is sec and hit[0] == table:
        return
    _check_fields(table, sec)
    with _CHECKED_LOCK:
        if len(_CHECKED) >= _CHECKED_MAX:
            _CHECKED.clear()
        _CHECKED[id(sec)] = (table, sec)


def _check_fields(table: str, sec) -> None:
    for f in dataclasses.fields(sec):
        kind = f.metadata.get("kind", "float")
        name = f"{table}.{f.name}"
        if kind == "section":
            check_section(name, getattr(sec, f.name))
        elif kind in _NUMERIC:
            check_value(name, kind, getattr(sec, f.name), positive_only(f))


def check_ranges(cfg, core_tables) -> None:
    """Check every number of ``cfg`` (the sections ``core_tables`` and the model sections) and
    the derived quantities."""
    for table in core_tables:
        check_section(table, getattr(cfg, table))
    for table, sec in cfg.models.items():
        check_section(table, sec)
    for name in ("gusts", "faults"):
        for i, event in enumerate(getattr(cfg, name)):
            check_section(f"{name}[{i}]", event)
    check_derived(cfg)


def check_derived(cfg) -> None:
    """The quantities that follow from several values: hover speed, controller hold."""
    v = cfg.vehicle
    # the hover speed sqrt(m g / (n kT)): finite and > 0 for every n, with the ranges above
    w2 = v.mass * v.g / v.kT
    if not (math.isfinite(w2) and w2 > 0):
        raise ConfigError(
            f"vehicle.mass = {v.mass}, vehicle.g = {v.g}, vehicle.kT = {v.kT}: the hover speed "
            "sqrt(m g / (n kT)) is not a finite positive number"
        )


def doc_table() -> str:
    """The Markdown table of docs/config.md, "Allowed ranges": every key with its own range."""
    lines = ["| key | allowed range |", "|---|---|"]
    for name in RANGES:
        kind = (
            "int" if name in ("scenario.version", "simulation.seed", "simulation.log_every") else ""
        )
        lines.append(f"| `{name}` | {describe(name, kind)} |")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(doc_table())
