"""``quadwind wind``: sample a scenario's wind at a fixed point, write it and plot it.

The point is a vehicle that is not there: position ``[0, 0, z]``, velocity 0, body axes
aligned with E (``q = 1``).  The mean wind (Eqs. 39-41) and the Dryden turbulence
(Eqs. 42-50) are computed by the same kernel functions, in the same order and from the
same noise (:func:`quadwind.sim.turbulence_noise`) as in a flight, so a seed gives the
turbulence a vehicle would meet if it stayed at that point.  With the vehicle at rest the
frozen-turbulence airspeed ``mean-relative`` is the local mean wind speed ``W(z)``
(floored at ``turbulence.airspeed_floor``).

Output directory: ``wind.parquet`` (columns :data:`WIND_COLUMNS`, units in the field
metadata), ``meta.json``, and unless ``--no-figure`` ``wind.png`` / ``wind.svg`` in the
style of the paper's Figure 3.
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from .config import Config, ConfigError, SimulationConfig
from .kernels.loop import NWCOL, sample_wind

#: Columns of ``wind.parquet``: (name, unit, description), in order.
WIND_COLUMNS = (
    ("t", "s", "time"),
    ("mean_speed", "m/s", "mean wind speed W(z) at the point (Eq. 41)"),
    ("direction", "rad", "mean wind direction gamma about E z (Eqs. 39-40)"),
    ("u", "m/s", "total wind E x: mean + turbulence (Eq. 38 with q = 1)"),
    ("v", "m/s", "total wind E y: mean + turbulence"),
    ("w", "m/s", "total wind E z: mean (0) + turbulence"),
    ("turb_u", "m/s", "Dryden turbulence u (body x = E x)"),
    ("turb_v", "m/s", "Dryden turbulence v (body y = E y)"),
    ("turb_w", "m/s", "Dryden turbulence w (body z = E z)"),
    ("sigma_u", "m/s", "turbulence intensity sigma_u (Eq. 45, times turbulence.scale)"),
    ("sigma_v", "m/s", "turbulence intensity sigma_v (Eq. 46, times turbulence.scale)"),
    ("sigma_w", "m/s", "turbulence intensity sigma_w (Eq. 47, times turbulence.scale)"),
)
WIND_NAMES = tuple(c[0] for c in WIND_COLUMNS)
WIND_UNITS = {c[0]: c[1] for c in WIND_COLUMNS}
assert len(WIND_COLUMNS) == NWCOL  # the kernel's row layout


def wind_record(cfg: Config, height: float) -> np.ndarray:
    """The wind of ``cfg`` at height ``height`` over ``cfg.simulation``'s time grid.

    Parameters
    ----------
    cfg : Config
        Scenario; its ``simulation.dt``, ``duration`` and ``seed`` set the grid and noise.
    height : float
        Height z of the point, m (clamped to ``wind.min_height`` by the model).

    Returns
    -------
    numpy.ndarray
        ``(n_steps + 1, len(WIND_COLUMNS))`` array, columns :data:`WIND_NAMES`.
    """
    from .sim import build_wind, turbulence_noise

    s = cfg.simulation
    out = np.empty((s.n_steps + 1, NWCOL))
    sample_wind(build_wind(cfg), float(height), s.dt, s.n_steps, turbulence_noise(cfg), out)
    return out


def _check_args(args, cfg: Config) -> tuple[float, float, float]:
    """Validate ``--height``, ``--duration`` and ``--dt``; return them as floats."""
    z = float(args.height)
    if not (math.isfinite(z) and z >= 0):
        raise ConfigError(
            f"--height {args.height:g}: must be finite and >= 0 m "
            f"(heights below wind.min_height = {cfg.wind.min_height:g} m are clamped)"
        )
    dur = cfg.simulation.duration if args.duration is None else float(args.duration)
    if not (math.isfinite(dur) and dur > 0):
        raise ConfigError(f"--duration {dur:g}: must be finite and > 0 s")
    dt = cfg.simulation.dt if args.dt is None else float(args.dt)
    if not (math.isfinite(dt) and 0 < dt <= SimulationConfig.MAX_DT):
        raise ConfigError(
            f"--dt {dt:g}: must be > 0 and <= {SimulationConfig.MAX_DT:g} s "
            "(the flight model's largest step)"
        )
    if dt > dur:
        raise ConfigError(f"--dt {dt:g}: larger than --duration {dur:g}; must be <= it")
    n = dur / dt
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ConfigError(f"--duration {dur:g}: must be a whole number of steps of --dt {dt:g}")
    if round(n) > 50_000_000:
        raise ConfigError(
            f"--duration {dur:g} / --dt {dt:g} = {round(n)} samples: at most 50,000,000"
        )
    return z, dur, dt


def plot_wind(data: np.ndarray, title: str, png: Path, svg: Path | None = None) -> None:
    """Figure in the style of the paper's Figure 3: speed, direction, turbulence vs time.

    Panels: (a) mean speed ``W(z)`` and the magnitude of mean + turbulence, (b) mean
    direction in degrees, (c)-(e) the turbulence components u, v, w, each on its own axis
    so that the fast, small w does not hide the slow, large u.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = data[:, 0]
    total = np.sqrt(data[:, 3] ** 2 + data[:, 4] ** 2 + data[:, 5] ** 2)
    fig, axs = plt.subplots(
        5,
        1,
        figsize=(8.0, 10.0),
        sharex=True,
        constrained_layout=True,
        gridspec_kw={"height_ratios": [1.4, 1.0, 1.0, 1.0, 1.0]},
    )
    ax = axs[0]
    ax.plot(t, total, lw=0.6, color="tab:blue", label="|mean + turbulence|")
    ax.plot(t, data[:, 1], lw=1.6, color="k", label="mean W(z)")
    ax.set_ylabel("wind speed (m/s)")
    ax.margins(y=0.2)  # headroom for the legend
    ax.legend(loc="upper right", fontsize=9, ncol=2)
    ax.set_title(title, fontsize=11)
    ax = axs[1]
    ax.plot(t, np.degrees(data[:, 2]), lw=1.6, color="k")
    ax.set_ylabel("direction γ (deg)")
    comps = (("u", "tab:blue", 6, 9), ("v", "tab:orange", 7, 10), ("w", "tab:green", 8, 11))
    for ax, (name, color, j, js) in zip(axs[2:], comps, strict=True):
        ax.plot(t, data[:, j], lw=0.5, color=color, label=f"turbulence {name}")
        ax.plot(t, data[:, js], lw=0.9, color="0.3", ls="--", label=f"±σ_{name}")
        ax.plot(t, -data[:, js], lw=0.9, color="0.3", ls="--")
        ax.set_ylabel(f"{name} (m/s)")
        ax.margins(y=0.25)
        ax.legend(loc="upper right", fontsize=8, ncol=2)
    axs[-1].set_xlabel("time t (s)")
    for a in axs:
        a.grid(True, lw=0.4, alpha=0.5)
        a.tick_params(labelsize=9)
    axs[-1].set_xlim(t[0], t[-1])
    fig.savefig(png, dpi=150)
    if svg is not None:
        fig.savefig(svg)
    plt.close(fig)


