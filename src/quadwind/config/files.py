"""Scenario files: built-in ids, TOML with ``base = ...`` inheritance, ``--set``, plug-ins.

``load(source, sets)`` reads a TOML file or a built-in scenario, resolves its ``base`` chain,
loads the plug-in files it names (only when allowed: opening a file must not run code the
user did not ask for), applies the ``--set`` overrides and validates the result.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from .. import plugins as plugin_mod
from ..schema import NUL, ConfigError, check_builtin_name, read_text
from .core import Config, from_dict, set_dotted


def builtin_names() -> list[str]:
    """Ids of the built-in scenarios shipped with the package."""
    files = resources.files("quadwind") / "scenarios"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    check_builtin_name(name, "unknown built-in scenario", builtin_names())
    path = resources.files("quadwind") / "scenarios" / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(
            f"unknown built-in scenario {name!r}; built-ins: {', '.join(builtin_names())}"
        )
    return read_text(path, f"built-in {name}")


def refuse_nul(value: Any, name: str, where: str = "") -> None:
    """Refuse a NUL byte in any string or key of ``value``, parsed TOML data named ``name``.

    No file name can hold one and no text needs one; a path holding one was "internal
    error: embedded null byte" when it was resolved, and a description one an unreadable
    config.toml.
    """
    if isinstance(value, str):
        if "\x00" in value:
            raise ConfigError(f"{where}{name} = {value!r}: {NUL}")
    elif isinstance(value, dict):
        for k, v in value.items():
            refuse_nul(k, f"{name}.{k}" if name else str(k), where)
            refuse_nul(v, f"{name}.{k}" if name else str(k), where)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            refuse_nul(v, f"{name}[{i}]", where)


def _parse_toml(text: str, where: str) -> dict:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    refuse_nul(data, "", f"{where}: ")
    return data


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for sec, val in over.items():
        if isinstance(val, dict) and isinstance(out.get(sec), dict):
            out[sec] = _merge(out[sec], val)
        else:
            out[sec] = val
    return out


def load_data(source: str, _depth: int = 0) -> dict:
    """Parsed TOML of a file path or built-in id, with ``base = ...`` resolved.

    ``[plugins] files`` are made absolute, relative to the file that names them, and
    collected over the base chain.
    """
    if _depth > 8:
        raise ConfigError(f"{source}: 'base' chain is deeper than 8 (a cycle?)")
    p = Path(source)
    # a path only if it says so: a folder named like a built-in (e.g. --out hover) must not hide it
    if p.suffix == ".toml" or p.is_file():
        if p.is_dir():
            raise ConfigError(
                f"{source}: is a directory, not a file; give a TOML file or a built-in scenario id"
            )
        if not p.is_file():
            raise ConfigError(f"{source}: no such file")
        data = _parse_toml(read_text(p), str(p))
        here = p.parent
    else:
        data = _parse_toml(builtin_text(source), f"built-in {source}")
        here = None
    wind = data.get("wind")
    if isinstance(wind, dict) and isinstance(wind.get("replay"), str) and wind["replay"]:
        root = here if here is not None else Path.cwd()
        wind["replay"] = str((root / wind["replay"]).resolve())  # relative to the file naming it
    plugins = data.get("plugins")
    if plugins is not None:
        files = plugins.get("files", []) if isinstance(plugins, dict) else None
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise ConfigError(f"{source}: [plugins] files must be a list of file paths")
        root = here if here is not None else Path.cwd()
        data["plugins"] = {"files": [str((root / f).resolve()) for f in files]}
    base = data.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"{source}: base = {base!r} must be a scenario id or a file path")
        bpath = base
        if here is not None and base.endswith(".toml") and not Path(base).is_absolute():
            bpath = str(here / base)
        try:
            merged = load_data(bpath, _depth + 1)
        except ConfigError as exc:  # "nosuch.toml: no such file" did not say who named it
            if "'base' chain is deeper" in str(exc):  # a cycle: said once, not 8 times
                raise
            raise ConfigError(f"{source}: base = {base!r}: {exc}") from None
        files = merged.get("plugins", {}).get("files", []) + data.get("plugins", {}).get(
            "files", []
        )
        data = _merge(merged, data)
        if files:
            data["plugins"] = {"files": list(dict.fromkeys(files))}
    return data


def parse_set_value(text: str) -> Any:
    """Parse the value of ``--set k=v`` as a TOML value; a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


def apply_sets(data: dict, sets: list[str]) -> dict:
    """Apply ``section.key=value`` overrides to parsed TOML data (a copy)."""
    data = _deepcopy(data)
    for s in sets or []:
        if "=" not in s:
            raise ConfigError(f"--set {s}: must be section.key=value")
        k, v = s.split("=", 1)
        value = parse_set_value(v.strip())
        refuse_nul(value, k.strip(), "--set ")
        set_dotted(data, k.strip(), value)
    return data


def load(
    source: str,
    sets: list[str] | None = None,
    *,
    plugins: list[str] | tuple = (),
    allow_plugins: bool = False,
) -> Config:
    """Load a config from a TOML file or built-in id, apply ``--set`` overrides, validate.

    Parameters
    ----------
    source : str or path-like
        A built-in scenario id (``quadwind scenario list``) or a TOML file.
    sets : list of str, optional
        ``section.key=value`` overrides.
    plugins : sequence of str
        Plug-in model files to load first (the command line's ``--plugin``).
    allow_plugins : bool
        Load the plug-in files that the TOML names in ``[plugins] files``; without it such a
        file is refused (it would run code).
    """
    if isinstance(source, os.PathLike):
        source = os.fspath(source)
    if not isinstance(source, str):
        raise ConfigError(
            f"load(source={source!r}): source must be a built-in scenario id "
            f"({', '.join(builtin_names())}) or the path of a TOML file"
        )
    # a lone string would be iterated a character at a time ("--set s: must be ...")
    if sets is not None and (
        isinstance(sets, str)
        or not isinstance(sets, list | tuple)
        or not all(isinstance(s, str) for s in sets)
    ):
        raise ConfigError(
            f"load(sets={sets!r}): sets must be a list of 'section.key=value' strings, "
            'e.g. ["simulation.duration=10"]'
        )
    plugin_mod.load_files(plugins)
    data = load_data(source)
    named = data.get("plugins", {}).get("files", [])
    if named:
        if not allow_plugins:
            raise ConfigError(
                f"{source}: names plug-in files ({', '.join(named)}), which run code when "
                "loaded; allow them with --allow-plugins (allow_plugins=True from Python)"
            )
        plugin_mod.load_files(named)
    data = apply_sets(data, sets or [])
    wind = data.get("wind")
    if isinstance(wind, dict) and isinstance(wind.get("replay"), str) and wind["replay"]:
        wind["replay"] = str(Path(wind["replay"]).expanduser().resolve())  # --set: from the cwd
    data.pop("plugins", None)
    cfg = from_dict(data)
    # the resolved config records the files its models come from: what a rerun must load
    files = tuple(plugin_mod.files_of(cfg))
    return dataclasses.replace(cfg, plugins=dataclasses.replace(cfg.plugins, files=files))
