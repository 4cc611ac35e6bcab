"""Robustness studies at scale: a grid of scenarios x many seeds, run on Dask, resumable.

A *study* (a TOML file, or a built-in id from ``src/quadwind/studies/``) names a base
scenario, fixed overrides, the grid axes to vary, random dispersions, the metrics to keep
and the summaries to draw; ``docs/sweeps.md`` describes the schema.  :func:`run_sweep`
expands it into grid points, cuts each point's seeds into chunks, runs every chunk as one
Dask task (one :func:`quadwind.batch.simulate_batch` call), and writes one Parquet file per
finished chunk under ``DIR/results/``.

Keys and resuming
    The *study hash* is the SHA-256 of the canonical JSON of the study (all tables but
    ``[summary]``), the fully resolved base configuration, the package version and the
    metrics version.  A chunk's key hashes the study hash, the chunk's grid values and its
    run range; its file name carries the key.  A rerun skips every chunk whose file exists,
    so an interrupted sweep resumes where it stopped.  ``DIR/study.json`` records the hash
    and the chunk size: a different study in the same ``DIR`` is refused unless ``force``.

Seeds
    Every grid point runs runs ``0 .. seeds-1`` of a batch with base seed ``[study] seed``:
    the same turbulence and the same dispersion draws at every grid point (common random
    numbers), so controllers and wind speeds are compared on identical gusts.

Dask is imported only inside :func:`run_sweep` (``pip install 'quadwind[dask]'``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import shlex
import shutil
import sys
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from . import __version__
from . import config as config_mod
from .config import Config, ConfigError
from .fingerprint import code_fingerprint
from .metrics import METRICS_VERSION, NUMERIC_METRICS
from .output import write_atomic, write_text_atomic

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
TOP_TABLES = ("study", "grid", "random", "summary", "quick")
DEFAULT_SUMMARY_METRICS = ("rms_pos_after20", "peak_rotor_after20", "power_ratio")


# --------------------------------------------------------------------------------------
# study files


@dataclass(frozen=True)
class Point:
    """One grid point: its index, its axis values and the config they give."""

    index: int
    values: dict
    sets: tuple  # ``--set`` strings: study sets, quick duration, then the grid values
    config: Config


@dataclass(frozen=True)
class Chunk:
    """Runs ``start .. start + n - 1`` of one grid point."""

    point: int
    start: int
    n: int
    key: str

    @property
    def filename(self) -> str:
        return (
            f"p{self.point:05d}-r{self.start:06d}-{self.start + self.n - 1:06d}-{self.key}.parquet"
        )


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
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"{source}: no such study file")
        text, here = p.read_text(), p.parent
    else:
        path = resources.files("quadwind") / "studies" / f"{source}.toml"
        if not path.is_file():
            raise ConfigError(
                f"unknown study {source!r}; built-in studies: {', '.join(builtin_study_names())}"
            )
        text, here = path.read_text(), None
    try:
        return tomllib.loads(text), here
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None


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
    sec, dot, name = key.partition(".")
    if not dot or not name or "." in name:
        raise ConfigError(f"{where} {key}: must name a parameter as 'section.key', e.g. wind.speed")
    if sec not in config_mod.SECTIONS:
        raise ConfigError(
            f"{where} {key}: unknown section [{sec}]; valid sections: "
            f"{', '.join(config_mod.SECTIONS)}"
        )
    fields = [f.name for f in dataclasses.fields(config_mod.SECTIONS[sec]) if f.init]
    if name not in fields:
        raise ConfigError(
            f"{where} {key}: unknown key {sec}.{name}; valid keys in [{sec}]: {', '.join(fields)}"
        )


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


def load_study(source: str, quick: bool = False) -> Study:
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
    _check_table_keys(st, STUDY_KEYS, f"{source}: [study]")
    base = st.get("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{source}: [study] base = {base!r}: must name a scenario id or file")
    if here is not None and base.endswith(".toml") and not Path(base).is_absolute():
        base = str(here / base)
    seeds = _as_int(st.get("seeds", 10), f"{source}: [study] seeds", 1)
    seed = _as_int(st.get("seed", 1), f"{source}: [study] seed", 0)
    chunk = _as_int(st.get("chunk", 0), f"{source}: [study] chunk", 0)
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

    # the study's base: base scenario + fixed sets (+ quick duration) + dispersions
    base_sets = [f"{k}={toml_literal(v)}" for k, v in sets.items()]
    if quick:
        base_sets.append(f"simulation.duration={toml_literal(q['duration'])}")
    disp_sets = [f"dispersions.{k}={toml_literal(v)}" for k, v in random.items()]
    try:
        study_base = config_mod.load(base, base_sets + disp_sets)
    except ConfigError as exc:
        raise ConfigError(f"{source}: [study] base / [study.set] / [random]: {exc}") from None
    for k, vals in grid.items():
        for v in vals:
            try:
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
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), default=str)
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
        hash=hashlib.sha256(text.encode()).hexdigest(),
    )
    axes = list(grid)
    for i, combo in enumerate(itertools.product(*[grid[a] for a in axes])):
        values = dict(zip(axes, combo, strict=True))
        psets = tuple(base_sets + [f"{k}={toml_literal(v)}" for k, v in values.items()])
        try:
            cfg = config_mod.load(base, list(psets) + disp_sets)
        except ConfigError as exc:
            raise ConfigError(f"{source}: grid point {values}: {exc}") from None
        study.points.append(Point(i, values, psets, cfg))
    return study


# --------------------------------------------------------------------------------------
# chunks


def auto_chunk(seeds: int, n_points: int, workers: int) -> int:
    """Runs per task: ``min(seeds, max(8, ceil(total / (4 workers))))``.

    About four tasks per worker balance the load (diverged runs finish early) while each
    task still flies at least 8 runs, so scheduling and per-task overhead stay small.
    """
    total = seeds * n_points
    return max(1, min(seeds, max(8, math.ceil(total / (4 * max(1, workers))))))


def plan_chunks(study: Study, chunk: int) -> list[Chunk]:
    """Every chunk of the study, with its key."""
    out = []
    for p in study.points:
        gv = json.dumps(p.values, sort_keys=True, default=str)
        for start in range(0, study.seeds, chunk):
            n = min(chunk, study.seeds - start)
            key = hashlib.sha256(f"{study.hash}|{gv}|{start}|{n}".encode()).hexdigest()[:16]
            out.append(Chunk(p.index, start, n, key))
    return out


def run_chunk(cfg: Config, n: int, seed: int, start: int, metrics: tuple) -> dict:
    """One task: runs ``start .. start+n-1`` of the batch ``(cfg, seed)``, one thread.

    Returns plain numpy columns (small to ship back to the client).
    """
    from .batch import simulate_batch

    res = simulate_batch(cfg, n, seed, start=start, threads=1)
    m = res.metrics
    out = {"run": m["run"], "run_seed": m["seed"]}
    for k in sorted(cfg.dispersions):
        out[k] = m[k]
    out["status"] = m["status"].astype(str)
    out["reason"] = m["reason"].astype(str)
    for k in metrics:
        out[k] = m[k]
    out["wall_time"] = m["wall_time"]
    return out


def _axis_array(vals: list, n: int):
    import pyarrow as pa

    v = vals[0]
    if all(isinstance(x, bool) for x in vals):
        return pa.array([v] * n, pa.bool_())
    if all(isinstance(x, int | float) and not isinstance(x, bool) for x in vals):
        return pa.array([float(v)] * n, pa.float64())
    if all(isinstance(x, str) for x in vals):
        return pa.array([v] * n, pa.string())
    return pa.array([toml_literal(v)] * n, pa.string())


def chunk_table(study: Study, chunk: Chunk, cols: dict):
    """The Parquet table of one finished chunk: grid values, then the task's columns."""
    import pyarrow as pa

    n = len(cols["run"])
    point = study.points[chunk.point]
    arrays = {"point": pa.array([chunk.point] * n, pa.int32())}
    for a in study.axes:
        arrays[a] = _axis_array([point.values[a]] + study.grid[a], n)
    for k, v in cols.items():
        arrays[k] = pa.array(v)
    return pa.table(arrays)


