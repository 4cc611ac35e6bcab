"""Config sections as frozen dataclasses: the field helpers, and the checks of one value.

Used by the friendly configuration layer (:mod:`quadwind.config`) and by every model
that declares its own section (:mod:`quadwind.models`), so a model's keys are validated
exactly like the built-in ones: an unknown key or a wrong type is one line naming it.

A field is declared with :func:`param` (or :func:`gain` for a per-axis gain); its metadata
says its kind (``float``, ``int``, ``bool``, ``str``, ``vec``, ``floatlist``, ``gain``,
``matrix``, ``schedule``), a check, a one-line description and, for strings, the allowed
choices.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
from dataclasses import dataclass, field
from typing import Any


class ConfigError(ValueError):
    """A configuration value, key or file is invalid; the message names it."""


class FlightStopped(ConfigError):
    """A flight stopped early (a plug-in raised in it) where the work cannot go on without it.

    The command line says it in one line and exits 3, as for a run that diverged: what was
    done before it is kept (a tuning's study), so it is not an input refused before any flight.
    """


def read_text(path, where: str | None = None) -> str:
    """The UTF-8 text of a file; a file that is not UTF-8 (or not readable) is a ConfigError."""
    where = where or str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read ({exc.strerror or exc})") from None
    try:
        # a byte-order mark (Windows Notepad's UTF-8) is no part of the text: TOML refused
        # it as 'Invalid statement (at line 1, column 1)'
        return data.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{where}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "save the file as UTF-8"
        ) from None


# with the bytes of an argument or file name that are not UTF-8 (Python's surrogateescape
# gives 0x9b as U+DC9B): a stream that writes those back as bytes sends the raw C1 byte
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\udc80-\udcff]")


def _escaped(char: str) -> str:
    code = ord(char)
    return f"\\x{code - 0xDC00 if code >= 0xDC80 else code:02x}"


def printable(text, keep: str = "") -> str:
    """``text`` with its control characters (C0, DEL, C1) written out as ``\\x1b`` and so on.

    A key, path or name a user gave reaches a terminal or a Markdown page through the
    messages and summaries that name it: raw, an ESC or BEL there retitles or clears the
    terminal, and a newline breaks a one-line message in two.

    An undecodable byte of a command-line argument (U+DC80 to U+DCFF, Python's
    ``surrogateescape``) is written out as the byte it stands for.

    Parameters
    ----------
    text
        The text (anything else is taken as its ``str``).
    keep
        Control characters left as they are (``"\\n"`` for a multi-line text).

    Returns
    -------
    str
        ``text`` without a control character outside ``keep``.
    """
    return _CONTROL.sub(lambda m: m[0] if m[0] in keep else _escaped(m[0]), str(text))


#: What a built-in name (scenario, study, vehicle) may look like: no path separators or '..'.
BUILTIN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def check_builtin_name(name, what: str, names) -> None:
    """Refuse a built-in name that is not one (``../studies/x`` must not read outside)."""
    if not isinstance(name, str) or not BUILTIN_NAME.match(name) or ".." in name:
        raise ConfigError(f"{what} {name!r}: not a built-in name; built-ins: {', '.join(names)}")


#: The kinds of value a field may have (see the module docstring).
KINDS = (
    "float",
    "optfloat",
    "int",
    "bool",
    "str",
    "strlist",
    "vec",
    "floatlist",
    "gain",
    "matrix",
    "schedule",
    "section",
)


#: The default of a key that has none: a table without it is refused (a fault names its rotor).
REQUIRED = object()


def param(default, kind="float", check=None, doc="", choices=None, n=None, cls=None):
    """A section field: ``default`` and its metadata (see the module docstring).

    ``default`` is :data:`REQUIRED` for a key that every table must give; such fields come
    before those with defaults (a dataclass's rule).

    ``choices`` is a tuple of allowed strings, or a callable returning them (the names of
    the registered models of a family, which plug-ins extend).  Kind ``optfloat`` is a
    number or None (unset: another value stands in); kind ``section`` is a sub-table of
    class ``cls``.
    """
    if kind not in KINDS:  # a plug-in's typo would be an internal error at its first --set
        raise ConfigError(f"param kind {kind!r}: not one of {', '.join(KINDS)}")
    if kind in ("float", "optfloat") and isinstance(default, int) and not isinstance(default, bool):
        default = float(default)  # as a value set in a file is: one type, one kernel signature
    meta = {"kind": kind, "check": check, "doc": doc, "choices": choices, "n": n, "cls": cls}
    if default is REQUIRED:
        return field(metadata=meta)
    if isinstance(default, list | dict):
        return field(default_factory=lambda d=default: d, metadata=meta)
    return field(default=default, metadata=meta)


def pos(v):
    return None if v > 0 else "must be > 0"


def nonneg(v):
    return None if v >= 0 else "must be >= 0"


def finite(v):
    return None if math.isfinite(v) else "must be finite"


def posfinite(v):
    return None if (math.isfinite(v) and v > 0) else "must be finite and > 0"


def nonnegfinite(v):
    return None if (math.isfinite(v) and v >= 0) else "must be finite and >= 0"


def each(check):
    def inner(vals):
        for x in vals:
            msg = check(x)
            if msg:
                return msg
        return None

    return inner


def gain(default, doc):
    """A per-axis gain ``[x, y, z]`` (a number sets all three), finite and >= 0."""
    return param([default] * 3, "gain", check=each(nonnegfinite), doc=doc)


@dataclass(frozen=True)
class Piece:
    """One piece of a schedule: constant, or linear from ``start`` at slope ``rate``."""

    until: float
    start: float
    rate: float


#: Longest schedule accepted (a bound on memory; longer than 16 pieces compiles its own kernel).
MAX_SCHEDULE_PIECES = 10_000


def to_float(name: str, value) -> float:
    """``float(value)``, refusing an integer too large for a float (a 400-digit number)."""
    try:
        return float(value)
    except OverflowError:
        raise ConfigError(
            f"{name} = {str(value)[:20]}... ({len(str(value))} digits): too large for a number"
        ) from None


def whole_number(name: str, value: Any, what: str = "a whole number") -> int:
    """``value`` as an ``int``, or a ConfigError naming ``name`` (it must be ``what``).

    An integral float (``2.0``, as TOML or a computation gives it) and a NumPy integer
    (``np.int64``, from ``np.arange``) are whole numbers; a bool, ``1.5`` or ``"2"`` is not.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} = {value!r}: must be {what}")
    if isinstance(value, numbers.Integral):
        return int(value)
    if math.isfinite(value) and float(value).is_integer():
        return int(value)
    raise ConfigError(f"{name} = {value!r}: must be {what}")


#: What a string holding a NUL byte is told (config.files.refuse_nul says it of a file's).
NUL = "holds a NUL byte (\\u0000); allowed: text without NUL bytes"


def coerce(section: str, key: str, f: dataclasses.Field, value: Any):
    kind = f.metadata.get("kind", "float")
    name = f"{section}.{key}"
    choices = f.metadata.get("choices")
    hint = ""
    if callable(choices):  # the registered models of a family: plug-ins add more
        choices = choices()
        hint = " (a plug-in file adds more: --plugin FILE)"
    if kind == "float" or (kind == "optfloat" and value is not None):
        # numbers.Real, not int | float: a NumPy scalar (np.float32, np.int64) from a notebook
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{name} = {value!r}: must be a number")
        v = to_float(name, value)
    elif kind == "optfloat":
        v = None
    elif kind == "section":
        return build_section(name, f.metadata["cls"], {} if value is None else value)
    elif kind == "strlist":
        if not isinstance(value, list | tuple) or any(not isinstance(x, str) for x in value):
            raise ConfigError(f"{name} = {value!r}: must be a list of strings")
        if any("\x00" in x for x in value):
            raise ConfigError(f"{name} = {list(value)!r}: {NUL}")
        v = tuple(value)
    elif kind == "int":
        v = whole_number(name, value)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: must be true or false")
        v = value
    elif kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r}: must be a string")
        if "\x00" in value:
            raise ConfigError(f"{name} = {value!r}: {NUL}")
        if choices and value not in choices:
            raise ConfigError(
                f"{name} = {value!r}: unknown; allowed: {', '.join(repr(c) for c in choices)}"
                + hint
            )
        v = value
    elif kind in ("vec", "floatlist", "gain"):
        if kind == "gain" and isinstance(value, numbers.Real) and not isinstance(value, bool):
            value = [value] * 3
        if not isinstance(value, list | tuple) or any(
            isinstance(x, bool) or not isinstance(x, numbers.Real) for x in value
        ):
            what = "a number or [x, y, z]" if kind == "gain" else "a list of numbers"
            raise ConfigError(f"{name} = {value!r}: must be {what}")
        n = f.metadata.get("n") or (3 if kind == "gain" else None)
        if n is not None and len(value) != n:
            what = "a number or " if kind == "gain" else ""
            raise ConfigError(f"{name} = {list(value)}: must be {what}{n} numbers")
        v = tuple(to_float(name, x) for x in value)
    elif kind == "matrix":
        if not isinstance(value, list | tuple) or any(
            not isinstance(r, list | tuple) for r in value
        ):
            raise ConfigError(f"{name} = {value!r}: must be a list of lists of numbers")
        try:
            v = tuple(tuple(to_float(name, x) for x in r) for r in value)
        except ConfigError:
            raise
        except (TypeError, ValueError):
            raise ConfigError(f"{name} = {value!r}: must be a list of lists of numbers") from None
    elif kind == "schedule":
        v = parse_schedule(name, value)
    else:  # pragma: no cover
        raise AssertionError(kind)
    check = f.metadata.get("check")
    if check is not None:
        msg = check(v)
        if msg:
            shown = list(v) if isinstance(v, tuple) else v
            raise ConfigError(f"{name} = {shown}: {msg}")
    return v


