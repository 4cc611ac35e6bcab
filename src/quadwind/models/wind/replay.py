"""Measured-wind replay: the mean wind of a file, linearly interpolated in time.

``wind.replay = "FILE"`` (CSV or Parquet) with columns ``t, u, v, w`` (E frame, m/s) or
``t, speed, direction_deg`` (horizontal wind from the direction it blows towards, degrees
about E z, like ``wind.direction_deg``), any length.  A CSV may carry a units row after the
header (``s, m/s, m/s, m/s`` or ``s, m/s, deg``); a Parquet field its ``unit`` metadata;
either, if present, must say those units.  Times must increase strictly, start at or before
0 and hold no NaN; speeds are >= 0; names are distinct, and a file holds one of the two forms
(docs/wind.md says what else a CSV may and may not hold).  Past the file's end
``wind.replay_after_end`` says what happens: ``error`` (refused before the flight if the run
is longer than the file), ``hold`` (the last sample) or ``wrap`` (the record repeats).  The
replayed wind is the wind at every height, unless ``wind.replay_height`` is set: then the
power law of Eq. (41) with ``wind.alpha`` scales it from that height.  Turbulence
(``[turbulence]``) adds on top, or is switched off.
"""

from __future__ import annotations

import csv
import functools
import math
import os
import stat
from array import array
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from ...kernels.wind import shear_speed
from ...schema import ConfigError
from .. import MeanWind, register

AFTER_END = {"error": 0, "hold": 1, "wrap": 2}
#: The longest line a CSV may have, in characters: a row is a few numbers, and a line is held
#: whole while it is read (a 2-GB file of one line took 4.4 GB before it was refused).
MAX_LINE = 1 << 20
UNITS = {"t": "s", "u": "m/s", "v": "m/s", "w": "m/s", "speed": "m/s", "direction_deg": "deg"}


class Replay(NamedTuple):
    enabled: bool
    t: object  # float64 array (k,): sample times, s, increasing
    u: object  # float64 arrays (k,): the wind in E, m/s
    v: object
    w: object
    after_end: int  # AFTER_END
    shear: bool  # scale by the power law from h_ref
    h_ref: float  # height of the measurement, m
    alpha: float  # shear exponent
    min_height: float


def _fail(path, what):
    raise ConfigError(f"wind.replay = {str(path)!r}: {what}")


