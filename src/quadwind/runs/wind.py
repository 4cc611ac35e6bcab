"""``quadwind wind``: sample a scenario's wind at a fixed point, write it and plot it.

The point is a vehicle that is not there: position ``[0, 0, z]``, velocity 0, body axes
aligned with E (``q = 1``).  The mean wind (Eqs. 39-41) and the Dryden turbulence
(Eqs. 42-50) are computed by the same kernel functions, in the same order and from the
same normals (:func:`quadwind.sim.turbulence_rng`) as in a flight, so a seed gives the
turbulence a vehicle would meet if it stayed at that point.  With the vehicle at rest the
frozen-turbulence airspeed ``mean-relative`` is the local mean wind speed ``W(z)``
(floored at ``turbulence.airspeed_floor``).

The sampler is generic over the mean-wind and turbulence models (a plug-in's too): its
columns are ``t``, the mean-wind model's diagnostics (``wind_speed``, ``wind_dir`` for the
paper's power law), the total wind ``u, v, w`` (E), the turbulence ``turb_u, turb_v,
turb_w`` and the turbulence model's diagnostics (``sigma_u ...`` for Dryden).

Output directory: ``wind.parquet`` (units in the field metadata), ``meta.json``, and unless
``--no-figure`` ``wind.png`` / ``wind.svg`` in the style of the paper's Figure 3.
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from .. import memory, plugins
from ..config import Config, ConfigError, SimulationConfig
from ..dispatch import compile_guard, wind_sampler

_TOTAL = (
    ("u", "m/s", "total wind E x: mean + turbulence (Eq. 38 with q = 1)"),
    ("v", "m/s", "total wind E y: mean + turbulence"),
    ("w", "m/s", "total wind E z: mean + turbulence"),
    ("turb_u", "m/s", "turbulence u (body x = E x)"),
    ("turb_v", "m/s", "turbulence v (body y = E y)"),
    ("turb_w", "m/s", "turbulence w (body z = E z)"),
)


def wind_columns(cfg: Config) -> tuple:
    """Columns of a wind record of ``cfg``: ``(name, unit, description)``, in order."""
    gusts = cfg.gusts
    return (
        (("t", "s", "time"),)
        + tuple(cfg.selected("wind").columns)
        + _TOTAL
        + tuple(cfg.selected("turbulence").columns)
        + (
            tuple((f"gust_{a}", "m/s", f"discrete gusts' wind, E {a}") for a in "xyz")
            if gusts
            else ()
        )
    )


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
        ``(n_steps + 1, len(wind_columns(cfg)))`` array, columns :func:`wind_columns`.
    """
    from ..sim import build_gusts, build_model, turbulence_rng

    s = cfg.simulation
    out = np.empty((s.n_steps + 1, len(wind_columns(cfg))))
    wp = build_model(cfg, "wind")
    qp = build_model(cfg, "turbulence")
    gusts = build_gusts(cfg)
    rng, nbuf = turbulence_rng(cfg)
    fn = wind_sampler(cfg)
    specs = [cfg.selected("wind"), cfg.selected("turbulence")]
    # like a flight's kernel: one process compiles, the others load
    call = (wp, qp, gusts, float(height), s.dt, s.n_steps, rng, nbuf, out)
    with compile_guard(fn, call), plugins.compiling(specs):
        fn(*call)
    return out


def check_grid(
    cfg: Config, height, duration, dt, max_memory: int | None = None
) -> tuple[float, float, float]:
    """Validate the height, duration and step of a wind record; return them as floats.

    ``duration`` and ``dt`` of None are the scenario's; the record must fit in ``max_memory``
    bytes (default: the memory available).
    """
    z = float(height)
    if not (math.isfinite(z) and z >= 0):
        raise ConfigError(
            f"--height {height:g}: must be finite and >= 0 m "
            f"(heights below wind.min_height = {cfg.wind.min_height:g} m are clamped)"
        )
    dur = cfg.simulation.duration if duration is None else float(duration)
    if not (math.isfinite(dur) and dur > 0):
        raise ConfigError(f"--duration {dur:g}: must be finite and > 0 s")
    dt = cfg.simulation.dt if dt is None else float(dt)
    if not (math.isfinite(dt) and 0 < dt <= SimulationConfig.MAX_DT):
        raise ConfigError(
            f"--dt {dt:g}: must be > 0 and <= {SimulationConfig.MAX_DT:g} s "
            "(the flight model's largest step)"
        )
    if dt > dur:
        raise ConfigError(f"--dt {dt:g}: larger than --duration {dur:g}; must be <= it")
    n = dur / dt
    if not math.isfinite(n) or n > 50_000_000:  # first: round() of inf overflows
        raise ConfigError(f"--duration {dur:g} / --dt {dt:g} = {n:.3g} samples: at most 50,000,000")
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ConfigError(f"--duration {dur:g}: must be a whole number of steps of --dt {dt:g}")
    # the record is allocated whole: refuse one that does not fit, before sampling
    memory.check_log(
        round(n) + 1,
        len(wind_columns(cfg)),
        max_memory=max_memory,
        what="the wind record",
        fix="use a larger --dt or a shorter --duration",
    )
    return z, dur, dt