def parse_schedule(name: str, value: Any) -> tuple[Piece, ...]:
    """Parse a schedule: a number (constant) or a list of pieces.

    Each piece is a table with ``until`` (end time, s; ``inf`` allowed) and one of
    ``value = c`` (constant), ``rate = r`` (linear, continuing from the previous piece's
    end value), or ``start = a, rate = r`` (linear from ``a``; may jump).  Units: the
    quantity's (m/s or deg) and per second.  Returned in the same units; the simulation
    layer converts degrees to radians.
    """
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = to_float(name, value)
        if not math.isfinite(value):
            raise ConfigError(f"{name} = {value}: must be finite")
        return (Piece(math.inf, value, 0.0),)
    if isinstance(value, tuple) and all(isinstance(p, Piece) for p in value) and value:
        return value
    if not isinstance(value, list | tuple) or not value:
        raise ConfigError(
            f"{name} = {value!r}: must be a number or a non-empty list of pieces "
            "like {until = 30, value = 0}"
        )
    if len(value) > MAX_SCHEDULE_PIECES:
        raise ConfigError(f"{name}: {len(value)} pieces; at most {MAX_SCHEDULE_PIECES} are allowed")
    pieces = []
    prev_end_t = 0.0
    prev_end_v = None
    for i, pc in enumerate(value):
        where = f"{name}[{i}]"
        if isinstance(pc, Piece):
            pc = piece_to_dict(pc)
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
            if isinstance(v2, bool) or not isinstance(v2, numbers.Real):
                raise ConfigError(f"{where}.{k2} = {v2!r}: must be a number")
        pc = {k2: to_float(f"{where}.{k2}", v2) for k2, v2 in pc.items()}
        until = pc["until"]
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