def _write_atomic(table, path: Path) -> None:
    import pyarrow.parquet as pq

    write_atomic(path, lambda tmp: pq.write_table(table, tmp))


# --------------------------------------------------------------------------------------
# the sweep


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out: Path
    study: Study
    chunks_total: int
    chunks_skipped: int
    chunks_computed: int
    chunks_failed: int
    runs_computed: int
    wall_time: float
    complete: bool
    chunk_size: int
    summary: Path | None = None


def _prepare_dir(out: Path, study: Study, force: bool, chunk: int) -> int:
    """Check ``DIR/study.json``; returns the chunk size to use (the recorded one if any)."""
    meta = out / "study.json"
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("hash") == study.hash:
            return int(old["chunk_size"])
        if not force:
            raise ConfigError(
                f"{out} holds results of another study ({old.get('name', '?')}, hash "
                f"{str(old.get('hash', '?'))[:12]}; this study is {study.hash[:12]}); "
                "use another --out, or --force to discard them"
            )
        for name in ("results", "figures"):
            shutil.rmtree(out / name, ignore_errors=True)
        for name in ("study.json", "SUMMARY.md"):
            (out / name).unlink(missing_ok=True)
    elif out.exists() and (out / "results").exists() and not force:
        raise ConfigError(f"{out}/results exists without study.json; use --force to discard it")
    elif force:
        shutil.rmtree(out / "results", ignore_errors=True)
    (out / "results").mkdir(parents=True, exist_ok=True)
    doc = {
        "name": study.name,
        "hash": study.hash,
        "chunk_size": chunk,
        "source": study.source,
        "n_points": len(study.points),
        "seeds": study.seeds,
        "n_runs": study.n_runs,
        "study": study.canonical,
    }
    write_text_atomic(meta, json.dumps(doc, indent=1, sort_keys=True, default=str))
    return chunk


