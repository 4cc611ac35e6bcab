"""Writing a run to disk: ``timeseries.parquet`` (or CSV), ``config.toml``, ``meta.json``.

A run directory is written into a temporary sibling and renamed into place at the end,
so a failure never leaves a half-written directory behind.

The functions take a :class:`quadwind.sim.Result` (its data: ``config``, ``columns``,
``data``, ``status``) without importing ``quadwind.sim``: this module sits below it, and
``Result.save`` calls it.
"""

from __future__ import annotations

import errno
import json
import math
import os
import platform
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import outdir
from .config import ConfigError, config_hash, dumps_toml


def version() -> str:
    from .version import __version__

    return __version__


ROW_GROUP = 16384  # rows per Parquet row group: bounds the memory of a write


def _schema(names, extra_meta, units, docs):
    """Float64 fields with ``unit``/``description`` metadata."""
    import pyarrow as pa

    fields = [
        pa.field(
            n, pa.float64(), metadata={"unit": units.get(n, ""), "description": docs.get(n, "")}
        )
        for n in names
    ]
    meta = {
        "quadwind": json.dumps(
            {"units": {n: units.get(n, "") for n in names}, **extra_meta}, default=str
        )
    }
    return pa.schema(fields, metadata=meta)


#: The per-run columns of a batch that are not metrics: ``name -> (unit, description)``.
RUN_COLUMNS = {
    "run": ("1", "index of the run in the batch"),
    "seed": ("1", "the run's seed, simulation.seed (its config with --seed S flies it alone)"),
    "reason": ("", "why the run diverged, stopped by an error or is invalid; empty when ok"),
    "wall_time": ("s", "wall-clock time of the run"),
}


def metrics_table(columns: dict, extra_meta: dict | None = None):
    """A ``pyarrow.Table`` of per-run metrics with each field's unit and definition.

    ``columns`` maps a name to its values (any column: metrics get their unit and
    definition from :data:`quadwind.metrics.METRICS`, others none).
    """
    import pyarrow as pa

    from .metrics import METRIC_DOCS, METRIC_UNITS

    # wall_time had unit "": a table that gives units gives them for every column it can
    unit_of = {**{k: u for k, (u, _) in RUN_COLUMNS.items()}, **METRIC_UNITS}
    doc_of = {**{k: d for k, (_, d) in RUN_COLUMNS.items()}, **METRIC_DOCS}
    arrays, fields = [], []
    for name, values in columns.items():
        arr = pa.array(values)
        meta = {"unit": unit_of.get(name, ""), "description": doc_of.get(name, "")}
        fields.append(pa.field(name, arr.type, metadata=meta))
        arrays.append(arr)
    units = {n: unit_of.get(n, "") for n in columns}
    meta = {"quadwind": json.dumps({"units": units, **(extra_meta or {})}, default=str)}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def _batch(schema, data):
    import pyarrow as pa

    # from_buffers, not pa.array: pa.array imports pandas when it is installed (+50 MB)
    n = data.shape[0]
    cols = [
        pa.Array.from_buffers(
            pa.float64(), n, [None, pa.py_buffer(np.ascontiguousarray(data[:, j]))]
        )
        for j in range(data.shape[1])
    ]
    return pa.RecordBatch.from_arrays(cols, schema=schema)


#: the formats :func:`write_timeseries` writes a run's table in
RUN_FORMATS = ("parquet", "csv")


def write_timeseries(path: Path, result, fmt: str = "parquet") -> Path:
    """Write the logged columns; units go into the Parquet schema (or a CSV sidecar).

    Parquet is written in row groups of :data:`ROW_GROUP` rows, so a long run needs no
    second full copy of its data in memory.
    """
    names = list(result.columns)
    units = result.units
    if fmt == "csv":
        path = path.with_suffix(".csv")
        header = ",".join(names)
        np.savetxt(path, result.data, delimiter=",", header=header, comments="", fmt="%.17g")
        path.with_name("columns.json").write_text(json.dumps(units, indent=1) + "\n")
        return path
    docs = {c[0]: c[2] for c in result.schema}
    # the status too, so that quadwind.read of the table alone says how the flight ended
    extra = {"seed": result.config.simulation.seed, "status": str(result.status)}
    write_parquet(path, names, result.data, extra, units, docs)
    return path


def write_parquet(path: Path, names, data, extra_meta, units, docs) -> None:
    """Write the columns of a row-major float array as Parquet, in row groups."""
    import pyarrow.parquet as pq

    schema = _schema(names, extra_meta, units, docs)
    # dictionary encoding is useless for float data and costs ~1 MB of buffer per column
    with pq.ParquetWriter(path, schema, compression="zstd", use_dictionary=False) as w:
        for i in range(0, max(len(data), 1), ROW_GROUP):
            w.write_batch(_batch(schema, data[i : i + ROW_GROUP]), row_group_size=ROW_GROUP)


MODEL_FAMILIES = ("controller", "trajectory", "wind", "turbulence", "vehicle")


def metrics_json(result) -> str:
    """``metrics.json`` of a run: its metrics with their units (docs/metrics.md)."""
    from .metrics import METRIC_UNITS

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None  # JSON has no NaN; null reads as "not defined for this run"
        return v

    m = {k: clean(v) for k, v in result.metrics().items()}
    doc = {
        "status": str(result.status),
        "simulated_s": result.simulated_time,
        "metrics": m,
        "units": {k: METRIC_UNITS.get(k, "") for k in m},
    }
    return json.dumps(doc, indent=1) + "\n"