def build_section(section: str, cls: type, data: dict):
    """Validate the table ``data`` as section ``[section]`` of class ``cls``; fill defaults."""
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if k not in fields:
            raise ConfigError(
                f"unknown key {section}.{k}; valid keys in [{section}]: {', '.join(fields)}"
            )
    kwargs = {k: coerce(section, k, fields[k], v) for k, v in data.items()}
    # defaults for list-kind fields are lists: coerce them too so every value is a tuple
    for name, f in fields.items():
        if name in kwargs:
            continue
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            what = f.metadata.get("doc") or "a value"  # a plug-in's plain field has no doc
            raise ConfigError(f"{section}.{name}: missing (required): {what}")
        if f.default is dataclasses.MISSING:
            kwargs[name] = coerce(section, name, f, f.default_factory())
        elif f.metadata.get("kind") in ("schedule", "section"):
            kwargs[name] = coerce(section, name, f, f.default)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - defensive
        raise ConfigError(f"[{section}]: {exc}") from None


def piece_to_dict(p: Piece) -> dict:
    """A schedule piece as the table that :func:`parse_schedule` reads back."""
    return {"until": p.until, "start": p.start, "rate": p.rate}


def section_to_dict(sec) -> dict:
    """A section's values as plain TOML-ready data."""
    d = {}
    for f in dataclasses.fields(sec):
        v = getattr(sec, f.name)
        if f.metadata.get("kind") == "schedule":
            v = [piece_to_dict(p) for p in v]
        elif f.metadata.get("kind") == "section":
            v = section_to_dict(v)
        elif v is None:
            continue  # unset optional value: TOML has no null
        elif isinstance(v, tuple):
            v = [list(x) if isinstance(x, tuple) else x for x in v]
        d[f.name] = v
    return d


def field_names(cls) -> list[str]:
    """The keys of a section class."""
    return [f.name for f in dataclasses.fields(cls) if f.init]