def regular_file(path) -> os.stat_result:
    """The ``stat`` of ``path`` if it is a regular file (or a link to one); else one line.

    A device, a FIFO or a socket has no size to estimate the memory from, and reading one
    may never end (``/dev/zero`` grew to 18 GB in 40 s; a FIFO blocked the open forever).
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        _fail(path, "no such file")
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte, which no path may hold
        _fail(path, f"cannot read ({getattr(exc, 'strerror', None) or exc})")
    if stat.S_ISDIR(st.st_mode):
        _fail(path, "is a directory, not a file; give a CSV or Parquet file")
    if not stat.S_ISREG(st.st_mode):
        _fail(
            path,
            "is not a regular file (a device, a FIFO or a socket); give a CSV or Parquet file",
        )
    return st


def _lines(f, path):
    """The lines of text file ``f``, each at most :data:`MAX_LINE` characters, or one line."""
    n = 0
    while line := f.readline(MAX_LINE + 1):
        n += 1
        if len(line) > MAX_LINE and not line.endswith(("\n", "\r")):
            _fail(
                path,
                f"row {n}: longer than {MAX_LINE:,} characters; a row holds a few numbers "
                "(is it a CSV file?)",
            )
        yield line


def _number(cell: str) -> float:
    # float() also reads "1_000" as 1000: a digit separator no CSV writer puts in a number
    if "_" in cell:
        raise ValueError(cell)
    return float(cell)


def _is_number(cell: str) -> bool:
    try:
        _number(cell)
    except ValueError:
        return False
    return True


def _header(path, names, where):
    """The column names, each named once; the names of the columns the wind is read from."""
    seen = {}
    for j, name in enumerate(names):
        if not name:
            _fail(path, f"{where}: column {j + 1} has no name; the columns are {', '.join(names)}")
        if name in seen:
            _fail(
                path,
                f"{where}: column {name!r} appears twice (columns {seen[name] + 1} and {j + 1}); "
                "each column must be named once",
            )
        seen[name] = j
    if "t" not in seen:
        _fail(path, f"no column 't'; the columns are {', '.join(names)}")
    cart, polar = {"u", "v", "w"} <= set(seen), {"speed", "direction_deg"} <= set(seen)
    if cart and polar:
        _fail(
            path,
            "has both columns u, v, w and speed, direction_deg; keep one of the two forms "
            "(which one is the wind is not for the simulator to guess)",
        )
    if not (cart or polar):
        _fail(path, f"needs columns t, u, v, w or t, speed, direction_deg; has {', '.join(names)}")
    return ("t", "u", "v", "w") if cart else ("t", "speed", "direction_deg")


def _bad_utf8(path: Path) -> str:
    """Where a file stops being UTF-8: the byte, its offset and its line."""
    import codecs

    dec = codecs.getincrementaldecoder("utf-8")()
    offset, line = 0, 1
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            try:
                dec.decode(chunk)
            except UnicodeDecodeError as exc:
                # the decoder may hold back up to 3 bytes of a character split across chunks
                at = max(exc.start - len(exc.object) + len(chunk), 0)
                bad = chunk[at : at + 1] or chunk[:1]
                line += chunk[:at].count(b"\n")
                return f"byte 0x{bad[0]:02x} at offset {offset + at}, line {line}"
            offset += len(chunk)
            line += chunk.count(b"\n")
    return "at its end"


def _rows_csv(path: Path):
    """``(columns, line of each sample)``: read a line at a time, the numbers kept as float64.

    Row numbers are the file's lines (the header is line 1), blank lines included.  A line
    whose first field starts with ``#`` is a comment (a logger's preamble); the columns the
    wind is not read from are not read at all (a logger's time stamps, a station name).
    """
    try:
        # utf-8-sig: a byte-order mark (Excel's "CSV UTF-8") is not part of the first name
        f = open(path, encoding="utf-8-sig", newline="")  # noqa: SIM115 (closed below)
    except OSError as exc:
        _fail(path, f"cannot read ({exc.strerror or exc})")
    header = None
    commented = False
    units_seen = False
    cols: dict = {}
    lines = array("q")
    reader = csv.reader(_lines(f, path))
    with f:
        try:
            for r in reader:
                line = reader.line_num
                if not any(c.strip() for c in r):
                    continue
                if r[0].lstrip().startswith("#"):
                    commented = True
                    continue
                if header is None:
                    header = [c.strip() for c in r]
                    if commented and all(_is_number(c) for c in header):
                        # numpy.savetxt(header=...) writes "# t,u,v,w": the names were
                        # skipped as a comment, and the first sample became the header
                        _fail(
                            path,
                            f"row {line}: numbers where the header should be; is the header "
                            "commented out ('# t,u,v,w', as numpy.savetxt writes it)? remove "
                            "its '#'",
                        )
                    used = _header(
                        path, header, "row 1" if line == 1 else f"row {line} (the header)"
                    )
                    cols = {header.index(name): array("d") for name in used}
                    continue
                if len(r) != len(header):
                    _fail(
                        path,
                        f"row {line}: {len(r)} fields, but the header has {len(header)} "
                        f"({', '.join(header)})",
                    )
                if not units_seen and not lines and not any(_is_number(r[j]) for j in cols):
                    units_seen = True  # the units row: right after the header, no number in it
                    for j in cols:
                        name, unit = header[j], r[j].strip()
                        if unit and unit != UNITS[name]:
                            _fail(
                                path,
                                f"row {line}: column {name!r} is in {unit!r}; "
                                f"it must be in {UNITS[name]}",
                            )
                    continue
                for j, col in cols.items():
                    try:
                        col.append(_number(r[j]))
                    except ValueError:
                        _fail(path, f"row {line}: column {header[j]!r} is not a number ({r!r})")
                lines.append(line)
        except UnicodeDecodeError:
            _fail(path, f"not UTF-8 text ({_bad_utf8(path)}); save the file as UTF-8")
        except csv.Error as exc:
            _fail(path, f"row {reader.line_num + 1}: not CSV ({exc})")
        except OSError as exc:  # /proc/self/mem opens, and its first read is EIO
            _fail(path, f"cannot read ({exc.strerror or exc})")
    if header is None:
        _fail(path, "empty file")
    return {header[j]: np.frombuffer(c, dtype=float) for j, c in cols.items()}, lines


def _rows_parquet(path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    def unreadable(exc):  # pyarrow raises several kinds: say which file and why
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        _fail(path, f"not a readable Parquet file ({why})")

    try:
        schema = pq.read_schema(path)
    except Exception as exc:  # noqa: BLE001
        unreadable(exc)
    used = _header(path, schema.names, "the schema")
    try:
        table = pq.read_table(path, columns=list(used))  # the others are not read
    except Exception as exc:  # noqa: BLE001
        unreadable(exc)
    cols = {}
    for field in table.schema:
        unit = (field.metadata or {}).get(b"unit", b"").decode()
        if unit and unit != UNITS[field.name]:
            _fail(path, f"column {field.name!r} is in {unit!r}; it must be in {UNITS[field.name]}")
        # numbers only: a timestamp or duration became its count of ms or ns, a bool 0 or 1,
        # a string a number or a traceback
        if not (pa.types.is_integer(field.type) or pa.types.is_floating(field.type)):
            _fail(
                path,
                f"column {field.name!r} is of type {field.type}; it must hold numbers "
                "(integer or floating point)",
            )
        # a copy: Arrow's zero-copy view is read-only, and numba types a read-only array
        # apart, so a Parquet replay compiled a kernel of its own beside a CSV one
        cols[field.name] = np.array(table[field.name].to_numpy(zero_copy_only=False), float)
    return cols, range(1, table.num_rows + 1)


def _is_parquet(path: Path) -> bool:
    if path.suffix.lower() == ".parquet":
        return True
    try:
        with open(path, "rb") as f:
            return f.read(4) == b"PAR1"  # Parquet's magic number, whatever the file's name
    except OSError:
        return False


def memory_needed(path) -> tuple[int, int, int]:
    """``(bytes, samples, columns)`` reading the file will take, at most; estimated, not read.

    A CSV's samples from its size: a row holds at least one character in each column the
    wind is read from and a separator after every field, so a file of ``S`` bytes holds at
    most ``S // (columns + used)`` of them; each takes 8 bytes in every column read, its line
    number and the working copies.  A Parquet file's from its metadata, the Arrow table and
    its float64 copy.  A path that is not a regular file is refused here, before any read.
    """
    path = Path(path)
    size = regular_file(path).st_size
    try:
        if _is_parquet(path):
            import pyarrow.parquet as pq

            meta = pq.ParquetFile(path).metadata
            rows, cols = meta.num_rows, meta.num_columns
            return rows * cols * 8 * 2 + rows * 8 * 4, rows, cols
        with open(path, "rb") as f:
            head = f.readline(MAX_LINE + 1)
            while head.lstrip().startswith(b"#"):  # comments before the header
                head = f.readline(MAX_LINE + 1)
    except Exception:  # noqa: BLE001 (an unreadable file is read_replay's to name)
        return 0, 0, 0
    names = {c.strip() for c in head.decode("utf-8", "replace").lstrip("\ufeff").split(",")}
    cols = len(names)
    # the speed form's u, v, w are three more columns; a header of neither form reads 4
    used = len(names & set(UNITS)) or 4
    rows = max(size - len(head), 0) // (cols + used)
    return rows * (used + 8) * 8, rows, cols


def read_replay(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, v, w)`` of a wind file, validated; every error names the file and the row.

    The arrays of the last files read are kept (read-only), by the file's name, identity,
    size and times, and each call gets copies: a batch with dispersions, or a sweep's
    worker, builds every run's wind, and re-read a 500,000-row file (1.8 s) for each.
    """
    path = Path(path)
    st = regular_file(path)
    key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    return tuple(a.copy() for a in _read(str(path), *key))


@functools.lru_cache(maxsize=2)
def _read(path, *identity):
    """The validated arrays of file ``path`` (as named, for the messages), read-only."""
    path = Path(path)
    cols, rows = _rows_parquet(path) if _is_parquet(path) else _rows_csv(path)
    if {"u", "v", "w"} <= set(cols):  # the one form _header let through
        u, v, w = cols["u"], cols["v"], cols["w"]
    else:
        sp = cols["speed"]
        neg = np.nonzero(sp < 0)[0]
        if neg.size:
            i = int(neg[0])
            _fail(path, f"row {rows[i]}: speed = {sp[i]:g} m/s; a wind speed must be >= 0")
        d = np.radians(cols["direction_deg"])
        u, v, w = sp * np.cos(d), sp * np.sin(d), np.zeros_like(d)
    t = cols["t"]
    if len(t) < 1:
        _fail(path, "no samples")
    for name, a in (("t", t), ("u", u), ("v", v), ("w", w)):
        bad = np.nonzero(~np.isfinite(a))[0]
        if bad.size:
            _fail(path, f"row {rows[int(bad[0])]}: {name} is not finite")
    steps = np.diff(t)
    if steps.size and steps.min() <= 0:
        i = int(np.argmin(steps > 0)) + 1
        _fail(path, f"row {rows[i]}: t = {t[i]:g} s does not increase (previous {t[i - 1]:g} s)")
    if t[0] > 0:
        _fail(path, f"row {rows[0]}: the first time t = {t[0]:g} s is after the start (t = 0)")
    out = tuple(np.array(a, dtype=float) for a in (t, u, v, w))  # copies of the columns
    for a in out:
        a.flags.writeable = False  # the cache's own: read_replay hands out copies
    return out


def build(ctx, section) -> Replay:
    cfg = ctx.config
    wc = cfg.wind
    if not wc.replay:
        raise ConfigError("wind.model = 'replay': name the file with wind.replay = FILE")
    t, u, v, w = read_replay(wc.replay)
    mode = AFTER_END[wc.replay_after_end]
    if mode == 0 and t[-1] < cfg.simulation.duration:
        _fail(
            wc.replay,
            f"ends at t = {t[-1]:g} s but simulation.duration = {cfg.simulation.duration:g} s; "
            "set wind.replay_after_end = 'hold' or 'wrap', or shorten the run",
        )
    if mode == 2 and len(t) < 2:
        _fail(wc.replay, "wind.replay_after_end = 'wrap' needs at least two samples")
    h = wc.replay_height
    return Replay(
        bool(wc.enabled), t, u, v, w, mode, h is not None, float(h or 1.0), wc.alpha, wc.min_height
    )


@njit(cache=True)
def at_time(p, t):
    """The file's wind at time ``t``: linear between samples."""
    if not p.enabled:
        return 0.0, 0.0, 0.0
    ts = p.t
    n = ts.shape[0]
    if t >= ts[n - 1]:
        if p.after_end == 2 and n > 1 and t > ts[n - 1]:
            period = ts[n - 1] - ts[0]
            t = ts[0] + (t - ts[0]) % period
        else:
            return p.u[n - 1], p.v[n - 1], p.w[n - 1]
    # the last sample at or before t (bisection: any spacing)
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ts[mid] <= t:
            lo = mid
        else:
            hi = mid
    if n == 1:
        return p.u[0], p.v[0], p.w[0]
    f = (t - ts[lo]) / (ts[hi] - ts[lo])
    return (
        p.u[lo] + (p.u[hi] - p.u[lo]) * f,
        p.v[lo] + (p.v[hi] - p.v[lo]) * f,
        p.w[lo] + (p.w[hi] - p.w[lo]) * f,
    )


@njit(cache=True)
def at_height(p, tw, z):
    """The same wind at every height, or scaled by the power law from the measurement's."""
    if not p.shear:
        return tw[0], tw[1], tw[2]
    k = shear_speed(1.0, z, p.h_ref, p.alpha, p.min_height)  # Eq. (41)
    return tw[0] * k, tw[1] * k, tw[2] * k


@njit(cache=True)
def diagnostics(p, t, vw):
    """``(speed, direction)`` of the horizontal wind at the vehicle."""
    if not p.enabled:
        return 0.0, 0.0
    return math.sqrt(vw[0] * vw[0] + vw[1] * vw[1]), math.atan2(vw[1], vw[0])


MODEL = register(
    MeanWind(
        name="replay",
        at_time=at_time,
        at_height=at_height,
        diagnostics=diagnostics,
        build=build,
        columns=(
            ("wind_speed", "m/s", "horizontal mean wind speed at the vehicle (replayed)"),
            ("wind_dir", "rad", "direction the mean wind blows towards, about E z"),
        ),
        doc="measured wind from a file, linearly interpolated (wind.replay)",
    )
)
