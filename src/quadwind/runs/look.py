"""Look at runs already flown: ``quadwind plot | compare | animate`` on run folders.

A run folder is what ``quadwind run --out DIR`` writes: ``timeseries.parquet`` (or
``timeseries.csv`` with ``columns.json``), ``config.toml``, ``meta.json`` and
``metrics.json``.  Nothing here flies: every figure is drawn from the stored data.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import outdir
from ..metrics import HEADLINE, METRIC_UNITS
from ..optional import require
from ..schema import ConfigError

COMPARE_METRICS = ("status", *HEADLINE)
# what every figure reads: a table without them is not a run's log
CORE_COLUMNS = ("t", "x", "y", "z", "x_d", "y_d", "z_d")


def is_run_dir(d: Path) -> bool:
    d = Path(d)
    return (d / "timeseries.parquet").is_file() or (d / "timeseries.csv").is_file()


def read_run(d) -> tuple[dict, dict]:
    """A run folder's columns (``{name: array}``, plus ``_status``) and its ``meta.json``."""
    d = Path(d)
    if not d.is_dir():
        raise ConfigError(f"{d}: no such run folder")
    if not is_run_dir(d):
        raise ConfigError(
            f"{d}: not a run folder (no timeseries.parquet or timeseries.csv); "
            "write one with: quadwind run SCENARIO --out DIR"
        )
    if (d / "timeseries.parquet").is_file():
        from ..report.figures import read_columns

        f = d / "timeseries.parquet"
        try:
            cols = read_columns(f)
        except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
            raise _damaged(f, exc) from None
    else:
        f = d / "timeseries.csv"
        try:
            raw = np.genfromtxt(f, delimiter=",", names=True)
            cols = {n: np.asarray(raw[n], float) for n in raw.dtype.names or ()}
        except (OSError, ValueError) as exc:
            raise _damaged(f, exc) from None
    missing = [c for c in CORE_COLUMNS if c not in cols]
    if missing:
        raise _damaged(f, f"no column {', '.join(missing[:3])}")
    meta = {}
    if (d / "meta.json").is_file():
        try:
            meta = json.loads((d / "meta.json").read_text())
        except (OSError, ValueError) as exc:
            raise _damaged(d / "meta.json", exc) from None
        if not isinstance(meta, dict):
            raise _damaged(d / "meta.json", "not a JSON object")
    cols["_status"] = status_text(meta.get("status", "ok"), meta.get("diverged_at", math.nan))
    return cols, meta


def status_text(state: str, at) -> str:
    """A run's status in a few words: ``ok``, ``diverged at 1.23 s`` or ``stopped by an error
    after 1.23 s`` (a plug-in raised in flight).

    ``at`` is ``diverged_at`` (for an ``error``, the time of the last row logged before it).
    """
    if state == "ok":
        return state
    at = math.nan if at is None else at  # metrics.json writes an undefined time as null
    if state == "error":
        return f"stopped by an error after {at:.2f} s"
    return f"{state} at {at:.2f} s"


def _damaged(f: Path, why) -> ConfigError:
    msg = " ".join(str(why).split())[:160]
    return ConfigError(
        f"{f}: cannot be read ({msg}); the run folder is damaged: fly the run again "
        "(its config.toml repeats it)"
    )


def run_metrics(d: Path) -> dict:
    """``metrics.json`` of a run folder, or metrics computed from its stored series."""
    d = Path(d)
    f = d / "metrics.json"
    if f.is_file():
        m = json.loads(f.read_text())["metrics"]
        return {k: math.nan if v is None else v for k, v in m.items()}  # null: not defined
    from ..config import load as load_config
    from ..sim import Result, Status

    cols, meta = read_run(d)
    cfg = load_config(str(d / "config.toml"))
    names = [n for n in cols if not n.startswith("_")]
    data = np.column_stack([cols[n] for n in names])
    st = Status(meta.get("status", "ok"), meta.get("diverged_at", math.nan))
    return Result(data=data, config=cfg, status=st).metrics()


def _title(d: Path, meta: dict) -> str:
    ctrl = meta.get("models", {}).get("controller", "")
    return f"{d.name}: {meta.get('scenario', '')} {ctrl}".strip()


def _labels(dirs) -> list[str]:
    names = [Path(d).name or str(d) for d in dirs]
    if len(set(names)) == len(names):
        return names
    return [str(d) for d in dirs]


def plot_run(d, out=None) -> list[Path]:
    """The standard figures of one run into ``out`` (default ``DIR/figures``)."""
    require("matplotlib", "plot")
    from ..report import runs as run_figures

    d = Path(d)
    cols, meta = read_run(d)
    out = d / "figures" if out is None else out  # "" is refused, not the default
    with outdir.claim(out, "figures", run_figures.is_figure_file) as (out, _):
        return run_figures.standard_figures({d.name: cols}, _title(d, meta), out)