def _client(scheduler: str | None, workers: int, log):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError(
            "quadwind sweep needs Dask distributed: pip install 'quadwind[dask]'"
        ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        client.wait_for_workers(1, timeout=60)
        log(f"Dask scheduler {scheduler}: dashboard {client.dashboard_link}")
        return client, None
    n = workers or os.cpu_count() or 1
    try:
        import bokeh  # noqa: F401

        dash = ":0"
    except ImportError:
        dash = None
    # processes with one thread each: a crash in a flight takes down one worker, not the
    # client, and the Python metric code runs without contention for one GIL
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=dash,
        host="127.0.0.1",
    )
    client = Client(cluster)
    if dash is not None:
        log(f"local Dask cluster, {n} workers: dashboard {client.dashboard_link}")
    return client, cluster


def run_sweep(
    study: Study | str,
    out,
    *,
    scheduler: str | None = None,
    workers: int = 0,
    quick: bool = False,
    force: bool = False,
    progress: bool = True,
    summarize: bool = True,
    max_chunks: int | None = None,
    on_chunk=None,
    log=None,
) -> SweepOutcome:
    """Run (or resume) a study; see the module docstring.

    Parameters
    ----------
    study : Study or str
        A loaded study or a study file / built-in id.
    out : path
        Output directory (``results/``, ``study.json``, ``SUMMARY.md``, ``figures/``).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler; default an embedded local cluster.
    workers : int
        Local cluster workers (0 = cores); also sets the automatic chunk size.
    max_chunks : int, optional
        Stop after this many chunks were written (a test hook for an interrupted sweep).
    on_chunk : callable, optional
        Called with the number of chunks written so far after each one (a test hook).
    log : callable, optional
        Where messages go (default: print to stderr).
    """
    t0 = time.perf_counter()
    log = log or (lambda s: print(s, file=sys.stderr))
    if isinstance(study, str):
        study = load_study(study, quick=quick)
    if workers < 0:
        raise ConfigError(f"--workers {workers}: must be >= 0")
    out = Path(out)
    n_guess = workers or os.cpu_count() or 1
    chunk = study.chunk or auto_chunk(study.seeds, len(study.points), n_guess)
    chunk = _prepare_dir(out, study, force, chunk)
    res_dir = out / "results"
    for stale in res_dir.glob(".tmp-*"):
        stale.unlink(missing_ok=True)
    chunks = plan_chunks(study, chunk)
    todo = [c for c in chunks if not (res_dir / c.filename).exists()]
    skipped = len(chunks) - len(todo)
    log(
        f"study {study.name} ({study.hash[:12]}): {len(study.points)} grid points x "
        f"{study.seeds} seeds = {study.n_runs} runs in {len(chunks)} chunks of <= {chunk}; "
        f"{skipped} done, {len(todo)} to run"
    )
    computed = failed = runs = 0
    if todo:
        computed, failed, runs = _execute(
            study, todo, res_dir, scheduler, workers, progress, max_chunks, on_chunk, log
        )
    complete = all((res_dir / c.filename).exists() for c in chunks)
    outcome = SweepOutcome(
        out=out,
        study=study,
        chunks_total=len(chunks),
        chunks_skipped=skipped,
        chunks_computed=computed,
        chunks_failed=failed,
        runs_computed=runs,
        wall_time=time.perf_counter() - t0,
        complete=complete,
        chunk_size=chunk,
    )
    if complete and summarize:
        outcome.summary = write_summary(study, out, read_results(out, study, chunk))
    outcome.wall_time = time.perf_counter() - t0
    return outcome


