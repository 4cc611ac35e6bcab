"""Study files of ``quadwind sweep``: the schema, validation, and the grid points.

``docs/sweeps.md`` describes the schema.  Every grid point's configuration is built and
validated when the study is loaded, so a bad value anywhere fails before any work starts.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import shlex
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ... import config as config_mod
from ... import plugins as plugin_mod
from ...config import Config, ConfigError
from ...config.files import refuse_nul
from ...fingerprint import code_fingerprint
from ...metrics import METRICS_VERSION, NUMERIC_METRICS
from ...schema import check_builtin_name, read_text
from ...version import __version__
from ..batch import MAX_RUNS

#: The most grid points a study may have: each point's config is built and checked up
#: front, and a point is a line of the summary (docs/sweeps.md).
MAX_POINTS = 10_000
#: The most runs one task flies: a bound on a worker's memory.
MAX_CHUNK = 10_000

#: Bumped when the layout of ``DIR/results`` or the key derivation changes.
SWEEP_FORMAT = 1

STUDY_KEYS = {
    "name": "study id (metadata)",
    "description": "free text",
    "base": "base scenario: built-in id or TOML path (relative to the study file)",
    "seeds": "runs per grid point (>= 1)",
    "seed": "base seed of every grid point's batch (>= 0)",
    "metrics": "metrics to keep (default: all); status and reason are always kept",
    "tolerance": "success threshold on success_metric, m (default 1.0)",
    "success_metric": "metric compared with tolerance (default rms_pos_after20)",
    "chunk": "runs per task (0 = automatic, see docs/sweeps.md)",
    "set": "table of fixed overrides section.key = value",
}


SUMMARY_KEYS = {
    "by": "grid axis drawn as separate series (default controller.kind if swept)",
    "metrics": "error metrics summarised per grid point (default: rms_pos_after20, "
    "peak_rotor_after20, power_ratio that are kept)",
    "worst": "worst runs listed per series (default 5)",
    "worst_metric": "metric ranking the worst runs (default: the success metric)",
    "level": "success rate that counts as 'keeps the path' in the headline (default 0.9)",
}


QUICK_KEYS = {
    "seeds": "runs per grid point (default 3)",
    "values": "values kept per axis: first, last and evenly between (default 3)",
    "duration": "simulation.duration, s (default 30; the *_after20 metrics need > 20)",
}


TOP_TABLES = ("study", "grid", "random", "summary", "quick", "plugins")


DEFAULT_SUMMARY_METRICS = ("rms_pos_after20", "peak_rotor_after20", "power_ratio")


@dataclass(frozen=True)
class Point:
    """One grid point: its index, its axis values and the config they give."""

    index: int
    values: dict
    sets: tuple  # ``--set`` strings: study sets, quick duration, then the grid values
    config: Config


@dataclass
class Study:
    """A validated study (see :func:`load_study`)."""

    source: str
    name: str
    description: str
    base: str  # as used on the command line by the replay command
    seeds: int
    seed: int
    metrics: tuple
    tolerance: float
    success_metric: str
    chunk: int
    sets: dict
    grid: dict
    random: dict
    summary: dict
    quick: dict | None
    canonical: dict = field(repr=False)
    points: list = field(repr=False, default_factory=list)
    hash: str = ""

    @property
    def n_runs(self) -> int:
        return self.seeds * len(self.points)

    @property
    def axes(self) -> list[str]:
        return list(self.grid)


def builtin_study_names() -> list[str]:
    """Ids of the studies shipped with the package."""
    files = resources.files("quadwind") / "studies"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def _read_study(source: str) -> tuple[dict, Path | None]:
    p = Path(source)
    # a path only if it says so: a folder named like a built-in study (a previous
    # --out paper-robustness) must not hide it
    if p.suffix == ".toml" or p.is_file():
        if p.is_dir():
            raise ConfigError(f"{source}: a folder, not a study file (STUDY.toml or a built-in id)")
        if not p.is_file():
            raise ConfigError(f"{source}: no such study file")
        text, here = read_text(p), p.parent
    else:
        check_builtin_name(source, "unknown study", builtin_study_names())
        path = resources.files("quadwind") / "studies" / f"{source}.toml"
        if not path.is_file():
            raise ConfigError(
                f"unknown study {source!r}; built-in studies: {', '.join(builtin_study_names())}"
            )
        text, here = read_text(path), None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    refuse_nul(data, "", f"{source}: ")
    return data, here


def _load_plugins(data: dict, source: str, here: Path | None, allow: bool) -> None:
    """Load the files of a study's ``[plugins]`` (relative to the study file), if allowed.

    As a scenario's: opening a study must not run code the user did not ask for.
    """
    table = data.get("plugins")
    if table is None:
        return
    files = table.get("files", []) if isinstance(table, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise ConfigError(f"{source}: [plugins] files must be a list of file paths")
    _check_table_keys(table, {"files": ""}, f"{source}: [plugins]")
    root = here if here is not None else Path.cwd()
    paths = [str((root / f).resolve()) for f in files]
    if paths and not allow:
        raise ConfigError(
            f"{source}: names plug-in files ({', '.join(paths)}), which run code when "
            "loaded; allow them with --allow-plugins (allow_plugins=True from Python)"
        )
    plugin_mod.load_files(paths)


def _flatten(table: dict, where: str, leaf) -> dict:
    """``{"wind": {"speed": v}}`` (an unquoted dotted key) -> ``{"wind.speed": v}``."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    out = {}
    for k, v in table.items():
        if "." not in k and isinstance(v, dict) and not leaf(v):
            for k2, v2 in v.items():
                out[f"{k}.{k2}"] = v2
        else:
            out[k] = v
    return out


