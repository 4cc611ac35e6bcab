"""``quadwind reproduce``: the paper's study end to end, with figures and an honest report.

Runs both scenarios with both controllers under the default (paper) interpretation, the
interpretation variants that change the outcome, an aerodynamic-scale study, a seed
spread and a step-size convergence check; writes figures, ``metrics.csv``, ``REPORT.md``
and ``REPORT.html``, and every run's ``timeseries.parquet``, ``config.toml``,
``meta.json`` under ``runs/``.

Finished runs are reused when their config hash (and the package version) match, so an
interrupted reproduce resumes where it stopped.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics as metrics_mod
from .config import ConfigError, load, set_literal
from .output import write_atomic

SCENARIOS = ("paper-s1", "paper-s2")
CONTROLLERS = ("rsmc", "pd")
DOCS = "docs/interpretations.md"

#: name -> (overrides, what it changes physically, docs anchor)
VARIANTS = {
    "paper": ({}, "the default reading of every equation (see the table below)", "defaults"),
    "thrust-projected": (
        {"controller.thrust": "projected"},
        "U1 = f . b3: thrust only along the current body z axis (not |f|)",
        "thrust-magnitude-eq-52",
    ),
    "wd-numerical": (
        {"controller.w_d": "numerical"},
        "w_d, w_d' by backward differences of the actual q_d (not the path's feed-forward)",
        "desired-body-rate-w_d",
    ),
    "projected+numerical": (
        {"controller.thrust": "projected", "controller.w_d": "numerical"},
        "both of the above",
        "thrust-magnitude-eq-52",
    ),
    "aero-0.2": ({"aero.scale": 0.2}, "drag force and moment x 0.2", "aerodynamic-scale"),
    "aero-0.1": ({"aero.scale": 0.1}, "drag force and moment x 0.1", "aerodynamic-scale"),
    "aero-0.05": ({"aero.scale": 0.05}, "drag force and moment x 0.05", "aerodynamic-scale"),
    "aero-0.1+projected": (
        {"aero.scale": 0.1, "controller.thrust": "projected"},
        "drag x 0.1 and U1 = f . b3",
        "aerodynamic-scale",
    ),
    "intensity-log": (
        {"turbulence.intensity_law": "log"},
        "turbulence intensities from the log law sigma_u/W = 1/ln(z/0.01)",
        "turbulence-intensities-eqs-45-47",
    ),
    "no-turbulence": ({"turbulence.enabled": False}, "mean wind only", "turbulence-airspeed"),
}
SPREAD_VARIANTS = ("paper", "aero-0.1")
CONVERGE_BY = 12.5  # s: "about 10 s" read as within 25 %
N_SEEDS = 10
DT_STUDY = (2e-3, 1e-3, 5e-4)
STORE_EVERY = 20  # stored time series: every 20th row (50 Hz at dt = 1 ms), plotted runs
STORE_EVERY_OTHER = 100  # seed-spread and dt-study runs (not plotted): 10 Hz


@dataclass(frozen=True)
class RunSpec:
    """One run of the reproduction."""

    scenario: str
    controller: str
    variant: str
    seed: int
    dt: float = 1e-3
    duration: float | None = None
    study: str = "main"  # main | seeds | dt

    @property
    def run_id(self) -> str:
        return (
            f"{self.scenario}__{self.controller}__{self.variant}__s{self.seed}"
            f"__dt{self.dt:g}" + (f"__T{self.duration:g}" if self.duration else "")
        )

    def sets(self) -> list[str]:
        out = [f"controller.kind={self.controller}", f"simulation.seed={self.seed}"]
        out.append(f"simulation.dt={self.dt!r}")
        if self.duration:
            out.append(f"simulation.duration={self.duration!r}")
        for k, v in VARIANTS[self.variant][0].items():
            out.append(f"{k}={set_literal(v)}")
        return out

    def config(self):
        return load(self.scenario, self.sets())

    def command(self) -> str:
        return "quadwind run " + self.scenario + "".join(f" --set {s}" for s in self.sets())


def plan(seed: int = 1, quick: bool = False) -> list[RunSpec]:
    """The runs of the study (``quick``: 30 s, three variants, two seeds, short dt check)."""
    runs: list[RunSpec] = []
    if quick:
        dur, variants, nseeds, dts = 30.0, ("paper", "thrust-projected", "aero-0.1"), 2, DT_STUDY
    else:
        dur, variants, nseeds, dts = None, tuple(VARIANTS), N_SEEDS, DT_STUDY
    for sc in SCENARIOS:
        for c in CONTROLLERS:
            for v in variants:
                runs.append(RunSpec(sc, c, v, seed, duration=dur))
            for v in SPREAD_VARIANTS:
                if v not in variants:
                    continue
                for s in range(seed + 1, seed + nseeds):
                    runs.append(RunSpec(sc, c, v, s, duration=dur, study="seeds"))
            for dt in dts:
                runs.append(
                    RunSpec(sc, c, "no-turbulence", seed, dt=dt, duration=dur or 60.0, study="dt")
                )
    if not quick:
        for c in CONTROLLERS:
            runs.append(RunSpec("paper-s2-continuous", c, "paper", seed))
    # one spec per id (the dt study's 1 ms run may equal a main run)
    seen: dict[str, RunSpec] = {}
    for r in runs:
        seen.setdefault(r.run_id, r)
    return list(seen.values())


# ------------------------------------------------------------------------------ running


def _cached_metrics(d: Path, chash: str, version: str):
    try:
        meta = json.loads((d / "meta.json").read_text())
        if meta.get("config_hash") != chash or meta.get("code") != version:
            return None
        if not (d / "timeseries.parquet").is_file():
            return None
        m = json.loads((d / "metrics.json").read_text())
        if m.pop("metrics_version", None) != metrics_mod.METRICS_VERSION:
            return None
        return m
    except (OSError, ValueError):
        return None


def execute(spec: RunSpec, runs_dir: Path) -> dict:
    """Run one spec (or reuse its finished directory) and return its metrics row.

    A finished run is reused only if its config hash and the code fingerprint (every source
    file of the package) match: a code change recomputes it.
    """
    from .fingerprint import code_fingerprint
    from .output import atomic_dir, write_run_files
    from .sim import Result, config_hash, simulate

    cfg = spec.config()
    chash = config_hash(cfg)
    d = runs_dir / spec.run_id
    m = _cached_metrics(d, chash, code_fingerprint())
    reused = m is not None
    if m is None:
        res = simulate(cfg)
        m = metrics_mod.of_result(res)
        every = STORE_EVERY if spec.study == "main" else STORE_EVERY_OTHER
        stored = Result(data=res.data[::every], config=cfg, status=res.status)
        stored.wall_time = res.wall_time
        with atomic_dir(d, force=True) as tmp:
            extra = {"stored_every": every, "command": spec.command(), "code": code_fingerprint()}
            write_run_files(tmp, stored, extra_meta=extra)
            mj = {**m, "metrics_version": metrics_mod.METRICS_VERSION}
            (tmp / "metrics.json").write_text(json.dumps(mj, indent=1, default=_json_num) + "\n")
    row = {
        "run_id": spec.run_id,
        "scenario": spec.scenario,
        "controller": spec.controller,
        "variant": spec.variant,
        "study": spec.study,
        "seed": spec.seed,
        "dt": spec.dt,
        "duration": cfg.simulation.duration,
        "aero_scale": cfg.aero.scale,
        "command": spec.command(),
    }
    row.update(m)
    row["_reused"] = reused
    return row


def _json_num(x):
    return float(x)


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(round(v, 10))
    return str(v)


CSV_LEAD = ("run_id", "scenario", "controller", "variant", "study", "seed", "dt", "duration")
CSV_COLUMNS = CSV_LEAD + ("aero_scale",) + metrics_mod.METRIC_COLUMNS + ("command",)


def write_metrics_csv(rows: list[dict], path: Path) -> None:
    """``metrics.csv``: one row per run, sorted by run id, fixed formatting (byte-stable)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in sorted(rows, key=lambda r: r["run_id"]):
        w.writerow([_fmt(r[c]) for c in CSV_COLUMNS])
    path.write_text(buf.getvalue())


