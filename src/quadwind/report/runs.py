"""The standard figures of one run, or of several runs overlaid (``quadwind plot RUN_DIR``,
``quadwind compare DIR ...``, ``Result.plot()``).

Each ``draw_*`` takes ``runs``, a mapping ``label -> columns`` (``{name: numpy array}``, as
:func:`quadwind.report.figures.read_columns` gives for a ``timeseries.parquet``) and returns
a matplotlib figure; :func:`standard_figures` writes them all as PNG and SVG.  Columns a
run does not have (a model's diagnostics, the wind of a calm run) are left out of the
figure rather than drawn as zeros.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _plt, _save, unwrap_like


def _rotors(ts: dict) -> list[str]:
    return sorted(
        (c for c in ts if c.startswith("rotor_") and c[6:].isdigit()), key=lambda c: int(c[6:])
    )


def draw_path(runs: dict, title: str):
    """The desired and flown paths: 3-D view and top view."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    ref = next(iter(runs.values()))
    ax3.plot(ref["x_d"], ref["y_d"], ref["z_d"], color="k", lw=1.6, ls="--", label="desired")
    ax2.plot(ref["x_d"], ref["y_d"], color="k", lw=1.6, ls="--", label="desired")
    for label, ts in runs.items():
        (line,) = ax3.plot(ts["x"], ts["y"], ts["z"], lw=1.0, label=label)
        ax2.plot(ts["x"], ts["y"], lw=1.0, color=line.get_color(), label=label)
        ax2.plot(ts["x"][:1], ts["y"][:1], "o", color=line.get_color(), ms=4)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("y (m)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_title("top view (dots: start)")
    ax2.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def draw_states(runs: dict, title: str):
    """Position and attitude against the desired ones (each run's own ``q_d``)."""
    plt = _plt()
    fig, axs = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    ref = next(iter(runs.values()))
    for j, c in enumerate("xyz"):
        ax = axs[j, 0]
        ax.plot(ref["t"], ref[f"{c}_d"], color="k", ls="--", lw=1.4, label="desired")
        for label, ts in runs.items():
            ax.plot(ts["t"], ts[c], lw=1.0, label=label)
        ax.set_ylabel(f"{c} (m)")
    for j, c in enumerate(("roll", "pitch", "yaw")):
        ax = axs[j, 1]
        for label, ts in runs.items():
            d, a = unwrap_like(ts[f"{c}_d"], ts[c])
            (line,) = ax.plot(ts["t"], np.degrees(a), lw=1.0, label=label)
            ax.plot(ts["t"], np.degrees(d), lw=1.0, ls="--", color=line.get_color())
        ax.set_ylabel(f"{c} (deg)")
    axs[0, 0].set_title("position (dashed: desired)")
    axs[0, 1].set_title("attitude (dashed: each controller's q_d)")
    axs[0, 0].legend(loc="upper right", fontsize=8)
    for ax in axs[2]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def draw_errors(runs: dict, title: str):
    """Position error ``|r - r_d|`` (log scale) and attitude error ``2 acos|p0|``."""
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for label, ts in runs.items():
        axs[0].semilogy(ts["t"], np.maximum(ts["pos_err"], 1e-12), lw=1.0, label=label)
        axs[1].plot(ts["t"], np.degrees(ts["att_err"]), lw=1.0, label=label)
    axs[0].axhline(1.0, color="k", lw=0.8, ls=":")
    axs[0].set_ylabel("position error (m)")
    axs[1].set_ylabel("attitude error (deg)")
    axs[1].set_xlabel("time (s)")
    axs[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def draw_rotors(runs: dict, title: str):
    """Rotor speeds: every rotor of one run, or each run's fastest rotor when comparing."""
    plt = _plt()
    fig, ax = plt.subplots(1, 1, figsize=(10, 4.5))
    if len(runs) == 1:
        ts = next(iter(runs.values()))
        for c in _rotors(ts):
            ax.plot(ts["t"], ts[c], lw=0.8, label=c.replace("_", " "))
    else:
        for label, ts in runs.items():
            rot = np.vstack([ts[c] for c in _rotors(ts)])
            ax.plot(ts["t"], rot.max(axis=0), lw=0.9, label=f"{label} (fastest rotor)")
    ax.set_ylabel("rotor speed (rad/s)")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", ncol=3, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def draw_wind(runs: dict, title: str):
    """The wind the vehicle meets: mean speed, total, turbulence; nothing for a calm run."""
    ts = next(iter(runs.values()))
    tot = np.sqrt(ts["wind_bx"] ** 2 + ts["wind_by"] ** 2 + ts["wind_bz"] ** 2)
    if not np.any(tot):
        return None
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    axs[0].plot(ts["t"], tot, lw=0.6, color="0.5", label="|mean + turbulence| at the vehicle")
    if "wind_speed" in ts:
        axs[0].plot(ts["t"], ts["wind_speed"], lw=1.4, color="k", label="mean wind speed")
    axs[0].set_ylabel("wind speed (m/s)")
    axs[0].legend(loc="upper right", fontsize=8)
    for c in ("turb_u", "turb_v", "turb_w"):
        axs[1].plot(ts["t"], ts[c], lw=0.6, label=c)
    axs[1].set_ylabel("turbulence, body axes (m/s)")
    axs[1].set_xlabel("time (s)")
    axs[1].legend(loc="upper right", ncol=3, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def draw_disturbance(runs: dict, title: str):
    """The disturbances: ``D`` (E, m/s^2, Eq. 27) and ``T`` (body, rad/s^2, Eq. 37)."""
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for label, ts in runs.items():
        D = np.sqrt(ts["D_x"] ** 2 + ts["D_y"] ** 2 + ts["D_z"] ** 2)
        T = np.sqrt(ts["T_x"] ** 2 + ts["T_y"] ** 2 + ts["T_z"] ** 2)
        axs[0].plot(ts["t"], D, lw=0.8, label=label)
        axs[1].plot(ts["t"], T, lw=0.8, label=label)
    axs[0].set_ylabel("|D| (m/s^2)")
    axs[1].set_ylabel("|T| (rad/s^2)")
    axs[1].set_xlabel("time (s)")
    axs[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


STANDARD = (
    ("path", draw_path),
    ("states", draw_states),
    ("errors", draw_errors),
    ("rotors", draw_rotors),
    ("wind", draw_wind),
    ("disturbance", draw_disturbance),
)


def is_figure_file(rel: str) -> bool:
    """Whether ``rel`` (a path in a figures folder) is a file :func:`standard_figures` writes."""
    return rel in {f"{name}.{ext}" for name, _ in STANDARD for ext in ("png", "svg")}


def figures(runs: dict, title: str) -> dict:
    """The standard figures of ``runs``: ``{name: matplotlib Figure}`` (a calm run has no wind)."""
    made = {}
    for name, draw in STANDARD:
        fig = draw(runs, title)
        if fig is not None:
            made[name] = fig
    return made


def standard_figures(runs: dict, title: str, out: Path) -> list[Path]:
    """All the standard figures of ``runs`` into ``out`` as PNG and SVG; the files written."""
    made = []
    for name, fig in figures(runs, title).items():
        made += _save(fig, Path(out), name)
    return made
