"""TOML writing (``tomllib`` only reads): resolved configs and ``--set`` literals."""

from __future__ import annotations

import math
import re
from typing import Any

from ..schema import ConfigError

# TOML's basic strings hold no control character but the tab: each is escaped, or a
# description holding a newline (or ESC, DEL) made a config.toml that could not be read back
_ESCAPES = {
    "\\": "\\\\",
    '"': '\\"',
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}
_SPECIAL = re.compile(r'[\\"\x00-\x1f\x7f]')


def _toml_string(v: str) -> str:
    return '"' + _SPECIAL.sub(lambda m: _ESCAPES.get(m[0], f"\\u{ord(m[0]):04x}"), v) + '"'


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
        return _toml_string(v)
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


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _toml_value(k)


def _table(lines: list, name: str, tbl: dict) -> None:
    subs = {k: v for k, v in tbl.items() if isinstance(v, dict) and k != "dispersions"}
    if lines:
        lines.append("")
    lines.append(f"[{name}]")
    for k, v in tbl.items():
        if k not in subs:
            lines.append(f"{_key(k)} = {_toml_value(v)}")
    for k, v in subs.items():
        _table(lines, f"{name}.{_key(k)}", v)


def dumps_toml(data: dict) -> str:
    """Write nested dict data as TOML text (sub-tables, e.g. ``[controller.model]``, too)."""
    lines = []
    for k, v in data.items():
        if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict)):
            lines.append(f"{_key(k)} = {_toml_value(v)}")
    for sec, tbl in data.items():
        if isinstance(tbl, list) and tbl and all(isinstance(e, dict) for e in tbl):
            for e in tbl:  # an array of tables: [[gusts]], [[faults]]
                lines += ["", f"[[{_key(sec)}]]"]
                lines += [f"{_key(k)} = {_toml_value(v)}" for k, v in e.items()]
            continue
        if isinstance(tbl, dict):
            if sec == "dispersions":
                if lines:
                    lines.append("")
                lines.append("[dispersions]")
                lines += [f"{_key(k)} = {_toml_value(v)}" for k, v in tbl.items()]
            else:
                _table(lines, _key(sec), tbl)
    return "\n".join(lines) + "\n"