def _check_key(key: str, where: str) -> None:
    if key in EVENT_KEYS:  # a whole list of events per value, e.g. [grid] faults = [[], [...]]
        return
    config_mod.resolve_key(key, where)


EVENT_KEYS = ("faults", "gusts")  # config.events.EVENTS: arrays of tables, set whole
toml_literal = config_mod.set_literal  # one writer of --set values for the whole package


def _pick(values: list, k: int) -> list:
    """``k`` values: the first, the last and evenly spaced between."""
    if len(values) <= k:
        return list(values)
    idx = sorted({int(round(i)) for i in np.linspace(0, len(values) - 1, k)})
    return [values[i] for i in idx]


def _as_int(v, where, lo):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(f"{where} = {v!r}: must be a whole number >= {lo}")
    return v


def _as_float(v, where, positive=True):
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{where} = {v!r}: must be a finite number")
    if positive and v <= 0:
        raise ConfigError(f"{where} = {v!r}: must be > 0")
    return float(v)


def _check_table_keys(table: dict, allowed: dict, where: str) -> None:
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{where}: unknown key {k!r}; valid keys: {', '.join(allowed)}")


def load_study(source: str, quick: bool = False, allow_plugins: bool = False) -> Study:
    """Read and validate a study; every error is a :class:`ConfigError` naming the problem.

    All grid points' configurations are built here, so a bad value anywhere fails before
    any work starts.  ``quick`` applies the ``[quick]`` reduction (few values per axis, few
    seeds, a short flight).
    """
    data, here = _read_study(source)
    for k in data:
        if k not in TOP_TABLES:
            raise ConfigError(
                f"{source}: unknown table [{k}]; valid tables: {', '.join(TOP_TABLES)}"
            )
    st = data.get("study")
    if not isinstance(st, dict):
        raise ConfigError(f"{source}: missing [study] table (with at least base = ...)")
    # before the base: the models of the study's plug-ins are keys the base and grid may name
    _load_plugins(data, source, here, allow_plugins)
    _check_table_keys(st, STUDY_KEYS, f"{source}: [study]")
    base = st.get("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{source}: [study] base = {base!r}: must name a scenario id or file")
    if here is not None and base.endswith(".toml") and not Path(base).is_absolute():
        base = str(here / base)
    # the base's plug-ins first: their models' sections are keys the study may name
    try:
        config_mod.load(base, allow_plugins=allow_plugins)
    except ConfigError as exc:
        raise ConfigError(f"{source}: [study] base: {exc}") from None
    seeds = _as_int(st.get("seeds", 10), f"{source}: [study] seeds", 1)
    seed = _as_int(st.get("seed", 1), f"{source}: [study] seed", 0)
    chunk = _as_int(st.get("chunk", 0), f"{source}: [study] chunk", 0)
    if chunk > MAX_CHUNK:
        raise ConfigError(f"{source}: [study] chunk = {chunk}: at most {MAX_CHUNK} runs a task")
    tolerance = _as_float(st.get("tolerance", 1.0), f"{source}: [study] tolerance")
    success_metric = st.get("success_metric", "rms_pos_after20")
    if success_metric not in NUMERIC_METRICS:
        raise ConfigError(
            f"{source}: [study] success_metric = {success_metric!r}: unknown metric; "
            f"metrics: {', '.join(NUMERIC_METRICS)}"
        )
    metrics = st.get("metrics", list(NUMERIC_METRICS))
    if not isinstance(metrics, list) or not metrics:
        raise ConfigError(f"{source}: [study] metrics = {metrics!r}: must be a non-empty list")
    for m in metrics:
        if m not in NUMERIC_METRICS:
            raise ConfigError(
                f"{source}: [study] metrics: unknown metric {m!r}; metrics: "
                f"{', '.join(NUMERIC_METRICS)}"
            )
    metrics = [m for m in NUMERIC_METRICS if m in metrics or m in (success_metric, "diverged_at")]

    sets = _flatten(st.get("set", {}), f"{source}: [study.set]", leaf=lambda v: False)
    grid = _flatten(data.get("grid", {}), f"{source}: [grid]", leaf=lambda v: False)
    random = _flatten(
        data.get("random", {}),
        f"{source}: [random]",
        leaf=lambda v: bool(v) and set(v) <= set(config_mod.DISPERSION_KINDS),
    )
    for k in sets:
        _check_key(k, f"{source}: [study.set]")
    for k, vals in grid.items():
        _check_key(k, f"{source}: [grid]")
        if not isinstance(vals, list) or not vals:
            raise ConfigError(
                f"{source}: [grid] {k} = {vals!r}: must be a non-empty list of values"
            )
        if k in EVENT_KEYS:
            # each value is a whole list of events; the sweep carries it as its --set text
            # (a hashable label for tables and figures, and exactly what a replay passes)
            if not all(isinstance(v, list) for v in vals):
                raise ConfigError(
                    f"{source}: [grid] {k}: each value must be a list of tables, e.g. "
                    f'[[], [{{rotor = 1, time = 30.0, kind = "loss", effectiveness = 0.5}}]]'
                )
            grid[k] = vals = [toml_literal(v) for v in vals]
        if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
            raise ConfigError(f"{source}: [grid] {k} = {vals!r}: repeated value")
        if k in sets:
            raise ConfigError(f"{source}: {k} is both in [study.set] and [grid]; keep one")
    for k in random:
        if k in grid or k in sets:
            raise ConfigError(f"{source}: [random] {k} is also fixed or swept; keep one")

    summary = dict(data.get("summary", {}))
    _check_table_keys(summary, SUMMARY_KEYS, f"{source}: [summary]")
    quick_tbl = dict(data.get("quick", {}))
    _check_table_keys(quick_tbl, QUICK_KEYS, f"{source}: [quick]")
    q = {
        "seeds": _as_int(quick_tbl.get("seeds", 3), f"{source}: [quick] seeds", 1),
        "values": _as_int(quick_tbl.get("values", 3), f"{source}: [quick] values", 1),
        "duration": _as_float(quick_tbl.get("duration", 30.0), f"{source}: [quick] duration"),
    }
    if quick:
        seeds = min(seeds, q["seeds"])
        grid = {k: _pick(v, q["values"]) for k, v in grid.items()}

    # the size of the plan before any of it is built: refuse what cannot be planned
    n_points = math.prod(len(v) for v in grid.values())
    if n_points > MAX_POINTS:
        raise ConfigError(
            f"{source}: [grid]: {' x '.join(str(len(v)) for v in grid.values())} = "
            f"{n_points:,} grid points; at most {MAX_POINTS:,} (split the study)"
        )
    if seeds * n_points > MAX_RUNS:
        raise ConfigError(
            f"{source}: [study] seeds = {seeds:,} x {n_points:,} grid points = "
            f"{seeds * n_points:,} runs; at most {MAX_RUNS:,} (split the study)"
        )

    # the study's base: base scenario + fixed sets (+ quick duration) + dispersions
    base_sets = [f"{k}={toml_literal(v)}" for k, v in sets.items()]
    if quick:
        base_sets.append(f"simulation.duration={toml_literal(q['duration'])}")
    disp_sets = [f"dispersions.{k}={toml_literal(v)}" for k, v in random.items()]
    try:
        study_base = config_mod.load(base, base_sets + disp_sets, allow_plugins=allow_plugins)
    except ConfigError as exc:
        if quick:  # blame [quick] duration if the study loads without it
            try:
                config_mod.load(base, base_sets[:-1] + disp_sets, allow_plugins=allow_plugins)
            except ConfigError:
                pass
            else:
                raise ConfigError(
                    f"{source}: [quick] duration = {q['duration']:g}: {exc}"
                ) from None
        raise ConfigError(f"{source}: [study] base / [study.set] / [random]: {exc}") from None
    for k, vals in grid.items():
        for v in vals:
            try:
                if k in EVENT_KEYS:  # a list of events: validated through --set's parser
                    config_mod.load(base, [*base_sets, f"{k}={v}"])
                else:
                    config_mod.with_values(study_base, {k: v})
            except ConfigError as exc:
                raise ConfigError(f"{source}: [grid] {k} = {v!r}: {exc}") from None

    # summary options (validated now, used at the end)
    by = summary.get("by", "controller.kind" if "controller.kind" in grid else None)
    if by is not None and by not in grid:
        raise ConfigError(f"{source}: [summary] by = {by!r}: not a grid axis ({', '.join(grid)})")
    smetrics = summary.get("metrics", [m for m in DEFAULT_SUMMARY_METRICS if m in metrics])
    if not isinstance(smetrics, list):
        raise ConfigError(f"{source}: [summary] metrics = {smetrics!r}: must be a list")
    for m in smetrics:
        if m not in metrics:
            raise ConfigError(
                f"{source}: [summary] metrics: {m!r} is not a kept metric ({', '.join(metrics)})"
            )
    worst_metric = summary.get("worst_metric", success_metric)
    if worst_metric not in metrics:
        raise ConfigError(f"{source}: [summary] worst_metric = {worst_metric!r}: not a kept metric")
    summ = {
        "by": by,
        "metrics": list(smetrics),
        "worst": _as_int(summary.get("worst", 5), f"{source}: [summary] worst", 0),
        "worst_metric": worst_metric,
        "level": _as_float(summary.get("level", 0.9), f"{source}: [summary] level"),
    }
    if not 0 < summ["level"] <= 1:
        raise ConfigError(
            f"{source}: [summary] level = {summ['level']:g}: a success rate, must be > 0 and <= 1"
        )

    canonical = {
        "format": SWEEP_FORMAT,
        "quadwind": __version__,
        "code": code_fingerprint(),
        "metrics_version": METRICS_VERSION,
        "study": {
            "base": st.get("base"),
            "seeds": seeds,
            "seed": seed,
            "metrics": metrics,
            "tolerance": tolerance,
            "success_metric": success_metric,
            "chunk": chunk,
            "set": sets,
            "name": st.get("name", ""),
        },
        "grid": grid,
        "random": random,
        "quick": q if quick else None,
        # the resolved base: editing the base scenario file changes the study too
        "base_config": study_base.to_dict(),
    }
    study = Study(
        source=source,
        name=str(st.get("name", Path(source).stem)),
        description=str(st.get("description", "")),
        base=base,
        seeds=seeds,
        seed=seed,
        metrics=tuple(metrics),
        tolerance=tolerance,
        success_metric=success_metric,
        chunk=chunk,
        sets=sets,
        grid=grid,
        random=random,
        summary=summ,
        quick=q if quick else None,
        canonical=canonical,
    )
    from ...sim import check as check_flyable

    events = any(k in EVENT_KEYS for k in grid)
    axes = list(grid)
    for i, combo in enumerate(itertools.product(*[grid[a] for a in axes])):
        values = dict(zip(axes, combo, strict=True))
        psets = tuple(
            base_sets
            + [f"{k}={v if k in EVENT_KEYS else toml_literal(v)}" for k, v in values.items()]
        )
        try:
            cfg = config_mod.load(base, list(psets) + disp_sets, allow_plugins=allow_plugins)
            # a fault's rotor must exist on this point's vehicle (another axis); a measured
            # wind file must be one (it failed in a worker, each chunk with a traceback)
            if events or cfg.wind.replay:
                check_flyable(cfg)
        except ConfigError as exc:
            raise ConfigError(f"{source}: grid point {values}: {exc}") from None
        study.points.append(Point(i, values, psets, cfg))
    code = _plugin_code([study_base] + [p.config for p in study.points])
    if code:  # a study of built-in models keeps the hash it had before plug-ins were hashed
        # the code of the plug-in models flown: an edited plug-in is another study, as an
        # edited base scenario is (a comment or docstring edit is not: code_digest)
        canonical["plugins"] = code
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), default=str)
    study.hash = hashlib.sha256(text.encode()).hexdigest()
    return study


