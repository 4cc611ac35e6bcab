"""Validated simulation configuration: frozen dataclasses, TOML files, ``--set`` overrides.

A configuration is a TOML document (every key optional; the defaults are the paper's values
where the paper gives one).  ``base = "paper-s1"`` at the top of a file starts from a
built-in scenario (or another file) and overrides it.  Unknown sections and keys are errors
that name the key and list the valid ones.  :mod:`.sections` lists the core sections; each
model adds its own (``quadwind models``).
"""

from ..schema import ConfigError, Piece, parse_schedule
from .core import (
    DISPERSION_KINDS,
    Config,
    Key,
    check_dispersions,
    config_hash,
    from_dict,
    model_tables,
    resolve_key,
    set_dotted,
    with_values,
)
from .files import apply_sets, builtin_names, builtin_text, load, load_data, parse_set_value
from .sections import CORE, SUBSECTIONS, SimulationConfig
from .toml import dumps_toml, set_literal

__all__ = [
    "CORE",
    "DISPERSION_KINDS",
    "Config",
    "ConfigError",
    "Key",
    "Piece",
    "SUBSECTIONS",
    "SimulationConfig",
    "apply_sets",
    "builtin_names",
    "builtin_text",
    "check_dispersions",
    "config_hash",
    "dumps_toml",
    "from_dict",
    "load",
    "load_data",
    "model_tables",
    "parse_schedule",
    "parse_set_value",
    "resolve_key",
    "set_dotted",
    "set_literal",
    "with_values",
]