def run_wind_cli(args) -> int:
    """``quadwind wind SCENARIO --height Z --duration T [--dt DT] --out DIR ...``.

    Returns 0; input errors raise :class:`quadwind.config.ConfigError` (exit 2), before
    anything is written.
    """
    from .cli import _load
    from .output import COMMAND, atomic_dir, version, write_parquet
    from .sim import config_hash

    cfg = _load(args)
    z, dur, dt = _check_args(args, cfg)
    if not cfg.wind.enabled:
        raise ConfigError(
            f"{args.config}: wind.enabled = false, there is no wind to sample "
            "(use --set wind.enabled=true)"
        )
    # the schedules must cover the sampled duration: Config validates that
    try:
        cfg = cfg.replace(**{"simulation.dt": dt, "simulation.duration": dur})
    except ConfigError as exc:
        raise ConfigError(f"--duration {dur:g}: {exc}") from None
    out = Path(args.out)
    t0 = time.perf_counter()
    data = wind_record(cfg, z)
    wall = time.perf_counter() - t0
    turb = data[:, 6:9]
    sig = data[:, 9:12]
    meta = {
        "quadwind_version": version(),
        "scenario": cfg.scenario.name,
        "seed": cfg.simulation.seed,
        "config_hash": config_hash(cfg),
        "height": z,
        "duration": dur,
        "dt": dt,
        "rows": int(data.shape[0]),
        "airspeed": cfg.turbulence.airspeed,
        "intensity_law": cfg.turbulence.intensity_law,
        "turbulence": bool(cfg.turbulence.enabled),
        # the record's sample standard deviations next to the model's rms intensity
        "sample_sigma": dict(zip(("u", "v", "w"), map(float, turb.std(axis=0)), strict=True)),
        "model_sigma_rms": dict(
            zip(("u", "v", "w"), map(float, np.sqrt((sig**2).mean(axis=0))), strict=True)
        ),
        "wall_time_s": round(wall, 6),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "command": COMMAND[0],
    }
    with atomic_dir(out, args.force) as tmp:
        tmeta = {k: meta[k] for k in ("scenario", "seed", "height", "dt", "config_hash")}
        docs = {c[0]: c[2] for c in WIND_COLUMNS}
        write_parquet(tmp / "wind.parquet", WIND_NAMES, data, tmeta, WIND_UNITS, docs)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        if not args.no_figure:
            title = f"{cfg.scenario.name}: wind at z = {z:g} m (seed {cfg.simulation.seed})"
            plot_wind(data, title, tmp / "wind.png", tmp / "wind.svg")
    ss, ms = meta["sample_sigma"], meta["model_sigma_rms"]
    print(
        f"{cfg.scenario.name}: wind at z = {z:g} m, {data.shape[0]} samples -> {out}; "
        "sample sigma u/v/w = "
        + "/".join(f"{ss[c]:.3f}" for c in "uvw")
        + " m/s (model "
        + "/".join(f"{ms[c]:.3f}" for c in "uvw")
        + ")"
    )
    return 0