# ------------------------------------------------------------------------------ claims


@dataclass
class Claim:
    """A claim of the paper, its measured numbers and the verdict."""

    key: str
    text: str
    paper: str
    measured: str = ""
    verdict: str = ""
    spread: str = ""
    reason: str = ""
    holds_under: list = field(default_factory=list)


def _get(rows, sc, ctrl, variant, seed):
    for r in rows:
        if (
            r["scenario"] == sc
            and r["controller"] == ctrl
            and r["variant"] == variant
            and r["seed"] == seed
            and r.get("study", "main") != "dt"
        ):
            return r
    return None


def _ok(r):
    return r is not None and r["status"] == "ok"


def _f(x, unit="", nd=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{nd}g}{unit}"


def _check_converge(rows, variant, seed):
    vals = []
    good = True
    for sc in SCENARIOS:
        r = _get(rows, sc, "rsmc", variant, seed)
        te = r["t_enter"] if _ok(r) else math.nan
        rms = r["rms_pos_after20"] if _ok(r) else math.nan
        tc = r["t_converge"] if _ok(r) else math.nan
        vals.append(
            f"{sc}: within 1 m at {_f(te, ' s')}, RMS after 20 s {_f(rms, ' m')}, "
            f"stays within 1 m from {_f(tc, ' s')}"
        )
        good &= math.isfinite(te) and te <= CONVERGE_BY and math.isfinite(rms) and rms < 1.0
    return good, "; ".join(vals)