def _plugin_code(configs) -> dict:
    """``{"family:model": code digest}`` of the plug-in models ``configs`` select.

    Keyed by the model, not its file's path: a study folder moved with its plug-ins keeps
    its results.
    """
    from ...models.registry import FAMILIES

    out = {}
    for cfg in configs:
        for fam in FAMILIES:
            spec = cfg.selected(fam)
            if not spec.source.get("builtin"):
                out[f"{fam}:{spec.name}"] = spec.source.get("code", "")
    return dict(sorted(out.items()))


def _run_sets(p, row: dict) -> list[str]:
    """A point's sets, then (for a dispersed run) its draws and the controller's nominal model."""
    from ...sim import model_sets

    sets = list(p.sets)
    if p.config.dispersions:
        sets += [f"{k}={toml_literal(float(row[k]))}" for k in sorted(p.config.dispersions)]
        sets += [f"{k}={toml_literal(v)}" for k, v in model_sets(p.config).items()]
    return sets


def replay_command(study: Study, row: dict) -> str:
    """The ``quadwind run`` command that replays one sweep run alone, bit-identically."""
    p = study.points[int(row["point"])]
    parts = ["quadwind", "run", study.base, "--seed", str(int(row["run_seed"]))]
    files = p.config.plugins.files
    for f in files:
        parts += ["--plugin", f]
    for s in _run_sets(p, row):
        parts += ["--set", s]
    parts += ["--out", f"replay-p{p.index}-r{int(row['run'])}"]
    return shlex.join(parts)


def replay_sets(study: Study, row: dict) -> list[str]:
    """The ``--set`` strings (with the seed) that :func:`replay_command` passes."""
    p = study.points[int(row["point"])]
    return _run_sets(p, row) + [f"simulation.seed={int(row['run_seed'])}"]