def plot_wind(data: np.ndarray, names, title: str, png: Path, svg: Path | None = None) -> None:
    """Figure in the style of the paper's Figure 3: speed, direction, turbulence vs time.

    Panels: (a) mean speed ``W(z)`` and the magnitude of mean + turbulence, (b) mean
    direction in degrees, (c)-(e) the turbulence components u, v, w, each on its own axis
    so that the fast, small w does not hide the slow, large u.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {n: data[:, j] for j, n in enumerate(names)}
    zero = np.zeros(len(data))
    t = col["t"]
    total = np.sqrt(col["u"] ** 2 + col["v"] ** 2 + col["w"] ** 2)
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
    ax.plot(t, col.get("wind_speed", zero), lw=1.6, color="k", label="mean W(z)")
    ax.set_ylabel("wind speed (m/s)")
    ax.margins(y=0.2)  # headroom for the legend
    ax.legend(loc="upper right", fontsize=9, ncol=2)
    ax.set_title(title, fontsize=11)
    ax = axs[1]
    ax.plot(t, np.degrees(col.get("wind_dir", zero)), lw=1.6, color="k")
    ax.set_ylabel("direction γ (deg)")
    comps = (("u", "tab:blue"), ("v", "tab:orange"), ("w", "tab:green"))
    for ax, (name, color) in zip(axs[2:], comps, strict=True):
        ax.plot(t, col[f"turb_{name}"], lw=0.5, color=color, label=f"turbulence {name}")
        if f"sigma_{name}" in col:  # a model that reports its intensity
            sig = col[f"sigma_{name}"]
            ax.plot(t, sig, lw=0.9, color="0.3", ls="--", label=f"±σ_{name}")
            ax.plot(t, -sig, lw=0.9, color="0.3", ls="--")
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


def write_wind(
    out, cfg: Config, height: float, figure: bool = True, force: bool = False, command: str = ""
) -> dict:
    """Sample ``cfg``'s wind at ``height`` over its time grid and write it into ``out``.

    Returns the record's meta data (also written as ``meta.json``); input errors raise
    :class:`quadwind.config.ConfigError`, before anything is written.
    """
    from ..output import atomic_dir, check_out, write_parquet
    from ..sim import config_hash
    from ..version import __version__

    if not cfg.wind.enabled:
        raise ConfigError(
            f"{cfg.scenario.name}: wind.enabled = false, there is no wind to sample "
            "(use --set wind.enabled=true)"
        )
    check_out(out, force)  # before the sampling, which can take long
    cols = wind_columns(cfg)
    names = [c[0] for c in cols]
    t0 = time.perf_counter()
    data = wind_record(cfg, height)
    wall = time.perf_counter() - t0
    idx = {n: j for j, n in enumerate(names)}
    turb = data[:, [idx["turb_u"], idx["turb_v"], idx["turb_w"]]]
    meta = {
        "quadwind_version": __version__,
        "scenario": cfg.scenario.name,
        "seed": cfg.simulation.seed,
        "config_hash": config_hash(cfg),
        "height": height,
        "duration": cfg.simulation.duration,
        "dt": cfg.simulation.dt,
        "rows": int(data.shape[0]),
        "wind_model": cfg.wind.model,
        "turbulence_model": cfg.turbulence.model,
        "airspeed": cfg.turbulence.airspeed,
        "intensity_law": cfg.turbulence.intensity_law,
        "turbulence": bool(cfg.turbulence.enabled),
        # the record's sample standard deviations next to the model's rms intensity
        "sample_sigma": dict(zip(("u", "v", "w"), map(float, turb.std(axis=0)), strict=True)),
        "wall_time_s": round(wall, 6),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "command": command,
    }
    if all(f"sigma_{c}" in idx for c in "uvw"):
        sig = data[:, [idx["sigma_u"], idx["sigma_v"], idx["sigma_w"]]]
        meta["model_sigma_rms"] = dict(
            zip(("u", "v", "w"), map(float, np.sqrt((sig**2).mean(axis=0))), strict=True)
        )
    with atomic_dir(out, force) as tmp:
        tmeta = {k: meta[k] for k in ("scenario", "seed", "height", "dt", "config_hash")}
        units = {c[0]: c[1] for c in cols}
        docs = {c[0]: c[2] for c in cols}
        write_parquet(tmp / "wind.parquet", names, data, tmeta, units, docs)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        if figure:
            title = f"{cfg.scenario.name}: wind at z = {height:g} m (seed {cfg.simulation.seed})"
            plot_wind(data, names, title, tmp / "wind.png", tmp / "wind.svg")
    return meta