def _check_peak600(rows, variant, seed):
    vals, good = [], True
    for sc in SCENARIOS:
        r = _get(rows, sc, "rsmc", variant, seed)
        pk = r["peak_rotor"] if r else math.nan
        vals.append(f"{sc}: peak = {_f(pk, ' rad/s', 4)}")
        good &= _ok(r) and pk < 600.0
    return good, "; ".join(vals)


def _check_after300(rows, variant, seed):
    r = _get(rows, "paper-s2", "rsmc", variant, seed)
    r1 = _get(rows, "paper-s1", "rsmc", variant, seed)
    pk = r["peak_rotor_after20"] if _ok(r) else math.nan
    pk1 = r1["peak_rotor_after20"] if _ok(r1) else math.nan
    good = math.isfinite(pk) and pk < 300.0
    return good, (
        f"paper-s2: peak after 20 s = {_f(pk, ' rad/s', 4)} (paper-s1: {_f(pk1, ' rad/s', 4)})"
    )


def _check_pd_twice(rows, variant, seed):
    vals, good = [], True
    for sc in SCENARIOS:
        a = _get(rows, sc, "rsmc", variant, seed)
        b = _get(rows, sc, "pd", variant, seed)
        if not (_ok(a) and _ok(b)):
            st = b["status"] if b else "missing"
            vals.append(f"{sc}: PD {st}" + (f" at {_f(b['diverged_at'], ' s')}" if b else ""))
            good = False
            continue
        ratio = b["peak_rotor"] / a["peak_rotor"]
        vals.append(f"{sc}: PD/RSMC peak = {_f(ratio, '', 3)}")
        good &= 1.5 <= ratio <= 2.5
    return good, "; ".join(vals)


def _check_better(rows, variant, seed, metric, label):
    vals, good = [], True
    for sc in SCENARIOS:
        a = _get(rows, sc, "rsmc", variant, seed)
        b = _get(rows, sc, "pd", variant, seed)
        if not _ok(a):
            vals.append(f"{sc}: RSMC {a['status'] if a else 'missing'}")
            good = False
            continue
        if not _ok(b):
            vals.append(f"{sc}: RSMC {label} {_f(a[metric])}; PD diverged")
            continue
        vals.append(f"{sc}: {label} RSMC {_f(a[metric])} vs PD {_f(b[metric])}")
        good &= a[metric] < b[metric]
    return good, "; ".join(vals)


def _check_bounds(rows, variant, seed):
    vals, good = [], True
    for sc in SCENARIOS:
        r = _get(rows, sc, "rsmc", variant, seed)
        if r is None:
            good = False
            continue
        mD = max(r["max_D_x"], r["max_D_y"], r["max_D_z"])
        mT = max(r["max_T_x"], r["max_T_y"], r["max_T_z"])
        vals.append(
            f"{sc}: max|D_i| = {_f(mD)} vs delta_p = {_f(r['delta_p'])}, "
            f"max|T_i| = {_f(mT)} vs delta_a = {_f(r['delta_a'])}"
        )
        good &= mD <= r["delta_p"] and mT <= r["delta_a"]
    return good, "; ".join(vals)


