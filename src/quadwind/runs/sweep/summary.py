"""SUMMARY.md of a sweep: success rates with Wilson intervals, medians with bootstrap
intervals, per-axis figures, a heat map for two-axis grids, and the worst runs."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from ...output import write_text_atomic
from ...schema import printable
from ...version import __version__
from .study import Study, replay_command, toml_literal

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n``."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the bounds are exactly 0 and 1 at k = 0 and k = n; avoid rounding noise there
    return (0.0 if k == 0 else max(0.0, c - h), 1.0 if k == n else min(1.0, c + h))


def bootstrap_median(x, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Median and a 95 % percentile-bootstrap interval (seeded: summaries are reproducible)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    med = float(np.median(x))
    if x.size == 1:
        return (med, med, med)
    rng = np.random.default_rng(seed)
    meds = np.median(x[rng.integers(0, x.size, (n_boot, x.size))], axis=1)
    lo, hi = np.percentile(meds, [2.5, 97.5])
    return (med, float(lo), float(hi))


def success_mask(study: Study, cols: dict) -> np.ndarray:
    """Success: status ``ok`` and ``success_metric < tolerance`` (NaN counts as a failure)."""
    m = np.asarray(cols[study.success_metric], float)
    with np.errstate(invalid="ignore"):
        return (np.asarray(cols["status"]) == "ok") & (m < study.tolerance)


def plugin_errors(table) -> tuple[int, str]:
    """How many runs a plug-in's exception stopped (status ``error``), and the first of them
    (lowest point, then run) as ``"point P, run R: reason"``; ``(0, "")`` if none."""
    status = np.asarray(table["status"].to_pylist())
    bad = np.flatnonzero(status == "error")
    if not len(bad):
        return 0, ""
    point, run = table["point"].to_numpy(), table["run"].to_numpy()
    i = min(bad, key=lambda j: (point[j], run[j]))
    return len(bad), f"point {point[i]}, run {run[i]}: {table['reason'][int(i)].as_py()}"


def point_stats(study: Study, cols: dict) -> list[dict]:
    """Per grid point: runs, successes with a Wilson interval, medians with bootstrap CIs."""
    ok = success_mask(study, cols)
    status = np.asarray(cols["status"])
    pts = np.asarray(cols["point"])
    rows = []
    for p in study.points:
        sel = pts == p.index
        n = int(sel.sum())
        k = int(ok[sel].sum())
        r = {
            "point": p.index,
            **p.values,
            "n": n,
            "n_ok": int((status[sel] == "ok").sum()),
            "success": k,
            "rate": k / n if n else math.nan,
            "rate_ci": wilson(k, n),
        }
        fine = sel & (status == "ok")
        for m in study.summary["metrics"]:
            r[m] = bootstrap_median(np.asarray(cols[m], float)[fine], seed=p.index)
            x = np.asarray(cols[m], float)[fine]
            x = x[np.isfinite(x)]
            r[m + "_p10_p90"] = (
                tuple(float(v) for v in np.percentile(x, [10, 90])) if x.size else (math.nan,) * 2
            )
        rows.append(r)
    return rows


def _fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def _series(study: Study) -> list[tuple[str, list]]:
    """(axis, values) pairs; numeric axes first: the first is the headline's x axis."""

    def numeric(a):
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in study.grid[a])

    return sorted(((a, study.grid[a]) for a in study.axes), key=lambda av: not numeric(av[0]))


def _headline(study: Study, stats: list[dict]) -> list[str]:
    """Per combination of the other axes: the largest value of the first numeric axis
    up to which every grid point's success rate is >= the level."""
    axes = [a for a, _ in _series(study)]
    xs = [a for a in axes if a != study.summary["by"]]
    if not xs:
        return []
    x = xs[0]
    others = [a for a in axes if a != x]
    level = study.summary["level"]
    lines = []
    groups: dict = {}
    for r in stats:
        groups.setdefault(tuple(r[a] for a in others), []).append(r)
    for key, rs in groups.items():
        rs = sorted(rs, key=lambda r: study.grid[x].index(r[x]))
        held = None
        for r in rs:
            if r["rate"] >= level:
                held = r[x]
            else:
                break
        label = ", ".join(f"{a} = {v}" for a, v in zip(others, key, strict=True)) or "all"
        extra = []
        for m in study.summary["metrics"]:
            if m == study.success_metric:
                continue
            meds = [r[m][0] for r in rs if r[x] == held] if held is not None else []
            if meds and math.isfinite(meds[0]):
                extra.append(f"median {m} {_fmt(meds[0])} there")
        if held is None:
            what = f"success rate below {level:g} already at {x} = {rs[0][x]}"
        elif held == rs[-1][x]:
            what = f"keeps the path over the whole range, up to {x} = {held}"
        else:
            what = f"keeps the path up to {x} = {held}"
        lines.append(
            f"- **{label}**: {what}"
            + (f" ({'; '.join(extra)})" if extra else "")
            + "; rates: "
            + ", ".join(f"{r[x]}: {r['success']}/{r['n']}" for r in rs)
        )
    return lines