def compare_table(dirs, labels=None) -> str:
    """A Markdown table of the headline metrics of several runs, with units."""
    labels = labels or _labels(dirs)
    head = ["run", *(f"{m} ({METRIC_UNITS[m]})" if METRIC_UNITS[m] else m for m in COMPARE_METRICS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, d in zip(labels, dirs, strict=True):
        m = run_metrics(d)
        cells = [label]
        for k in COMPARE_METRICS:
            v = m.get(k)
            if k == "status":  # an error (a plug-in raised) said "diverged" here
                v = status_text(v, m.get("diverged_at"))
            cells.append(
                v if isinstance(v, str) else ("n/a" if not math.isfinite(v) else f"{v:.4g}")
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def compare_runs(dirs, out) -> tuple[list[Path], str]:
    """Overlay several runs (path, errors, rotors) and tabulate their metrics in ``out``."""
    if len(dirs) < 2:
        raise ConfigError(f"compare: give at least two run folders (got {len(dirs)})")
    require("matplotlib", "plot")
    from ..output import write_text_atomic
    from ..report import runs as run_figures
    from ..report.figures import _save

    labels = _labels(dirs)
    runs = {lab: read_run(d)[0] for lab, d in zip(labels, dirs, strict=True)}
    table = compare_table(dirs, labels)  # every folder is read before anything is written
    # a folder of the user's is never written into (nor its compare.md overwritten)
    with outdir.claim(out, "compare", _is_compare_file) as (out, _):
        made = []
        title = "compare: " + ", ".join(labels)
        for name, draw in (
            ("compare_path", run_figures.draw_path),
            ("compare_errors", run_figures.draw_errors),
            ("compare_rotors", run_figures.draw_rotors),
        ):
            made += _save(draw(runs, title), out, name)
        write_text_atomic(out / "compare.md", f"# {title}\n\n{table}")
        made.append(out / "compare.md")
    return made, table


def _is_compare_file(rel: str) -> bool:
    return rel == "compare.md" or (rel.startswith("compare_") and rel.endswith((".png", ".svg")))


def check_animation_target(path, force: bool = False) -> Path:
    """Refuse an animation file name quadwind cannot or must not write, before any work.

    The animation and the still beside it (``NAME-frame.png``) replace files of the same
    names only with ``force``, and only files an animation wrote (they carry its
    signature): a user's ``my.gif`` or ``z-frame.png`` is never overwritten.
    """
    from ..report.animate import FORMATS, frame_path, signed

    if str(path) == "":
        raise ConfigError(f"--out '': an empty path; give a file ending in {', '.join(FORMATS)}")
    p = Path(path)
    if p.suffix.lower() not in FORMATS:  # a.GIF is a GIF
        raise ConfigError(f"--out {p}: allowed: a file ending in {', '.join(FORMATS)}")
    if p.exists() and p.is_dir():
        raise ConfigError(
            f"--out {p}: is a folder; give a file name ending in {', '.join(FORMATS)}"
        )
    for f in (p, frame_path(p)):
        if f.is_symlink():  # replaced, the link would go; written through, its target
            raise ConfigError(f"--out {p}: {f} is a symlink; give another file name")
        if f.is_dir():
            raise ConfigError(f"--out {p}: {f} is a folder; give another file name")
        if f.exists() and not signed(f):
            raise ConfigError(
                f"--out {p}: {f} exists and was not written by quadwind animate; --force "
                "replaces only an animation's own files: give another name, or move it"
            )
        if f.exists() and not force:
            raise ConfigError(f"--out {p}: {f} exists; use --force to replace it")
    outdir.probe_write(outdir.nearest_dir(p), p)  # before the run is read and drawn
    if p.suffix.lower() == ".mp4":
        require("matplotlib", "plot")
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise ConfigError(
                f"--out {p}: an MP4 needs ffmpeg, which is not installed (apt-get install "
                "ffmpeg); or write .gif or .html"
            )
    return p


def check_frames(frames) -> int:
    """Refuse a frame count outside 2-1000 (a GIF holds every frame in memory while it is
    written, ~0.55 MB each: 1,000 frames are about half a gigabyte)."""
    from ..report.animate import MAX_FRAMES_ALLOWED

    if isinstance(frames, bool) or not isinstance(frames, int):
        raise ConfigError(
            f"--frames {frames!r}: must be a whole number from 2 to {MAX_FRAMES_ALLOWED}"
        )
    if not 2 <= frames <= MAX_FRAMES_ALLOWED:
        raise ConfigError(f"--frames {frames}: allowed: 2 to {MAX_FRAMES_ALLOWED}")
    return frames


def read_animation_source(d) -> tuple[dict, dict]:
    """:func:`read_run`, refusing a run that logged no row (nothing to animate)."""
    cols, meta = read_run(d)
    if not len(cols["t"]):  # a plug-in raised before the first row: a NumPy error mid-figure
        raise ConfigError(f"{d}: the run logged no row ({cols['_status']}); nothing to animate")
    return cols, meta


def animate_run(
    d,
    path,
    allow_plugins: bool = False,
    source=None,
    frames: int | None = None,
    force: bool = False,
) -> Path:
    """Render one run folder as an animation (``.gif``, ``.html`` or ``.mp4``).

    The rotor positions come from the folder's ``config.toml``; ``allow_plugins`` loads the
    plug-in files it names (a plug-in run's), which run code.  ``source``: what
    :func:`read_animation_source` gave for ``d`` already (the folder is not read again).
    ``frames``: at most that many frames (2-1000), evenly spaced in time; None is the
    animation's own count (:data:`~quadwind.report.animate.MAX_FRAMES`).  ``force``
    replaces an animation written before under that name (:func:`check_animation_target`).
    Written into a folder of quadwind's (a run's), the two files join its marker's list.
    """
    require("matplotlib", "plot")
    from ..report.animate import MAX_FRAMES, animate

    frames = check_frames(MAX_FRAMES if frames is None else frames)
    path = check_animation_target(path, force)
    from ..config import load as load_config
    from ..sim import geometry

    d = Path(d)
    cols, meta = source if source is not None else read_animation_source(d)
    positions, _ = geometry(load_config(str(d / "config.toml"), allow_plugins=allow_plugins))
    title = _title(d, meta)
    # into a folder of ours (a run's), the two files join its marker: its --force (and its
    # "files quadwind did not write") then knows them
    with outdir.amend(path.parent):
        written = animate(cols, np.asarray(positions), path, title, frames=frames)
    return written