CLAIMS = (
    (
        "converge",
        "Position and attitude converge within about 10 s in both scenarios",
        "about 10 s (Sections 4.1, 4.2); we require: within 1 m by 12.5 s and RMS error "
        "after 20 s below 1 m",
        _check_converge,
    ),
    (
        "rsmc-600",
        "RSMC rotor speeds stay below 600 rad/s",
        "below 600 rad/s (Figures 7a, 10a)",
        _check_peak600,
    ),
    (
        "rsmc-300",
        "RSMC rotor speeds fall below 300 rad/s after convergence (Scenario 2)",
        "below 300 rad/s after convergence (Figure 10a); we take 'after convergence' as "
        "t >= 20 s (the paper converges by about 10 s)",
        _check_after300,
    ),
    (
        "pd-twice",
        "PD needs about twice the RSMC's peak rotor speed",
        "about twice (Figures 7b, 10b); we count 1.5-2.5 as 'about twice'",
        _check_pd_twice,
    ),
    (
        "rsmc-tracks-better",
        "RSMC tracks the path better than PD",
        "PD has larger tracking errors (Figures 5, 8)",
        lambda rows, v, s: _check_better(
            rows, v, s, "rms_pos_after20", "RMS pos err after 20 s (m)"
        ),
    ),
    (
        "rsmc-oscillates-less",
        "RSMC oscillates less than PD",
        "PD shows more oscillation (Figures 5b, 8b)",
        lambda rows, v, s: _check_better(
            rows, v, s, "rms_rate_after20", "RMS |w| after 20 s (rad/s)"
        ),
    ),
    (
        "within-delta",
        "The disturbances stay within the RSMC's delta bounds",
        "bounded, so delta_p = 0.2, delta_a = 0.5 suffice (Section 4.1, Figure 6)",
        _check_bounds,
    ),
)


def evaluate_claims(rows: list[dict], seed: int, n_seeds: int = N_SEEDS) -> list[Claim]:
    """Verdict of every claim: under the paper variant, its seed spread, and other variants."""
    out = []
    variants = sorted({r["variant"] for r in rows if r.get("study", "main") == "main"})
    for key, text, paper, check in CLAIMS:
        c = Claim(key, text, paper)
        holds, c.measured = check(rows, "paper", seed)
        seeds = sorted({r["seed"] for r in rows if r["variant"] == "paper"})
        n_hold = sum(1 for s in seeds if check(rows, "paper", s)[0])
        c.spread = f"holds for {n_hold} of {len(seeds)} seeds"
        c.holds_under = [v for v in variants if v != "paper" and check(rows, v, seed)[0]]
        if holds:
            c.verdict = "holds"
        elif c.holds_under:
            c.verdict = "holds only under variant " + ", ".join(c.holds_under)
        else:
            c.verdict = "does not hold"
        out.append(c)
    return out


def _reason(c: Claim, rows, seed) -> str:
    r1 = _get(rows, "paper-s1", "rsmc", "paper", seed)
    if r1 is None or c.verdict == "holds":
        return ""
    mD = max(r1["max_D_x"], r1["max_D_y"], r1["max_D_z"])
    mT = max(r1["max_T_x"], r1["max_T_y"], r1["max_T_z"])
    ratio = f"{mD / r1['delta_p']:.0f}x delta_p and {mT / r1['delta_a']:.0f}x delta_a"
    pd = _get(rows, "paper-s1", "pd", "paper", seed)
    if c.key == "pd-twice" and pd is not None and pd["status"] != "ok":
        return (
            f"PD as printed diverges (at {_f(pd['diverged_at'], ' s')} in Scenario 1): it asks "
            "for more than 10 g of horizontal force on the 60 m initial error, commands |f| "
            "whatever the attitude, and its position loop is faster than its attitude loop "
            "(linearly unstable even at hover, see docs/interpretations.md#pd-baseline-eqs-62-63)."
        )
    if c.key in ("converge", "rsmc-300", "within-delta"):
        return (
            f"With the printed drag laws (Eqs. 14-15) the Scenario 1 disturbance peaks at {ratio}"
            ": far outside the bounds the Lyapunov argument needs, so the sliding variables are "
            "not held near zero and the vehicle is pushed off the path. Scaling the drag down "
            "(variants aero-*) restores the paper's picture."
        )
    if c.key == "rsmc-600":
        return (
            f"Marginal: the Scenario 1 peak is {_f(r1['peak_rotor'], ' rad/s', 4)} against 600; "
            "see the seed spread."
        )
    return ""


