"""Figures of the reproduction, in the content and layout of the paper's Figures 3-10.

Every function takes time series as mappings ``column -> array`` (a ``pyarrow`` table
converted with :func:`table_to_columns`, or a :class:`~quadwind.sim.Result`), so a figure
can be redrawn from ``timeseries.parquet`` without rerunning.  matplotlib is imported
lazily (it is an optional dependency: ``pip install quadwind[plot]``).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

import numpy as np

COLORS = {"desired": "#d62728", "rsmc": "#1f77b4", "pd": "#2ca02c"}
LABELS = {"desired": "desired", "rsmc": "RSMC", "pd": "PD"}


#: the house style of every figure (the SVG salt makes the files byte-reproducible)
STYLE = {
    "figure.dpi": 110,
    "font.size": 10,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.titlesize": 11,
    "legend.fontsize": 9,
    "svg.hashsalt": "quadwind",
}

_guest = False  # drawing in a user's session (Result.plot): see guest_of_the_user


def _plt():
    import matplotlib

    if not _guest:  # a quadwind command owns its process: files only, no display
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not _guest:
        plt.rcParams.update(STYLE)
    return plt


@contextmanager
def guest_of_the_user():
    """Draw in the user's session (a notebook's ``Result.plot()``) and leave it as it was.

    The commands switch matplotlib to Agg and set the house style for the whole process;
    in a notebook that closed every open figure of the user (``matplotlib.use`` switches
    the backend of a loaded pyplot) and restyled all the figures drawn after.  Here the
    backend stays the user's, and the house style holds only inside the block.
    """
    import matplotlib

    global _guest
    was = _guest
    _guest = True
    try:
        with matplotlib.rc_context(STYLE):
            yield
    finally:
        _guest = was


def table_to_columns(table) -> dict:
    """``pyarrow.Table`` -> ``{name: numpy array}``."""
    return {n: table[n].to_numpy() for n in table.column_names}


def read_columns(path) -> dict:
    import pyarrow.parquet as pq

    return table_to_columns(pq.read_table(path))


def _save(fig, out: Path, name: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    from ..outdir import write_atomic

    for ext in ("png", "svg"):
        p = out / f"{name}.{ext}"
        meta = {"Date": None} if ext == "svg" else None
        # under a temporary name: a full disk leaves no truncated figure under its own
        write_atomic(
            p,
            lambda tmp, ext=ext, meta=meta: fig.savefig(
                tmp, format=ext, bbox_inches="tight", metadata=meta
            ),
        )
        paths.append(p)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return paths


def unwrap_like(desired: np.ndarray, actual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both angles unwrapped, the desired one moved onto the actual one's branch.

    Unwrapping each alone can leave them 2 pi apart (a desired roll near 350 deg beside an
    actual -10 deg): the same angle drawn a turn apart.
    """
    a = np.unwrap(actual)
    d = np.unwrap(desired)
    if len(a) and len(d):
        d = d - 2 * np.pi * np.round((d - a).mean() / (2 * np.pi))
    return d, a


def _status_note(ax, ts, who):
    st = ts.get("_status")
    if st and st != "ok":
        ax.text(
            0.99,
            0.02,
            f"{who}: {st}",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=8,
            color=COLORS.get(who.lower(), "k"),
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
        )


def fig_wind(ts: dict, title: str, out: Path, name: str):
    """Figure 3: wind at the vehicle: mean speed W(z), total speed, direction, turbulence."""
    plt = _plt()
    t = ts["t"]
    fig, axs = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    tot = np.sqrt(ts["wind_bx"] ** 2 + ts["wind_by"] ** 2 + ts["wind_bz"] ** 2)
    axs[0].plot(t, tot, lw=0.6, color="0.55", label="mean + turbulence |W_wind|")
    axs[0].plot(t, ts["wind_speed"], lw=1.5, color="k", label="mean W(z) at the vehicle")
    axs[0].set_ylabel("wind speed (m/s)")
    axs[0].legend(loc="upper right")
    axs[1].plot(t, np.degrees(ts["wind_dir"]), color="k")
    axs[1].set_ylabel("direction gamma (deg)")
    for c, lab in zip(
        ("turb_u", "turb_v", "turb_w"), ("u (body x)", "v (body y)", "w (body z)"), strict=True
    ):
        axs[2].plot(t, ts[c], lw=0.6, label=lab)
    axs[2].set_ylabel("turbulence (m/s)")
    axs[2].set_xlabel("time (s)")
    axs[2].legend(loc="upper right", ncol=3)
    fig.suptitle(title)
    return _save(fig, out, name)