def _curves(study: Study, stats: list[dict]) -> list[str]:
    """Per series (``by``), the success rate and the first summary metric against the first
    numeric axis: one table per combination of any other axes, a column pair per series."""
    by = study.summary["by"]
    axes = [a for a, _ in _series(study)]
    xs = [a for a in axes if a != by]
    if by is None or not xs or not study.summary["metrics"]:
        return []
    x, m = xs[0], study.summary["metrics"][0]
    others = [a for a in study.axes if a not in (x, by)]
    groups: dict = {}
    for r in stats:
        groups.setdefault(tuple(r[a] for a in others), {})[(r[x], r[by])] = r
    L = [f"## Curves: success rate and median `{m}` against `{x}`, per `{by}`", ""]
    hdr = [x] + [f"{g}: {w}" for g in study.grid[by] for w in ("success [95% CI]", f"{m} [95% CI]")]
    for key, cells in groups.items():
        if others:
            L += [", ".join(f"`{a} = {v}`" for a, v in zip(others, key, strict=True)), ""]
        L += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
        for xv in study.grid[x]:
            row = [str(xv)]
            for g in study.grid[by]:
                r = cells.get((xv, g))
                if r is None:
                    row += ["", ""]
                    continue
                lo, hi = r["rate_ci"]
                row.append(f"{r['success']}/{r['n']} [{_fmt(lo, 2)}, {_fmt(hi, 2)}]")
                med, mlo, mhi = r[m]
                row.append(f"{_fmt(med)} [{_fmt(mlo)}, {_fmt(mhi)}]")
            L.append("| " + " | ".join(row) + " |")
        L.append("")
    return L


def write_summary(study: Study, out, table) -> Path:
    """``DIR/SUMMARY.md`` and ``DIR/figures/``: success rates, error distributions, worst runs."""
    out = Path(out)
    cols = {n: table[n].to_numpy(zero_copy_only=False) for n in table.column_names}
    stats = point_stats(study, cols)
    figs = []
    try:
        figs = draw_figures(study, stats, out / "figures")
    except ImportError:
        pass  # matplotlib is optional; the tables below say everything
    sm = study.success_metric
    L = [f"# Sweep: {printable(study.name)}", ""]
    if study.description:
        L += [study.description, ""]
    L += [
        f"- study `{study.source}`, hash `{study.hash[:16]}`, quadwind {__version__}"
        + (" (**quick** form)" if study.quick else ""),
        f"- base scenario `{study.base}`; fixed: "
        + (", ".join(f"`{k} = {toml_literal(v)}`" for k, v in study.sets.items()) or "none")
        + (f"; quick: `simulation.duration = {study.quick['duration']}`" if study.quick else ""),
        "- grid: " + "; ".join(f"`{a}` in {study.grid[a]}" for a in study.axes),
        "- random per run: "
        + (
            ", ".join(f"`{k}` ~ {v}" for k, v in sorted(study.points[0].config.dispersions.items()))
            or "none (only the turbulence seed varies)"
        )
        + (
            "; the draws move the plant only: the controller flies with the base scenario's "
            "nominal model of the vehicle (`[controller.model]`, docs/interpretations.md)"
            if study.points[0].config.dispersions
            else ""
        ),
        f"- {len(study.points)} grid points x {study.seeds} seeds = {len(cols['run'])} runs; "
        f"run seeds are common to all grid points (base seed {study.seed}); "
        f"total compute {float(np.sum(cols['wall_time'])):.1f} s",
        "",
        "**Success** = the run finished (status `ok`: position error below "
        "`simulation.max_position_error` and body rate below `simulation.max_body_rate` "
        "throughout, and no plug-in raised) and "
        f"`{sm} < {study.tolerance:g}` m. Rates carry 95 % Wilson intervals; "
        "medians of the error metrics are over the runs with status `ok`, with 95 % "
        "percentile-bootstrap intervals (2000 resamples).",
        "",
        f"## Where each controller keeps the path (success rate >= {study.summary['level']:g})",
        "",
    ]
    L += _headline(study, stats) + [""]
    L += _curves(study, stats)
    L += ["## Per grid point", ""]
    hdr = [*study.axes, "runs", "status ok", "success rate [95% CI]"] + [
        f"median {m} [95% CI]" for m in study.summary["metrics"]
    ]
    L += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for r in stats:
        cells = [str(r[a]) for a in study.axes] + [
            str(r["n"]),
            str(r["n_ok"]),
            f"{_fmt(r['rate'], 2)} [{_fmt(r['rate_ci'][0], 2)}, {_fmt(r['rate_ci'][1], 2)}]",
        ]
        for m in study.summary["metrics"]:
            med, lo, hi = r[m]
            cells.append(f"{_fmt(med)} [{_fmt(lo)}, {_fmt(hi)}]")
        L.append("| " + " | ".join(cells) + " |")
    L.append("")
    if figs:
        L += ["## Figures", ""] + [
            f"![{f.stem}](figures/{f.name})" for f in figs if f.suffix == ".png"
        ]
        L.append("")
    L += _worst_section(study, cols)
    path = out / "SUMMARY.md"
    # the study's name, description, paths and values as given, but never a control
    # character that a `cat SUMMARY.md` would send to the terminal
    write_text_atomic(path, printable("\n".join(L) + "\n", keep="\n\t"))
    return path