# ------------------------------------------------------------------------------ figures


def _load_ts(runs_dir: Path, run_id: str):
    from .plotting import read_columns

    d = runs_dir / run_id
    ts = read_columns(d / "timeseries.parquet")
    meta = json.loads((d / "meta.json").read_text())
    ts["_status"] = (
        "ok" if meta["status"] == "ok" else f"diverged at t = {meta['diverged_at']:.2f} s"
    )
    return ts


def draw_figures(out: Path, rows: list[dict], seed: int, quick: bool) -> list[Path]:
    """Figures 3-10 for the paper variant and the aero-0.1 variant, and the summary."""
    from . import plotting

    runs_dir = out / "runs"
    figs = out / "figures"
    made: list[Path] = []
    spec = {(r["scenario"], r["controller"], r["variant"], r["seed"], r["study"]): r for r in rows}
    n = {"paper-s1": (3, 5, 6, 7), "paper-s2": (3, 8, 9, 10)}
    first = True
    for variant in ("paper", "aero-0.1"):
        for sc in SCENARIOS:
            rr = spec.get((sc, "rsmc", variant, seed, "main"))
            rp = spec.get((sc, "pd", variant, seed, "main"))
            if rr is None:
                continue
            ts_r = _load_ts(runs_dir, rr["run_id"])
            runs = {"rsmc": ts_r}
            if rp is not None:
                runs["pd"] = _load_ts(runs_dir, rp["run_id"])
            f3, f5, f6, f7 = n[sc]
            tag = f"{sc}, variant {variant}, seed {seed}"
            sfx = f"{sc}_{variant}"
            if first:
                made += plotting.fig_path(
                    ts_r, "Figure 4: desired path (Eqs. 79-80)", figs, "fig4_path"
                )
                first = False
            if variant == "paper":
                made += plotting.fig_wind(
                    ts_r, f"Figure {f3}: wind at the vehicle ({tag})", figs, f"fig3_wind_{sc}"
                )
            made += plotting.fig_states(
                runs, f"Figure {f5}: position and attitude ({tag})", figs, f"fig{f5}_states_{sfx}"
            )
            made += plotting.fig_disturbance(
                ts_r,
                [rr["delta_p"]],
                [rr["delta_a"]],
                f"Figure {f6}: disturbance, RSMC run ({tag})",
                figs,
                f"fig{f6}_disturbance_{sfx}",
            )
            made += plotting.fig_rotors(
                runs, f"Figure {f7}: rotor speeds ({tag})", figs, f"fig{f7}_rotors_{sfx}"
            )
    aero_rows = [
        r
        for r in rows
        if r["study"] == "main"
        and r["seed"] == seed
        and r["variant"] in ("paper", "aero-0.2", "aero-0.1", "aero-0.05")
    ]
    made += plotting.fig_summary(aero_rows, figs)
    return made


# ------------------------------------------------------------------------------ report


def _seed_stats(rows, sc, ctrl, variant, metric):
    vals = np.array(
        [
            r[metric]
            for r in rows
            if r["scenario"] == sc
            and r["controller"] == ctrl
            and r["variant"] == variant
            and r["study"] != "dt"
            and r["status"] == "ok"
        ],
        dtype=float,
    )
    n_all = sum(
        1
        for r in rows
        if r["scenario"] == sc
        and r["controller"] == ctrl
        and r["variant"] == variant
        and r["study"] != "dt"
    )
    n_ok = vals.size
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return f"n/a ({n_ok} of {n_all} runs ok, none with a value)"
    return (
        f"{np.mean(vals):.3g} +- {np.std(vals, ddof=1) if vals.size > 1 else 0:.2g} "
        f"[{np.min(vals):.3g}, {np.max(vals):.3g}] (over {vals.size} of {n_all} runs)"
    )