def fig_path(ts: dict, title: str, out: Path, name: str, flown: dict | None = None):
    """Figure 4: the desired path in 3-D (and, optionally, a flown one)."""
    plt = _plt()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(ts["x_d"], ts["y_d"], ts["z_d"], color=COLORS["desired"], lw=2, label="desired")
    for who, f in (flown or {}).items():
        ax.plot(f["x"], f["y"], f["z"], lw=0.9, color=COLORS[who], label=LABELS[who])
    ax.scatter([0], [0], [0], color="k", s=15, label="start r(0) = 0")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left")
    ax.set_title(title)
    return _save(fig, out, name)


def fig_states(runs: dict, title: str, out: Path, name: str):
    """Figures 5 and 8: (a) position x, y, z and (b) roll, pitch, yaw: desired, RSMC, PD."""
    plt = _plt()
    fig, axs = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    ref = runs.get("rsmc") or next(iter(runs.values()))
    for j, (c, lab) in enumerate(zip("xyz", ("x (m)", "y (m)", "z (m)"), strict=True)):
        ax = axs[j, 0]
        ax.plot(ref["t"], ref[f"{c}_d"], color=COLORS["desired"], lw=1.6, label="desired")
        for who, ts in runs.items():
            ax.plot(ts["t"], ts[c], color=COLORS[who], lw=1.0, label=LABELS[who])
            if j == 0:
                _status_note(ax, ts, LABELS[who])
        ax.set_ylabel(lab)
    angs = (("roll", "roll phi (deg)"), ("pitch", "pitch theta (deg)"), ("yaw", "yaw psi (deg)"))
    for j, (c, lab) in enumerate(angs):
        ax = axs[j, 1]
        # unwrapped, so that a turn through +-180 deg reads as the continuous motion it is,
        # and all on the branch of the RSMC's actual angle (350 deg and -10 deg are one angle)
        d, a_ref = unwrap_like(ref[f"{c}_d"], ref[c])
        ax.plot(ref["t"], np.degrees(d), color=COLORS["desired"], lw=1.6, label="desired")
        for who, ts in runs.items():
            a = a_ref if ts is ref else np.unwrap(ts[c])
            if ts is not ref and len(a) and len(a_ref):
                a = a - 2 * np.pi * np.round((a[0] - a_ref[0]) / (2 * np.pi))
            ax.plot(ts["t"], np.degrees(a), color=COLORS[who], lw=1.0, label=LABELS[who])
        ax.set_ylabel(lab + ", unwrapped")
    axs[0, 0].set_title("(a) position")
    axs[0, 1].set_title("(b) attitude (desired: RSMC's q_d)")
    axs[0, 0].legend(loc="upper right")
    for ax in axs[2]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out, name)


def fig_disturbance(ts: dict, delta_p, delta_a, title: str, out: Path, name: str):
    """Figures 6 and 9: disturbance acceleration D (E) and angular acceleration T (B)."""
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    t = ts["t"]
    for c in "xyz":
        axs[0].plot(t, ts[f"D_{c}"], lw=0.8, label=f"D_{c}")
        axs[1].plot(t, ts[f"T_{c}"], lw=0.8, label=f"T_{c}")
    for ax, d, sym in ((axs[0], delta_p, "delta_p"), (axs[1], delta_a, "delta_a")):
        dv = float(np.max(d))
        ax.axhline(dv, color="k", ls="--", lw=1.0, label=f"+-{sym} = {dv:g}")
        ax.axhline(-dv, color="k", ls="--", lw=1.0)
        ax.legend(loc="upper right", ncol=4)
    axs[0].set_ylabel("D = R f_a / m (m/s^2), E-frame")
    axs[1].set_ylabel("T = J^-1 m_a (rad/s^2), body")
    axs[1].set_xlabel("time (s)")
    axs[0].set_title("(a) disturbance force per unit mass")
    axs[1].set_title("(b) disturbance moment per unit inertia")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out, name)