def _worst_section(study: Study, cols: dict) -> list[str]:
    k = study.summary["worst"]
    if k == 0:
        return []
    wm = study.summary["worst_metric"]
    by = study.summary["by"]
    groups = sorted(set(cols[by].tolist())) if by else [None]
    L = [
        f"## Worst runs (not ok first: diverged or stopped by a plug-in's error, the earliest "
        f"first; then largest `{wm}`)",
        "",
    ]
    status = np.asarray(cols["status"])
    for g in groups:
        sel = np.nonzero(np.asarray(cols[by]) == g)[0] if by else np.arange(len(status))
        div = np.asarray(cols["diverged_at"], float)[sel]
        val = np.asarray(cols[wm], float)[sel]
        bad = status[sel] != "ok"
        # not ok first (earliest first), then descending metric (NaN last)
        order = np.lexsort((-np.nan_to_num(val, nan=-np.inf), np.where(bad, div, np.inf), ~bad))
        if by:
            L += [f"### {by} = {g}", ""]
        for j in sel[order[:k]]:
            row = {n: cols[n][j] for n in cols}
            gv = ", ".join(f"{a}={row[a]}" for a in study.axes)
            st = row["status"] + (
                f" at {row['diverged_at']:.3g} s" if row["status"] != "ok" else ""
            )
            L.append(
                f"- point {row['point']} ({gv}), run {row['run']}: {st}, "
                f"{wm} = {_fmt(float(row[wm]))}"
            )
            L.append(f"  `{replay_command(study, row)}`")
        L.append("")
    return L