INTERPRETATIONS = (
    (
        "`controller.thrust`",
        "`norm`: U1 = \\|f\\| (Eq. 52)",
        "`projected`",
        "thrust-magnitude-eq-52",
    ),
    (
        "`controller.w_d`",
        "`feedforward` (path's feed-forward attitude)",
        "`numerical`, `zero`",
        "desired-body-rate-w_d",
    ),
    ("`aero.scale`", "1 (Eqs. 14-15 as printed)", "any >= 0", "aerodynamic-scale"),
    (
        "`turbulence.intensity_law`",
        "`notes` (our reading of Eqs. 45-47)",
        "`log`",
        "turbulence-intensities-eqs-45-47",
    ),
    (
        "`turbulence.airspeed`",
        "`mean-relative`, floor 1 m/s",
        "`mean-wind`, `fixed`",
        "turbulence-airspeed",
    ),
    (
        "Scenario 2 direction after 60 s",
        "`paper-s2`: pi/180 (90 - t) as printed",
        "`paper-s2-continuous`",
        "scenario-2",
    ),
    ("`controller.switch`", "`tanh` (paper)", "`sgn`", "rsmc-attitude-law-eq-78"),
    ("`controller.rate`", "every RK4 step (zero-order hold)", "any rate in Hz", "control-rate"),
    ("`wind.min_height`", "0.1 m", "> 0", "height-clamp"),
)


def _dt_verdict(rows) -> str:
    """How far the 1-ms runs of the dt study are from the 0.5-ms runs."""
    worst = 0.0
    n = 0
    dtd = []
    for r in rows:
        if r["study"] != "dt" or r["dt"] != 1e-3:
            continue
        for q in rows:
            if not (
                q["study"] == "dt"
                and q["dt"] == 5e-4
                and (q["scenario"], q["controller"]) == (r["scenario"], r["controller"])
            ):
                continue
            if r["status"] == "ok" and q["status"] == "ok":
                for k in ("rms_pos_after20", "peak_rotor", "final_pos_err"):
                    if math.isfinite(r[k]) and q[k] != 0:
                        worst = max(worst, abs(r[k] / q[k] - 1.0))
                        n += 1
            elif r["status"] != "ok" and q["status"] != "ok":
                dtd.append(abs(r["diverged_at"] - q["diverged_at"]))
    out = (
        f"Between dt = 1 ms (the default) and 0.5 ms the flown runs' metrics differ by at most "
        f"{worst:.1e} (relative, {n} comparisons): the default step is converged."
        if n
        else "No pair of flown runs at 1 ms and 0.5 ms to compare."
    )
    if dtd:
        out += (
            f" Runs that diverge at both steps do so at times at most {max(dtd) * 1e3:.1f} ms "
            "apart."
        )
    return out


def _header(a, *names):
    a("| " + " | ".join(names) + " |")
    a("|" + "---|" * len(names))