def fig_rotors(runs: dict, title: str, out: Path, name: str):
    """Figures 7 and 10: the four rotor speeds, (a) RSMC and (b) PD."""
    plt = _plt()
    whos = [w for w in ("rsmc", "pd") if w in runs]
    fig, axs = plt.subplots(len(whos), 1, figsize=(9, 3.6 * len(whos)), sharex=True, squeeze=False)
    for k, who in enumerate(whos):
        ax = axs[k, 0]
        ts = runs[who]
        for i in range(1, 5):
            ax.plot(ts["t"], ts[f"rotor_{i}"], lw=0.8, label=f"rotor {i}")
        ax.set_ylabel("rotor speed (rad/s)")
        ax.set_title(f"({'ab'[k]}) {LABELS[who]}")
        ax.legend(loc="upper right", ncol=4)
        _status_note(ax, ts, LABELS[who])
        peak = float(np.nanmax(ts["rotor_1"])) if len(ts["t"]) else math.nan
        for i in range(2, 5):
            peak = max(peak, float(np.nanmax(ts[f"rotor_{i}"])))
        if peak > 2000:
            ax.set_yscale("log")
    axs[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out, name)


def fig_summary(rows: list[dict], out: Path, name: str = "summary_aero_scale"):
    """Tracking error and peak rotor speed against the aerodynamic scale, per controller."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.6))
    markers = {"paper-s1": "o", "paper-s2": "s"}
    for sc in ("paper-s1", "paper-s2"):
        for who in ("rsmc", "pd"):
            pts = sorted(
                (r["aero_scale"], r) for r in rows if r["scenario"] == sc and r["controller"] == who
            )
            if not pts:
                continue
            xs = np.array([p[0] for p in pts])
            ok = np.array([p[1]["status"] == "ok" for p in pts])
            err = np.array([p[1]["rms_pos_after20"] for p in pts], dtype=float)
            rot = np.array([p[1]["peak_rotor_after20"] for p in pts], dtype=float)
            lab = f"{LABELS[who]} {sc}"
            ls = "-" if sc == "paper-s1" else "--"
            if ok.any():
                axs[0].plot(xs[ok], err[ok], ls, marker=markers[sc], color=COLORS[who], label=lab)
                axs[1].plot(xs[ok], rot[ok], ls, marker=markers[sc], color=COLORS[who], label=lab)
            if (~ok).any():
                axs[0].plot(
                    xs[~ok],
                    np.full((~ok).sum(), 1e3),
                    "x",
                    color=COLORS[who],
                    ms=9,
                    label=f"{lab}: diverged (drawn at 1000 m)",
                )
    axs[0].set_xscale("log")
    axs[0].set_yscale("log")
    axs[0].set_xlabel("aerodynamic scale (1 = the paper's Eqs. 14-15)")
    axs[0].set_ylabel("RMS position error after 20 s (m)")
    axs[0].axhline(1.0, color="k", lw=0.8, ls=":")
    axs[1].set_xscale("log")
    axs[1].set_xlabel("aerodynamic scale")
    axs[1].set_ylabel("peak rotor speed after 20 s (rad/s)")
    axs[1].axhline(300, color="k", lw=0.8, ls=":", label="paper: 300 rad/s")
    axs[0].legend(fontsize=8)
    axs[1].legend(fontsize=8)
    fig.suptitle("How the outcome depends on the size of the aerodynamic disturbance")
    fig.tight_layout()
    return _save(fig, out, name)
