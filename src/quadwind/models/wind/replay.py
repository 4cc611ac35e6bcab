"""Measured-wind replay: the mean wind of a file, linearly interpolated in time.

``wind.replay = "FILE"`` (CSV or Parquet) with columns ``t, u, v, w`` (E frame, m/s) or
``t, speed, direction_deg`` (horizontal wind from the direction it blows towards, degrees
about E z, like ``wind.direction_deg``), any length.  A CSV may carry a units row after the
header (``s, m/s, m/s, m/s`` or ``s, m/s, deg``); a Parquet field its ``unit`` metadata;
either, if present, must say those units.  Times must increase strictly, start at or before
0 and hold no NaN.  Past the file's end ``wind.replay_after_end`` says what happens:
``error`` (refused before the flight if the run is longer than the file), ``hold`` (the last
sample) or ``wrap`` (the record repeats).  The replayed wind is the wind at every height,
unless ``wind.replay_height`` is set: then the power law of Eq. (41) with ``wind.alpha``
scales it from that height.  Turbulence (``[turbulence]``) adds on top, or is switched off.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from ...kernels.wind import shear_speed
from ...schema import ConfigError
from .. import MeanWind, register

AFTER_END = {"error": 0, "hold": 1, "wrap": 2}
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


def _rows_csv(path: Path):
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        _fail(path, "not a UTF-8 text file")
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if not rows:
        _fail(path, "empty file")
    header = [c.strip() for c in rows[0]]
    body = rows[1:]
    if body and all(c.strip() in UNITS.values() or not c.strip() for c in body[0]):
        units = [c.strip() for c in body[0]]
        for name, unit in zip(header, units, strict=False):
            if name in UNITS and unit and unit != UNITS[name]:
                _fail(path, f"row 2: column {name!r} is in {unit!r}; it must be in {UNITS[name]}")
        body, first = body[1:], 3
    else:
        first = 2
    cols = {}
    for j, name in enumerate(header):
        vals = []
        for i, r in enumerate(body):
            try:
                vals.append(float(r[j]))
            except (IndexError, ValueError):
                _fail(path, f"row {first + i}: column {name!r} is not a number ({r!r})")
        cols[name] = np.array(vals)
    return cols, first


def _rows_parquet(path: Path):
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several kinds: say which file and why
        _fail(path, f"not a readable Parquet file ({type(exc).__name__})")
    cols = {}
    for field in table.schema:
        unit = (field.metadata or {}).get(b"unit", b"").decode()
        if field.name in UNITS and unit and unit != UNITS[field.name]:
            _fail(path, f"column {field.name!r} is in {unit!r}; it must be in {UNITS[field.name]}")
        # a copy: Arrow's zero-copy view is read-only, and numba types a read-only array
        # apart, so a Parquet replay compiled a kernel of its own beside a CSV one
        cols[field.name] = np.array(table[field.name].to_numpy(zero_copy_only=False), float)
    return cols, 1


def read_replay(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, v, w)`` of a wind file, validated; every error names the file and the row."""
    path = Path(path)
    if not path.is_file():
        _fail(path, "no such file")
    cols, first = _rows_parquet(path) if path.suffix == ".parquet" else _rows_csv(path)
    if "t" not in cols:
        _fail(path, f"no column 't'; the columns are {', '.join(cols)}")
    if {"u", "v", "w"} <= set(cols):
        u, v, w = cols["u"], cols["v"], cols["w"]
    elif {"speed", "direction_deg"} <= set(cols):
        d = np.radians(cols["direction_deg"])
        u, v, w = cols["speed"] * np.cos(d), cols["speed"] * np.sin(d), np.zeros_like(d)
    else:
        _fail(path, f"needs columns t, u, v, w or t, speed, direction_deg; has {', '.join(cols)}")
    t = cols["t"]
    if len(t) < 1:
        _fail(path, "no samples")
    for name, a in (("t", t), ("u", u), ("v", v), ("w", w)):
        bad = np.nonzero(~np.isfinite(a))[0]
        if bad.size:
            _fail(path, f"row {first + int(bad[0])}: {name} is not finite")
    steps = np.diff(t)
    if steps.size and steps.min() <= 0:
        i = int(np.argmin(steps > 0)) + 1
        _fail(path, f"row {first + i}: t = {t[i]:g} s does not increase (previous {t[i - 1]:g} s)")
    if t[0] > 0:
        _fail(path, f"row {first}: the first time t = {t[0]:g} s is after the start (t = 0)")
    return (np.ascontiguousarray(a, dtype=float) for a in (t, u, v, w))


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