def write_report(out: Path, rows, claims, seed, quick, figures) -> None:
    from . import __version__

    L = []
    a = L.append
    a("# Reproduction of Bae & Kang (2025): what the simulation shows\n")
    a(
        "Bae & Kang, *Quaternion-Based Robust Sliding-Mode Controller for Quadrotor Operation "
        "Under Wind Disturbance*, Aerospace 2025, 12(2), 93.\n"
    )
    a(
        f"- quadwind {__version__}; default seed {seed}; {'QUICK (reduced) run; ' if quick else ''}"
        f"{len(rows)} runs."
    )
    a(
        f"- Regenerate everything: `quadwind reproduce --out DIR{' --quick' if quick else ''}"
        f" --seed {seed}`. Each run's resolved config and seed are in "
        "`runs/<run_id>/config.toml` and `meta.json`; `metrics.csv` lists every run with the "
        "`quadwind run` command that regenerates it alone (add `--out DIR`)."
    )
    a(
        "- Metrics are computed from the full-rate (dt) time series; the stored "
        f"`timeseries.parquet` keeps every {STORE_EVERY}th row of the plotted runs and every "
        f"{STORE_EVERY_OTHER}th of the others (`quadwind plot DIR` redraws the figures).\n"
    )

    a("## Verdicts\n")
    _header(a, "claim", "paper", f"measured (variant `paper`, seed {seed})", "seeds", "verdict")
    for c in claims:
        a(f"| {c.text} | {c.paper} | {c.measured} | {c.spread} | **{c.verdict}** |")
    a("")
    for c in claims:
        rs = _reason(c, rows, seed)
        if rs:
            a(f"- *{c.text}*: {rs}")
    a("")
    a(
        "A variant that makes a claim hold is named with what it changes physically "
        "(see the variant table). The model is not tuned to flatter the paper.\n"
    )

    a("## Interpretation choices\n")
    a(
        f"Every reading of a garbled or ambiguous equation is written down in [{DOCS}]"
        f"(../{DOCS}) (equation, reading, reason). The ones that change results are options:\n"
    )
    a("| option | default (the `paper` variant) | alternatives | docs |")
    a("|---|---|---|---|")
    for opt, default, alt, anchor in INTERPRETATIONS:
        a(f"| {opt} | {default} | {alt} | [{DOCS}#{anchor}](../{DOCS}#{anchor}) |")
    a("")

    a("## Variants (default seed)\n")
    _header(
        a,
        "scenario",
        "controller",
        "variant",
        "what it changes",
        "status",
        "within 1 m at (s)",
        "RMS err >20 s (m)",
        "peak rotor (rad/s)",
        "peak >20 s",
        "max\\|D_i\\| (m/s^2)",
        "max\\|T_i\\| (rad/s^2)",
    )
    for r in sorted(
        (r for r in rows if r["study"] == "main" and r["seed"] == seed),
        key=lambda r: (r["scenario"], r["controller"], list(VARIANTS).index(r["variant"])),
    ):
        st = r["status"] if r["status"] == "ok" else f"diverged at {r['diverged_at']:.2f} s"
        mD = max(r["max_D_x"], r["max_D_y"], r["max_D_z"])
        mT = max(r["max_T_x"], r["max_T_y"], r["max_T_z"])
        a(
            f"| {r['scenario']} | {r['controller']} | `{r['variant']}` | "
            f"{VARIANTS[r['variant']][1]} | {st} | {_f(r['t_enter'])} | "
            f"{_f(r['rms_pos_after20'])} | {_f(r['peak_rotor'], '', 4)} | "
            f"{_f(r['peak_rotor_after20'], '', 4)} | {_f(mD)} | {_f(mT)} |"
        )
    a("")

    a("## Spread over seeds\n")
    last = seed + (2 if quick else N_SEEDS) - 1
    a(f"Mean +- standard deviation [min, max] over seeds {seed}..{last} of each headline run.\n")
    cols = ("RMS err >20 s (m)", "peak rotor (rad/s)", "within 1 m at (s)")
    _header(a, "scenario", "controller", "variant", *cols)
    for sc in SCENARIOS:
        for c in CONTROLLERS:
            for v in SPREAD_VARIANTS:
                if not any(r["variant"] == v for r in rows):
                    continue
                a(
                    f"| {sc} | {c} | `{v}` | {_seed_stats(rows, sc, c, v, 'rms_pos_after20')} | "
                    f"{_seed_stats(rows, sc, c, v, 'peak_rotor')} | "
                    f"{_seed_stats(rows, sc, c, v, 't_enter')} |"
                )
    a("")

    a("## Convergence in the step size\n")
    a("Without turbulence (its samples depend on the grid), the same run at three steps:\n")
    cols = ("RMS err >20 s (m)", "peak rotor (rad/s)", "final pos err (m)")
    _header(a, "scenario", "controller", "dt (s)", "status", *cols)
    for r in sorted(
        (r for r in rows if r["study"] == "dt"),
        key=lambda r: (r["scenario"], r["controller"], -r["dt"]),
    ):
        st = r["status"] if r["status"] == "ok" else f"diverged at {r['diverged_at']:.4f} s"
        a(
            f"| {r['scenario']} | {r['controller']} | {r['dt']:g} | {st} | "
            f"{_f(r['rms_pos_after20'], '', 6)} | {_f(r['peak_rotor'], '', 6)} | "
            f"{_f(r['final_pos_err'], '', 6)} |"
        )
    a("\n" + _dt_verdict(rows) + "\n")

    a("## Figures\n")
    for p in figures:
        if p.suffix == ".png":
            a(f"### {p.stem}\n\n![{p.stem}](figures/{p.name})\n")
    text = "\n".join(L) + "\n"
    (out / "REPORT.md").write_text(text)
    (out / "REPORT.html").write_text(_html(text, out))