def _execute(study, todo, res_dir, scheduler, workers, progress, max_chunks, on_chunk, log):
    from distributed import as_completed

    from .progress import Progress

    client, cluster = _client(scheduler, workers, log)
    bar = Progress(sum(c.n for c in todo), "runs", enabled=progress)
    computed = failed = runs = 0
    futures = []
    try:
        by_key = {}
        for c in todo:
            p = study.points[c.point]
            f = client.submit(
                run_chunk,
                p.config,
                c.n,
                study.seed,
                c.start,
                study.metrics,
                key=f"quadwind-{c.key}",
                pure=False,
            )
            by_key[f.key] = c
            futures.append(f)
        for fut in as_completed(futures):
            c = by_key[fut.key]
            try:
                cols = fut.result()
            except Exception as exc:  # a chunk that failed on the cluster (e.g. KilledWorker)
                failed += 1
                log(f"\nchunk {c.filename} failed: {type(exc).__name__}: {exc}")
                continue
            _write_atomic(chunk_table(study, c, cols), res_dir / c.filename)
            computed += 1
            runs += c.n
            bar.update(c.n)
            if on_chunk is not None:
                on_chunk(computed)
            if max_chunks is not None and computed >= max_chunks:
                break
    finally:
        bar.close()
        for f in futures:
            f.cancel()
        client.close()
        if cluster is not None:
            cluster.close()
    if failed:
        log(f"{failed} chunks failed; rerun the same command to compute them")
    return computed, failed, runs