def draw_figures(study: Study, stats: list[dict], fig_dir: Path) -> list[Path]:
    """One figure per swept axis (success rate and error medians against it, one line per
    combination of the other axes) and a success heat map when two axes remain besides
    ``by``."""
    from ...report.figures import _plt

    plt = _plt()
    fig_dir.mkdir(parents=True, exist_ok=True)
    by = study.summary["by"]
    metrics = study.summary["metrics"]
    paths = []
    for x, xvals in _series(study):
        if x == by or len(xvals) < 2:
            continue
        others = [a for a in study.axes if a != x]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in xvals)
        pos = {
            v if numeric else json.dumps(v): (float(v) if numeric else i)
            for i, v in enumerate(xvals)
        }
        groups: dict = {}
        for r in stats:
            groups.setdefault(tuple(r[a] for a in others), []).append(r)
        if len(groups) > 10:  # too many lines: pool the others, keep `by`
            continue
        fig, axs = plt.subplots(1, 1 + len(metrics), figsize=(4.2 * (1 + len(metrics)), 3.6))
        axs = np.atleast_1d(axs)
        for gi, (key, rs) in enumerate(groups.items()):
            rs = sorted(rs, key=lambda r: xvals.index(r[x]))
            xs = [pos[r[x] if numeric else json.dumps(r[x])] for r in rs]
            label = ", ".join(f"{a.split('.')[-1]}={v}" for a, v in zip(others, key, strict=True))
            color = f"C{gi % 10}"
            rate = [r["rate"] for r in rs]
            lo = [r["rate_ci"][0] for r in rs]
            hi = [r["rate_ci"][1] for r in rs]
            axs[0].plot(xs, rate, "o-", color=color, label=label or None)
            axs[0].fill_between(xs, lo, hi, color=color, alpha=0.2)
            for ax, m in zip(axs[1:], metrics, strict=True):
                med = [r[m][0] for r in rs]
                axs_lo = [r[m][1] for r in rs]
                axs_hi = [r[m][2] for r in rs]
                p10 = [r[m + "_p10_p90"][0] for r in rs]
                p90 = [r[m + "_p10_p90"][1] for r in rs]
                ax.plot(xs, med, "o-", color=color)
                ax.fill_between(xs, axs_lo, axs_hi, color=color, alpha=0.3)
                ax.fill_between(xs, p10, p90, color=color, alpha=0.08)
        axs[0].set_ylim(-0.03, 1.03)
        axs[0].set_ylabel(f"success rate ({study.success_metric} < {study.tolerance:g})")
        axs[0].axhline(study.summary["level"], color="k", lw=0.6, ls=":")
        for ax, m in zip(axs[1:], metrics, strict=True):
            ax.set_ylabel(f"median {m} (status ok)")
            if m.startswith(("rms_pos", "max_pos", "final_pos")):
                ax.set_yscale("log")
                ax.axhline(study.tolerance, color="k", lw=0.6, ls=":")
        for ax in axs:
            ax.set_xlabel(x)
            if not numeric:
                ax.set_xticks(range(len(xvals)), [str(v) for v in xvals])
        if any(others):
            axs[0].legend(loc="best")
        fig.suptitle(
            f"{study.name}: against {x} ({study.seeds} seeds per point; bands: 95% CI, "
            "light: 10-90th percentile)"
        )
        fig.tight_layout()
        name = "sweep_" + re.sub(r"[^A-Za-z0-9]+", "_", x)
        from ...report.figures import _save

        paths += _save(fig, fig_dir, name)
    rest = [a for a in study.axes if a != by]
    if len(rest) == 2:
        paths += _heatmap(plt, study, stats, rest, by, fig_dir)
    return paths


def _heatmap(plt, study, stats, axes2, by, fig_dir):
    from ...report.figures import _save

    ya, xa = sorted(axes2, key=lambda a: len(study.grid[a]))
    groups = study.grid[by] if by else [None]
    fig, axs = plt.subplots(
        1,
        len(groups),
        figsize=(0.55 * len(study.grid[xa]) * len(groups) + 2, 0.5 * len(study.grid[ya]) + 2.2),
        squeeze=False,
    )
    im = None
    for ax, g in zip(axs[0], groups, strict=True):
        M = np.full((len(study.grid[ya]), len(study.grid[xa])), np.nan)
        for r in stats:
            if by is None or r[by] == g:
                M[study.grid[ya].index(r[ya]), study.grid[xa].index(r[xa])] = r["rate"]
        im = ax.imshow(M, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto", origin="lower")
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                ax.text(j, i, _fmt(M[i, j], 2), ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(study.grid[xa])), [str(v) for v in study.grid[xa]])
        ax.set_yticks(range(len(study.grid[ya])), [str(v) for v in study.grid[ya]])
        ax.set_xlabel(xa)
        ax.set_ylabel(ya)
        ax.grid(False)
        ax.set_title(f"{by} = {g}" if by else "")
    fig.colorbar(im, ax=axs[0].tolist(), label="success rate")
    fig.suptitle(
        f"{study.name}: success rate ({study.success_metric} < {study.tolerance:g})", y=1.04
    )
    return _save(fig, fig_dir, "heatmap_success")