def _html(md: str, out: Path) -> str:
    """A self-contained HTML rendering of the report (tables, headings, inline PNGs)."""
    import html as h
    import re

    body = []
    in_table = False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= set("-:") for c in cells):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
                tag = "th"
            else:
                tag = "td"
            body.append(
                "<tr>" + "".join(f"<{tag}>{_inline(h.escape(c))}</{tag}>" for c in cells) + "</tr>"
            )
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        m = re.match(r"!\[(.*?)\]\((.*?)\)", line)
        if m:
            png = out / m.group(2)
            data = base64.b64encode(png.read_bytes()).decode() if png.is_file() else ""
            body.append(f'<img alt="{h.escape(m.group(1))}" src="data:image/png;base64,{data}">')
        elif line.startswith("#"):
            lvl = len(line) - len(line.lstrip("#"))
            body.append(f"<h{lvl}>{_inline(h.escape(line[lvl:].strip()))}</h{lvl}>")
        elif line.startswith("- "):
            body.append(f"<p>&bull; {_inline(h.escape(line[2:]))}</p>")
        elif line.strip():
            body.append(f"<p>{_inline(h.escape(line))}</p>")
    if in_table:
        body.append("</table>")
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto;line-height:1.4}"
        "table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #bbb;padding:3px 6px}"
        "img{max-width:100%;border:1px solid #ddd}"
    )
    return (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>quadwind reproduction</title>"
        f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n"
    )


def _inline(s: str) -> str:
    import re

    s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
    s = re.sub(r"`(.+?)`", r"<code>\1</code>", s)
    s = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r'<a href="\2">\1</a>', s)
    return s


# ------------------------------------------------------------------------------ CLI


def reproduce(out, quick=False, seed=1, jobs=0, force=False, progress=True) -> dict:
    """Run the study into ``out``; return a summary dict (paths, claims, counts)."""
    from .progress import Progress

    out = Path(out)
    if seed < 0:
        raise ConfigError(f"--seed {seed}: must be >= 0")
    if jobs < 0:
        raise ConfigError(f"--jobs {jobs}: must be >= 0")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    if (out / "REPORT.md").exists() and not force:
        raise ConfigError(
            f"--out {out}: holds a finished reproduction; use --force to replace it "
            "(finished runs with the same config are reused)"
        )
    if out.exists() and any(out.iterdir()) and not (out / "runs").is_dir() and not force:
        raise ConfigError(f"--out {out}: directory exists and is not a quadwind reproduction")
    specs = plan(seed, quick)
    for s in specs:  # validate every config before any work
        s.config()
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    jobs = jobs or (os.cpu_count() or 1)
    bar = Progress(len(specs), "runs", enabled=progress)

    def one(spec):
        r = execute(spec, runs_dir)
        bar.update()
        return r

    with ThreadPoolExecutor(max_workers=jobs) as ex:
        rows = list(ex.map(one, specs))
    bar.close()
    reused = sum(r.pop("_reused") for r in rows)
    write_atomic(out / "metrics.csv", lambda tmp: write_metrics_csv(rows, tmp))
    claims = evaluate_claims(rows, seed, 2 if quick else N_SEEDS)
    if (out / "figures").exists():
        shutil.rmtree(out / "figures")
    figures = draw_figures(out, rows, seed, quick)
    write_report(out, rows, claims, seed, quick, figures)
    return {"runs": len(rows), "reused": reused, "claims": claims, "figures": figures}


def run_reproduce_cli(args) -> int:
    summary = reproduce(
        args.out,
        quick=args.quick,
        seed=args.seed,
        jobs=args.jobs,
        force=args.force,
        progress=not args.no_progress,
    )
    print(
        f"{summary['runs']} runs ({summary['reused']} reused), "
        f"{len(summary['figures'])} figure files -> {args.out}/REPORT.md"
    )
    for c in summary["claims"]:
        print(f"  {c.verdict:>12s}  {c.text}")
    return 0


def run_plot_cli(args) -> int:
    out = Path(args.dir)
    path = out / "metrics.csv"
    if not path.is_file():
        raise ConfigError(f"{out}: no metrics.csv; run 'quadwind reproduce --out {out}' first")
    rows = []
    with path.open() as f:
        for r in csv.DictReader(f):
            for k, v in r.items():
                if k in ("seed",):
                    r[k] = int(v)
                elif k not in (
                    "run_id",
                    "scenario",
                    "controller",
                    "variant",
                    "study",
                    "status",
                    "command",
                ):
                    r[k] = float(v)
            rows.append(r)
    seeds = sorted({r["seed"] for r in rows if r["study"] == "main"})
    quick = all(r["duration"] < 100 for r in rows)
    figs = draw_figures(out, rows, seeds[0], quick)
    print(f"{len(figs)} figure files -> {out}/figures")
    return 0