def read_results(out, study: Study | None = None, chunk: int | None = None):
    """All finished chunks of ``DIR/results`` as one ``pyarrow.Table``, sorted by point, run.

    With ``study`` and ``chunk`` only the chunks of that plan are read.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    res_dir = Path(out) / "results"
    if study is not None:
        files = [res_dir / c.filename for c in plan_chunks(study, chunk)]
        files = [f for f in files if f.exists()]
    else:
        files = sorted(res_dir.glob("p*.parquet"))
    if not files:
        raise ConfigError(f"{res_dir}: no results")
    tbl = pa.concat_tables([pq.read_table(f) for f in files])
    return tbl.sort_by([("point", "ascending"), ("run", "ascending")])


def replay_command(study: Study, row: dict) -> str:
    """The ``quadwind run`` command that replays one sweep run alone, bit-identically."""
    p = study.points[int(row["point"])]
    parts = ["quadwind", "run", study.base, "--seed", str(int(row["run_seed"]))]
    sets = list(p.sets) + [
        f"{k}={toml_literal(float(row[k]))}" for k in sorted(p.config.dispersions)
    ]
    for s in sets:
        parts += ["--set", s]
    parts += ["--out", f"replay-p{p.index}-r{int(row['run'])}"]
    return shlex.join(parts)


def replay_sets(study: Study, row: dict) -> list[str]:
    """The ``--set`` strings (with the seed) that :func:`replay_command` passes."""
    p = study.points[int(row["point"])]
    return (
        list(p.sets)
        + [f"{k}={toml_literal(float(row[k]))}" for k in sorted(p.config.dispersions)]
        + [f"simulation.seed={int(row['run_seed'])}"]
    )


# --------------------------------------------------------------------------------------
# summaries

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n``."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the bounds are exactly 0 and 1 at k = 0 and k = n; avoid rounding noise there
    return (0.0 if k == 0 else max(0.0, c - h), 1.0 if k == n else min(1.0, c + h))


def bootstrap_median(x, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Median and a 95 % percentile-bootstrap interval (seeded: summaries are reproducible)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    med = float(np.median(x))
    if x.size == 1:
        return (med, med, med)
    rng = np.random.default_rng(seed)
    meds = np.median(x[rng.integers(0, x.size, (n_boot, x.size))], axis=1)
    lo, hi = np.percentile(meds, [2.5, 97.5])
    return (med, float(lo), float(hi))


def success_mask(study: Study, cols: dict) -> np.ndarray:
    """Success: status ``ok`` and ``success_metric < tolerance`` (NaN counts as a failure)."""
    m = np.asarray(cols[study.success_metric], float)
    with np.errstate(invalid="ignore"):
        return (np.asarray(cols["status"]) == "ok") & (m < study.tolerance)


def point_stats(study: Study, cols: dict) -> list[dict]:
    """Per grid point: runs, successes with a Wilson interval, medians with bootstrap CIs."""
    ok = success_mask(study, cols)
    status = np.asarray(cols["status"])
    pts = np.asarray(cols["point"])
    rows = []
    for p in study.points:
        sel = pts == p.index
        n = int(sel.sum())
        k = int(ok[sel].sum())
        r = {
            "point": p.index,
            **p.values,
            "n": n,
            "n_ok": int((status[sel] == "ok").sum()),
            "success": k,
            "rate": k / n if n else math.nan,
            "rate_ci": wilson(k, n),
        }
        fine = sel & (status == "ok")
        for m in study.summary["metrics"]:
            r[m] = bootstrap_median(np.asarray(cols[m], float)[fine], seed=p.index)
            x = np.asarray(cols[m], float)[fine]
            x = x[np.isfinite(x)]
            r[m + "_p10_p90"] = (
                tuple(float(v) for v in np.percentile(x, [10, 90])) if x.size else (math.nan,) * 2
            )
        rows.append(r)
    return rows


def _fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def _series(study: Study) -> list[tuple[str, list]]:
    """(axis, values) pairs; numeric axes first: the first is the headline's x axis."""

    def numeric(a):
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in study.grid[a])

    return sorted(((a, study.grid[a]) for a in study.axes), key=lambda av: not numeric(av[0]))


