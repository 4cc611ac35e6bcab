"""``quadwind.read``: any table quadwind writes, as a DataFrame with its units.

A run's ``timeseries.parquet``, a batch's ``runs.parquet``, a reproduction's
``metrics.parquet``, a wind file's ``wind.parquet`` (or their CSV forms), a sweep's
``results/`` (its chunks as one table, by point and run) become a pandas
(or polars) DataFrame; the units come from the Parquet field metadata (or a CSV's
``columns.json`` sidecar, or the metric definitions for ``metrics.csv``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from .metrics import METRIC_UNITS
from .optional import require
from .schema import ConfigError

#: what a folder is read as, first match wins
FOLDER_TABLES = ("timeseries.parquet", "runs.parquet", "metrics.parquet", "wind.parquet")
FOLDER_TABLES += ("timeseries.csv", "metrics.csv")
#: the name of a sweep's chunk file in its results/ (quadwind.runs.sweep writes them)
SWEEP_CHUNK_FILE = re.compile(r"^p\d{5}-r\d{6}-\d{6}-[0-9a-f]{16}\.parquet$")


def _chunks(d: Path) -> list[Path]:
    return sorted(f for f in d.glob("p*.parquet") if SWEEP_CHUNK_FILE.match(f.name))


def find_table(path) -> Path:
    """The table file ``path`` names: itself, or the first of :data:`FOLDER_TABLES` in it."""
    p = Path(path)
    if p.is_dir():
        for name in FOLDER_TABLES:
            if (p / name).is_file():
                return p / name
        # a sweep's folder, or its results/ (only chunk files: a user's pressure.parquet
        # beside them is not one)
        results = p if p.name == "results" else p / "results"
        if results.is_dir() and _chunks(results):
            return results
        raise ConfigError(
            f"read: {p}: no table here (looked for {', '.join(FOLDER_TABLES)}, and a sweep's "
            "results/)"
        )
    if not p.is_file():
        raise ConfigError(f"read: {p}: no such file or folder")
    if p.suffix not in (".parquet", ".csv"):
        raise ConfigError(f"read: {p}: allowed: a .parquet or .csv file, or a run folder")
    return p


def _parquet_units(schema) -> tuple[dict, dict]:
    units = {}
    for f in schema:
        meta = f.metadata or {}
        if b"unit" in meta:
            units[f.name] = meta[b"unit"].decode()
    extra = {}
    raw = (schema.metadata or {}).get(b"quadwind")
    if raw:
        try:
            extra = json.loads(raw)
        except ValueError:
            extra = {}
    for name, unit in (extra.pop("units", None) or {}).items():
        units.setdefault(name, unit)
    return units, extra


def _metric_units(names) -> dict:
    # a sweep's chunks and metrics.csv carry no units of their own: their columns are metrics
    return {n: METRIC_UNITS[n] for n in names if n in METRIC_UNITS}


def _csv_units(p: Path, names) -> dict:
    side = p.with_name("columns.json")
    if side.is_file():
        return json.loads(side.read_text())
    if p.name.startswith("metrics"):
        return _metric_units(names)
    return {}


def _sweep_table(d: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.concat_tables([pq.read_table(f) for f in _chunks(d)])
    return table.sort_by([("point", "ascending"), ("run", "ascending")])


def _load(p: Path, backend: str):
    lib = require(backend)
    if p.is_dir():
        table = _sweep_table(p)
        units, extra = _parquet_units(table.schema)
        units = {**_metric_units(table.column_names), **units}
        return (table.to_pandas() if backend == "pandas" else lib.from_arrow(table)), units, extra
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(p)
        units, extra = _parquet_units(table.schema)
        return (table.to_pandas() if backend == "pandas" else lib.from_arrow(table)), units, extra
    df = lib.read_csv(p)
    return df, _csv_units(p, list(df.columns)), {}


def units(path) -> dict:
    """``{column: unit}`` of a table quadwind wrote (the polars companion of :func:`read`)."""
    p = find_table(path)
    if p.is_dir():  # a sweep's chunks: one schema
        import pyarrow.parquet as pq

        schema = pq.read_schema(_chunks(p)[0])
        return {**_metric_units(schema.names), **_parquet_units(schema)[0]}
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq

        return _parquet_units(pq.read_schema(p))[0]
    with open(p) as f:
        names = f.readline().strip().split(",")
    return _csv_units(p, names)


def read(path, backend: str = "pandas"):
    """Read a table quadwind wrote, as a DataFrame that knows its units.

    Parameters
    ----------
    path : str or Path
        A ``.parquet`` or ``.csv`` file, or a folder (a run's, a batch's, a reproduction's,
        a sweep's or its ``results/``).
    backend : {"pandas", "polars"}
        pandas: ``df.attrs["units"]`` maps column -> unit, and ``df.attrs`` holds the file's
        other metadata (source; a run's seed and status, as ``Result.to_pandas`` gives them,
        from its Parquet table).  polars frames carry no attributes: take the units
        from :func:`quadwind.units`.

    Returns
    -------
    pandas.DataFrame or polars.DataFrame
    """
    if backend not in ("pandas", "polars"):
        raise ConfigError(f"read: backend {backend!r}: allowed: pandas, polars")
    p = find_table(path)
    df, found, extra = _load(p, backend)
    if backend == "pandas":
        df.attrs.update(extra)
        df.attrs["units"] = found
        df.attrs["source"] = str(p)
    return df