def run_meta(result, extra: dict | None = None, command: str = "") -> dict:
    import numba

    cfg = result.config
    meta = {
        "quadwind_version": version(),
        "scenario": cfg.scenario.name,
        "seed": cfg.simulation.seed,
        "config_hash": config_hash(cfg),
        "status": result.status.state,
        "diverged_at": None if result.status.ok else result.status.time,
        "reason": result.status.reason,
        "rows": len(result),
        "dt": cfg.simulation.dt,
        "duration": cfg.simulation.duration,
        "wall_time_s": round(result.wall_time, 6),
        # the compile apart: a first flight of a combination is mostly its compile
        "compile_s": round(result.timing.get("compile_s", 0.0), 6),
        "flight_s": round(result.timing.get("flight_s", result.wall_time), 6),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "command": command,
        "models": {f: cfg.selected(f).name for f in MODEL_FAMILIES},
        "plugins": {
            f: result.config.selected(f).source.get("sha256")
            for f in MODEL_FAMILIES
            if not result.config.selected(f).source.get("builtin")
        },
    }
    if extra:
        meta.update(extra)
    return meta


# in outdir (below report and output, which both write atomically); kept here by name
named = outdir.named
write_atomic = outdir.write_atomic
write_text_atomic = outdir.write_text_atomic


def check_out(out: Path, force: bool = False, what: str = "--out", kind: str = "run") -> Path:
    """Refuse an ``--out`` that quadwind must not or cannot write (see :mod:`.outdir`).

    A file, a dangerous or unwritable target, a non-empty directory without ``force``, and a
    non-empty directory quadwind did not write (even with ``force``), and quadwind's output of
    another ``kind`` than this (a reproduction, a sweep) are refused.  What the
    check saw is remembered: the final rename of :func:`atomic_dir` refuses a directory that
    appeared meanwhile.  ``what`` names the target in a refusal (``Result.save(out)`` in
    Python, where there is no ``--out``).
    """
    out = outdir.check_target(out, what)
    outdir.check_owned(out, force, what, kind)
    outdir.remember(out)
    return out


@contextmanager
def atomic_dir(out: Path, force: bool = False, kind: str = "run", what: str = "--out"):
    """Yield a temporary directory that replaces ``out`` only if the block succeeds.

    The temporary sibling is removed on every failure path; it carries our marker (so
    :func:`quadwind.outdir.clean_stale` may remove it after a kill) and the umask's mode.
    An error of the file system names the file under its final name.
    """
    out = check_out(out, force, what, kind)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        outdir.clean_stale(out.parent)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-{os.getpid()}-", dir=out.parent))
        try:
            os.chmod(tmp, outdir.dir_mode())  # mkdtemp makes 0700, a plain mkdir does not
            outdir.write_marker(tmp, kind)
            try:
                yield tmp
                outdir.write_marker(tmp, kind)
            except OSError as exc:
                raise named(exc, _final_name(exc.filename, tmp, out)) from exc
            _swap_in(tmp, out, what)
            outdir.record_dir(out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    finally:
        outdir.forget(out)


def _final_name(name, tmp: Path, out: Path) -> Path:
    """The path ``name`` (in ``tmp``) will have in ``out``; ``out`` if it names none."""
    if not name:
        return out
    try:
        return out / Path(os.fspath(name)).relative_to(tmp)
    except ValueError:
        return Path(os.fspath(name))


def _written_first(out: Path, what: str = "--out") -> ConfigError:
    return ConfigError(
        f"{what} {out}: another command wrote it first (another quadwind into the same folder?); "
        "this result was not written"
    )


def _swap_in(tmp: Path, out: Path, what: str = "--out") -> None:
    """Rename ``tmp`` to ``out``: claim ``out`` if it is new, else replace what was checked."""
    if not outdir.unchanged(out):
        raise ConfigError(
            f"{what} {out}: was created or replaced by someone else while this command ran "
            "(another quadwind into the same folder?); this result was not written"
        )
    if not out.exists():
        outdir.claim_empty(out, what)  # atomic: of two racing writers, one gets the directory
    if not any(out.iterdir()):
        try:
            os.replace(tmp, out)  # onto the empty directory we (or the user) made
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            raise _written_first(out, what) from None
        return
    # only a directory that was there at the check (--force) is replaced: one that another
    # writer filled since (it was absent or empty when checked) is theirs
    if not outdir.unchanged(out):
        raise _written_first(out, what)
    # a file the user added since the start check is not deleted with the old folder
    outdir.check_wholly_ours(out, "--force" if what.startswith("--") else "force=True", what)
    # a fresh empty folder of ours to rename onto: a name planted beside out is never taken
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-", dir=out.parent))
    os.replace(out, old)
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def write_run_files(
    d: Path, result, fmt: str = "parquet", extra_meta=None, command: str = ""
) -> None:
    """Write the files of a run into an existing directory ``d``; an error names the file."""
    with naming(d / "timeseries.parquet"):
        write_timeseries(d / "timeseries.parquet", result, fmt)
    with naming(d / "config.toml"):
        (d / "config.toml").write_text(dumps_toml(result.config.to_dict()))
    meta = run_meta(result, extra_meta, command)
    with naming(d / "meta.json"):
        (d / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    with naming(d / "metrics.json"):
        (d / "metrics.json").write_text(metrics_json(result))


@contextmanager
def naming(path: Path):
    """Make an ``OSError`` of the block name ``path`` if it names no file."""
    try:
        yield
    except OSError as exc:
        if exc.filename:
            raise
        raise named(exc, path) from exc


def write_run(
    out: Path,
    result,
    fmt: str = "parquet",
    force: bool = False,
    command: str = "",
    what: str = "--out",
) -> Path:
    """Write a run directory atomically; ``what`` names ``out`` in a refusal."""
    with atomic_dir(out, force, what=what) as tmp:
        write_run_files(tmp, result, fmt, command=command)
    return Path(out)