def _headline(study: Study, stats: list[dict]) -> list[str]:
    """Per combination of the other axes: the largest value of the first numeric axis
    up to which every grid point's success rate is >= the level."""
    axes = [a for a, _ in _series(study)]
    xs = [a for a in axes if a != study.summary["by"]]
    if not xs:
        return []
    x = xs[0]
    others = [a for a in axes if a != x]
    level = study.summary["level"]
    lines = []
    groups: dict = {}
    for r in stats:
        groups.setdefault(tuple(r[a] for a in others), []).append(r)
    for key, rs in groups.items():
        rs = sorted(rs, key=lambda r: study.grid[x].index(r[x]))
        held = None
        for r in rs:
            if r["rate"] >= level:
                held = r[x]
            else:
                break
        label = ", ".join(f"{a} = {v}" for a, v in zip(others, key, strict=True)) or "all"
        extra = []
        for m in study.summary["metrics"]:
            if m == study.success_metric:
                continue
            meds = [r[m][0] for r in rs if r[x] == held] if held is not None else []
            if meds and math.isfinite(meds[0]):
                extra.append(f"median {m} {_fmt(meds[0])} there")
        if held is None:
            what = f"success rate below {level:g} already at {x} = {rs[0][x]}"
        elif held == rs[-1][x]:
            what = f"keeps the path over the whole range, up to {x} = {held}"
        else:
            what = f"keeps the path up to {x} = {held}"
        lines.append(
            f"- **{label}**: {what}"
            + (f" ({'; '.join(extra)})" if extra else "")
            + "; rates: "
            + ", ".join(f"{r[x]}: {r['success']}/{r['n']}" for r in rs)
        )
    return lines


def write_summary(study: Study, out, table) -> Path:
    """``DIR/SUMMARY.md`` and ``DIR/figures/``: success rates, error distributions, worst runs."""
    out = Path(out)
    cols = {n: table[n].to_numpy(zero_copy_only=False) for n in table.column_names}
    stats = point_stats(study, cols)
    figs = []
    try:
        figs = draw_figures(study, stats, out / "figures")
    except ImportError:
        pass  # matplotlib is optional; the tables below say everything
    sm = study.success_metric
    L = [f"# Sweep: {study.name}", ""]
    if study.description:
        L += [study.description, ""]
    L += [
        f"- study `{study.source}`, hash `{study.hash[:16]}`, quadwind {__version__}"
        + (" (**quick** form)" if study.quick else ""),
        f"- base scenario `{study.base}`; fixed: "
        + (", ".join(f"`{k} = {toml_literal(v)}`" for k, v in study.sets.items()) or "none")
        + (f"; quick: `simulation.duration = {study.quick['duration']}`" if study.quick else ""),
        "- grid: " + "; ".join(f"`{a}` in {study.grid[a]}" for a in study.axes),
        "- random per run: "
        + (
            ", ".join(f"`{k}` ~ {v}" for k, v in sorted(study.points[0].config.dispersions.items()))
            or "none (only the turbulence seed varies)"
        ),
        f"- {len(study.points)} grid points x {study.seeds} seeds = {len(cols['run'])} runs; "
        f"run seeds are common to all grid points (base seed {study.seed}); "
        f"total compute {float(np.sum(cols['wall_time'])):.1f} s",
        "",
        "**Success** = the run did not diverge (status `ok`: position error below "
        "`simulation.max_position_error` and body rate below `simulation.max_body_rate` "
        f"throughout) and `{sm} < {study.tolerance:g}` m. Rates carry 95 % Wilson intervals; "
        "medians of the error metrics are over the non-diverged runs, with 95 % "
        "percentile-bootstrap intervals (2000 resamples).",
        "",
        f"## Where each controller keeps the path (success rate >= {study.summary['level']:g})",
        "",
    ]
    L += _headline(study, stats) + [""]
    L += ["## Per grid point", ""]
    hdr = [*study.axes, "runs", "not diverged", "success rate [95% CI]"] + [
        f"median {m} [95% CI]" for m in study.summary["metrics"]
    ]
    L += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for r in stats:
        cells = [str(r[a]) for a in study.axes] + [
            str(r["n"]),
            str(r["n_ok"]),
            f"{_fmt(r['rate'], 2)} [{_fmt(r['rate_ci'][0], 2)}, {_fmt(r['rate_ci'][1], 2)}]",
        ]
        for m in study.summary["metrics"]:
            med, lo, hi = r[m]
            cells.append(f"{_fmt(med)} [{_fmt(lo)}, {_fmt(hi)}]")
        L.append("| " + " | ".join(cells) + " |")
    L.append("")
    if figs:
        L += ["## Figures", ""] + [
            f"![{f.stem}](figures/{f.name})" for f in figs if f.suffix == ".png"
        ]
        L.append("")
    L += _worst_section(study, cols)
    path = out / "SUMMARY.md"
    write_text_atomic(path, "\n".join(L) + "\n")
    return path


def _worst_section(study: Study, cols: dict) -> list[str]:
    k = study.summary["worst"]
    if k == 0:
        return []
    wm = study.summary["worst_metric"]
    by = study.summary["by"]
    groups = sorted(set(cols[by].tolist())) if by else [None]
    L = [
        f"## Worst runs (diverged first, earliest divergence first; then largest `{wm}`)",
        "",
    ]
    status = np.asarray(cols["status"])
    for g in groups:
        sel = np.nonzero(np.asarray(cols[by]) == g)[0] if by else np.arange(len(status))
        div = np.asarray(cols["diverged_at"], float)[sel]
        val = np.asarray(cols[wm], float)[sel]
        bad = status[sel] != "ok"
        # diverged first (earliest first), then descending metric (NaN last)
        order = np.lexsort((-np.nan_to_num(val, nan=-np.inf), np.where(bad, div, np.inf), ~bad))
        if by:
            L += [f"### {by} = {g}", ""]
        for j in sel[order[:k]]:
            row = {n: cols[n][j] for n in cols}
            gv = ", ".join(f"{a}={row[a]}" for a in study.axes)
            st = row["status"] + (
                f" at {row['diverged_at']:.3g} s" if row["status"] != "ok" else ""
            )
            L.append(
                f"- point {row['point']} ({gv}), run {row['run']}: {st}, "
                f"{wm} = {_fmt(float(row[wm]))}"
            )
            L.append(f"  `{replay_command(study, row)}`")
        L.append("")
    return L


def draw_figures(study: Study, stats: list[dict], fig_dir: Path) -> list[Path]:
    """One figure per swept axis (success rate and error medians against it, one line per
    combination of the other axes) and a success heat map when two axes remain besides
    ``by``."""
    from .plotting import _plt

    plt = _plt()
    fig_dir.mkdir(parents=True, exist_ok=True)
    by = study.summary["by"]
    metrics = study.summary["metrics"]
    paths = []
    for x, xvals in _series(study):
        if x == by or len(xvals) < 2:
            continue
        others = [a for a in study.axes if a != x]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in xvals)
        pos = {
            v if numeric else json.dumps(v): (float(v) if numeric else i)
            for i, v in enumerate(xvals)
        }
        groups: dict = {}
        for r in stats:
            groups.setdefault(tuple(r[a] for a in others), []).append(r)
        if len(groups) > 10:  # too many lines: pool the others, keep `by`
            continue
        fig, axs = plt.subplots(1, 1 + len(metrics), figsize=(4.2 * (1 + len(metrics)), 3.6))
        axs = np.atleast_1d(axs)
        for gi, (key, rs) in enumerate(groups.items()):
            rs = sorted(rs, key=lambda r: xvals.index(r[x]))
            xs = [pos[r[x] if numeric else json.dumps(r[x])] for r in rs]
            label = ", ".join(f"{a.split('.')[-1]}={v}" for a, v in zip(others, key, strict=True))
            color = f"C{gi % 10}"
            rate = [r["rate"] for r in rs]
            lo = [r["rate_ci"][0] for r in rs]
            hi = [r["rate_ci"][1] for r in rs]
            axs[0].plot(xs, rate, "o-", color=color, label=label or None)
            axs[0].fill_between(xs, lo, hi, color=color, alpha=0.2)
            for ax, m in zip(axs[1:], metrics, strict=True):
                med = [r[m][0] for r in rs]
                axs_lo = [r[m][1] for r in rs]
                axs_hi = [r[m][2] for r in rs]
                p10 = [r[m + "_p10_p90"][0] for r in rs]
                p90 = [r[m + "_p10_p90"][1] for r in rs]
                ax.plot(xs, med, "o-", color=color)
                ax.fill_between(xs, axs_lo, axs_hi, color=color, alpha=0.3)
                ax.fill_between(xs, p10, p90, color=color, alpha=0.08)
        axs[0].set_ylim(-0.03, 1.03)
        axs[0].set_ylabel(f"success rate ({study.success_metric} < {study.tolerance:g})")
        axs[0].axhline(study.summary["level"], color="k", lw=0.6, ls=":")
        for ax, m in zip(axs[1:], metrics, strict=True):
            ax.set_ylabel(f"median {m} (non-diverged)")
            if m.startswith(("rms_pos", "max_pos", "final_pos")):
                ax.set_yscale("log")
                ax.axhline(study.tolerance, color="k", lw=0.6, ls=":")
        for ax in axs:
            ax.set_xlabel(x)
            if not numeric:
                ax.set_xticks(range(len(xvals)), [str(v) for v in xvals])
        if any(others):
            axs[0].legend(loc="best")
        fig.suptitle(
            f"{study.name}: against {x} ({study.seeds} seeds per point; bands: 95% CI, "
            "light: 10-90th percentile)"
        )
        fig.tight_layout()
        name = "sweep_" + re.sub(r"[^A-Za-z0-9]+", "_", x)
        from .plotting import _save

        paths += _save(fig, fig_dir, name)
    rest = [a for a in study.axes if a != by]
    if len(rest) == 2:
        paths += _heatmap(plt, study, stats, rest, by, fig_dir)
    return paths


def _heatmap(plt, study, stats, axes2, by, fig_dir):
    from .plotting import _save

    ya, xa = sorted(axes2, key=lambda a: len(study.grid[a]))
    groups = study.grid[by] if by else [None]
    fig, axs = plt.subplots(
        1,
        len(groups),
        figsize=(0.55 * len(study.grid[xa]) * len(groups) + 2, 0.5 * len(study.grid[ya]) + 2.2),
        squeeze=False,
    )
    im = None
    for ax, g in zip(axs[0], groups, strict=True):
        M = np.full((len(study.grid[ya]), len(study.grid[xa])), np.nan)
        for r in stats:
            if by is None or r[by] == g:
                M[study.grid[ya].index(r[ya]), study.grid[xa].index(r[xa])] = r["rate"]
        im = ax.imshow(M, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto", origin="lower")
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                ax.text(j, i, _fmt(M[i, j], 2), ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(study.grid[xa])), [str(v) for v in study.grid[xa]])
        ax.set_yticks(range(len(study.grid[ya])), [str(v) for v in study.grid[ya]])
        ax.set_xlabel(xa)
        ax.set_ylabel(ya)
        ax.grid(False)
        ax.set_title(f"{by} = {g}" if by else "")
    fig.colorbar(im, ax=axs[0].tolist(), label="success rate")
    fig.suptitle(
        f"{study.name}: success rate ({study.success_metric} < {study.tolerance:g})", y=1.04
    )
    return _save(fig, fig_dir, "heatmap_success")


# --------------------------------------------------------------------------------------
# CLI


def run_sweep_cli(args) -> int:
    """``quadwind sweep STUDY --out DIR [...]``: exit 0 when complete, 1 if chunks failed."""
    study = load_study(args.study, quick=args.quick)
    res = run_sweep(
        study,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        force=args.force,
        progress=not args.no_progress,
    )
    print(
        f"{res.chunks_computed} chunks ({res.runs_computed} runs) computed, "
        f"{res.chunks_skipped} already done, {res.chunks_failed} failed, "
        f"in {res.wall_time:.1f} s -> {res.out}"
        + (f"; summary {res.summary}" if res.summary else "")
    )
    return 0 if res.complete else 1


__all__ = [
    "Study",
    "load_study",
    "run_sweep",
    "read_results",
    "replay_command",
    "replay_sets",
    "wilson",
    "bootstrap_median",
    "auto_chunk",
    "builtin_study_names",
]
