"""Gain tuning with Optuna: ``quadwind tune SCENARIO --controller KIND``.

What is searched
    The gains the controller model declares in its ``tune`` bounds (``gain -> (low, high,
    "log" | "linear")``, a key is a field of the controller's own section; a per-axis gain
    takes one value for all three axes).  ``[tune.space]`` in an objective file narrows
    or replaces them.  Every bound is checked before anything is written: two finite
    numbers with ``0 < low < high`` (Optuna's log scale needs ``low > 0``), each a value
    the gain itself accepts (``max_tilt_deg`` up to 180, a gain's magnitude up to
    1e12).  Nothing else changes: the plant, the wind and the controller's model of the
    vehicle are those of the scenario (:func:`check_only_gains` enforces it).

The objective (lower is better), per flight, averaged over the training seeds
    ``metric + effort_weight * effort_metric`` (default ``rms_pos_after20 + 0.1 *
    power_ratio``: metres plus a tenth of a metre per unit of mean rotor power over hover);
    a diverged flight scores ``diverged * (2 - t_div / duration)``, worse the earlier it
    diverged, so the sampler can tell a near miss from a crash.  A ``simulation.duration``
    shorter than either metric's window start (20 s for ``*_after20``) is refused
    (:func:`check_duration`): the metric would be NaN and every trial a crash.

Seeds
    Training flights are runs ``0 .. K-1`` of the batch seeded with ``--seed`` (exactly
    what ``quadwind batch best.toml --runs K --seed S`` flies); the held-out score uses
    runs ``HELDOUT_START ..``, disjoint from them, for the best and the default gains.

Resuming
    The study lives in Optuna's SQLite storage ``DIR/optuna.db``; ``--resume`` continues
    it up to ``--trials`` finished trials.  A trial cut off by a kill is marked failed and
    its point is flown again first; finished trials are never flown again.  The sampler
    state is not stored: a resumed study's sampler is seeded by ``--seed`` and the number
    of trials so far, so it proposes other points than an uninterrupted one would, and not
    the first session's again (each finished trial's score is exact either way).
    One tune at a time works in a folder (an ``flock`` on the folder, released when the
    process ends): a second one, resumed or new, is refused; it marked the first's running
    trial failed, and the first died at its next ``tell``.  A ``tune.json`` or ``optuna.db``
    that cannot be read as this tune's is refused in one line naming it, as is an
    ``optuna.db`` holding a gain or score no tune stores (an infinite gain, a score as
    text), and a missing ``optuna.db`` when ``tune.json`` records finished trials.
    ``optuna.db`` is made under another name and renamed once its study exists, so a
    database cut off while it was made (a full disk, a kill) is never taken for a study; a
    write that fails later (a full disk) is one line naming the file, and the finished
    trials stay (SQLite's transactions).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import Config, ConfigError, dumps_toml, with_values
from ..metrics import METRIC_COLUMNS, window_start
from ..optional import require
from ..schema import FlightStopped, printable, read_text
from ..sim import Status
from .batch import MAX_RUNS, simulate_batch

HELDOUT_START = 1_000_000  # the held-out runs follow every training run (at most MAX_RUNS)
#: Most trials of one study: the TPE sampler's cost per trial grows with the trials before it.
MAX_TRIALS = 100_000
STUDY = "quadwind-tune"
DB = "optuna.db"
SAMPLERS = ("tpe", "random")


@dataclass(frozen=True)
class Objective:
    """What a trial minimises (see the module docstring)."""

    metric: str = "rms_pos_after20"
    effort_metric: str = "power_ratio"
    effort_weight: float = 0.1
    diverged: float = 1000.0

    def __post_init__(self):
        for key in ("metric", "effort_metric"):
            v = getattr(self, key)
            if v not in METRIC_COLUMNS or v == "status":
                raise ConfigError(
                    f"objective.{key} = {v!r}: allowed: a numeric metric of docs/metrics.md "
                    f"({', '.join(m for m in METRIC_COLUMNS if m != 'status')})"
                )
        for key in ("effort_weight", "diverged"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"objective.{key} = {v!r}: allowed: a finite number >= 0")

    def score(self, m: dict, duration: float) -> float:
        """One flight's score from its metrics."""
        if m["status"] != "ok":
            t = m["diverged_at"] if math.isfinite(m["diverged_at"]) else 0.0
            return self.diverged * (2.0 - min(t / duration, 1.0))
        v = m[self.metric] + self.effort_weight * m[self.effort_metric]
        # an ok flight whose window is empty (too short a run) is no better than a crash
        return v if math.isfinite(v) else self.diverged


@dataclass(frozen=True)
class TuneSpec:
    """Everything that defines a tuning study; ``--resume`` must match it."""

    scenario: str
    controller: str
    trials: int = 40
    seeds: int = 4
    heldout: int = 8
    seed: int = 0
    sampler: str = "tpe"
    sets: tuple = ()
    objective: Objective = field(default_factory=Objective)
    space: dict = field(default_factory=dict)  # gain -> (low, high, "log" | "linear")

    def __post_init__(self):
        # the upper bounds before anything is written: --seeds 99999999 used to be refused
        # by the first batch, after optuna.db and tune.json were (and --resume then failed)
        for key, low, high, what in (
            ("trials", 1, MAX_TRIALS, ""),
            ("seeds", 1, MAX_RUNS, " (flights per trial)"),
            ("heldout", 0, MAX_RUNS, " (flights of the held-out check)"),
            ("seed", 0, None, ""),
        ):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise ConfigError(f"tune --{key} {v!r}: allowed: an integer >= {low}")
            if high is not None and v > high:
                raise ConfigError(
                    f"tune --{key} {v}: allowed: an integer from {low} to {high:,}{what}"
                )
        if self.sampler not in SAMPLERS:
            raise ConfigError(f"tune sampler = {self.sampler!r}: allowed: {', '.join(SAMPLERS)}")

    def to_json(self) -> dict:
        d = {k: getattr(self, k) for k in ("scenario", "controller", "trials", "seeds")}
        d.update(heldout=self.heldout, seed=self.seed, sampler=self.sampler, sets=list(self.sets))
        d["objective"] = dict(self.objective.__dict__)
        d["space"] = {k: list(v) for k, v in self.space.items()}
        return d


def read_objective(path) -> tuple[Objective, dict]:
    """``[objective]`` and ``[tune.space]`` of a TOML file."""
    import tomllib

    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"--objective {p}: is a directory, not a TOML file")
    try:
        # read_text: a file that is not UTF-8 was a UnicodeDecodeError traceback (exit 1)
        data = tomllib.loads(read_text(p, f"--objective {p}"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"--objective {p}: {exc}") from None
    unknown = set(data) - {"objective", "tune"}
    if unknown:
        raise ConfigError(
            f"--objective {p}: unknown table(s) {sorted(unknown)}; allowed: objective, tune"
        )
    obj = data.get("objective", {})
    bad = set(obj) - set(Objective.__dataclass_fields__)
    if bad:
        raise ConfigError(
            f"objective.{sorted(bad)[0]}: unknown key; allowed: "
            f"{', '.join(Objective.__dataclass_fields__)}"
        )
    space = data.get("tune", {}).get("space", {})
    for k, v in space.items():
        if not isinstance(v, list):  # tuple(5) was a TypeError, tuple("ab") two bounds
            raise ConfigError(
                f"tune.space.{k} = {v!r}: allowed: [low, high, 'log' | 'linear'] with low and "
                "high finite numbers"
            )
    space = {k: tuple(v) for k, v in space.items()}
    return Objective(**obj), space


def search_space(cfg: Config, override: dict) -> dict:
    """The gains to search and their bounds: the model's, narrowed by ``override``."""
    spec = cfg.selected("controller")
    section = cfg.models.get(spec.table)
    space = dict(spec.tune)
    for k, v in override.items():
        if section is None or k not in section.__dataclass_fields__:
            allowed = ", ".join(section.__dataclass_fields__) if section is not None else "none"
            raise ConfigError(f"tune.space.{k}: not a gain of [{spec.table}]; allowed: {allowed}")
        space[k] = v
    if not space:
        raise ConfigError(
            f"controller {spec.name!r} declares no gains to tune (its model's 'tune' bounds); "
            "give them in [tune.space] of --objective"
        )
    out = {}
    for k, v in space.items():
        out[f"{spec.table}.{k}"] = _bounds(cfg, spec.table, k, v)
    return out


def _bounds(cfg: Config, table: str, key: str, v) -> tuple[float, float, str]:
    """``(low, high, scale)`` of gain ``key``, each a value the gain accepts; else one line.

    Checked before anything is written: a bound the gain refuses failed in the trial's
    config, after optuna.db and tune.json were written.
    """
    shown = f"tune.space.{key} = {list(v)!r}"
    nums = len(v) == 3 and all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in v[:2]
    )
    try:
        lo, hi = (float(v[0]), float(v[1])) if nums else (math.nan, math.nan)
    except OverflowError:  # an integer of 400 digits
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and v[2] in ("log", "linear")):
        raise ConfigError(
            f"{shown}: allowed: [low, high, 'log' | 'linear'] with low and high finite numbers"
        )
    if not lo < hi:
        raise ConfigError(f"{shown}: low must be below high")
    if lo <= 0:
        why = "a log-scale bound must be > 0" if v[2] == "log" else "low must be > 0"
        raise ConfigError(f"{shown}: {why}; allowed: 0 < low < high")
    for x in (lo, hi):
        try:
            with_values(cfg, {f"{table}.{key}": x})
        except ConfigError as exc:  # the gain's own range: the trial's config refused it
            raise ConfigError(f"{shown}: {exc}") from None
    return lo, hi, v[2]


def check_duration(cfg: Config, objective: Objective) -> None:
    """Refuse flights too short for the objective's metrics.

    Their window would be empty: every trial would score NaN, i.e. the ``diverged``
    penalty, and the search would learn nothing.
    """
    dur = cfg.simulation.duration
    for key in ("metric", "effort_metric"):
        name = getattr(objective, key)
        start = window_start(name)
        if start is not None and dur < start:
            raise ConfigError(
                f"simulation.duration = {dur:g}: objective.{key} {name} is measured over "
                f"t >= {start:g} s; allowed: >= {start:g} s (or another objective.{key})"
            )


def default_point(cfg: Config, space: dict) -> dict:
    """The config's own gains as a point of ``space`` (a per-axis gain: its axes' mean)."""
    point = {}
    for key, (lo, hi, _) in space.items():
        table, name = key.split(".", 1)
        v = getattr(cfg.models[table], name)
        v = sum(v) / len(v) if isinstance(v, tuple) else float(v)
        point[name] = min(max(float(v), lo), hi)
    return point


def check_only_gains(base: Config, tuned: Config, table: str) -> None:
    """Refuse a tuned config that differs from its base outside the controller's section."""
    a, b = base.to_dict(), tuned.to_dict()
    for key in set(a) | set(b):
        if key != table and a.get(key) != b.get(key):
            raise ConfigError(f"tuning changed [{key}]: only [{table}] may change")


def evaluate(cfg: Config, spec: TuneSpec, start: int, n: int, threads: int = 0):
    """Mean score and per-flight metrics of ``n`` flights of ``cfg`` from run ``start``."""
    res = simulate_batch(cfg, n, seed=spec.seed, start=start, threads=threads)
    m = res.metrics
    dur = cfg.simulation.duration
    rows = [{k: m[k][i] for k in m} for i in range(n)]
    # a plug-in that raised is the user's code to fix, not gains to score: scored as a
    # divergence, every trial of a raising plug-in came out "best of N trials", exit 0
    for r in rows:
        if r["status"] == "error":
            status = Status(r["status"], r["diverged_at"], r["reason"])
            raise FlightStopped(f"tune: run {r['run']} {status}")
    scores = [spec.objective.score(r, dur) for r in rows]
    return sum(scores) / n, rows, scores


def _storage(out: Path):
    optuna = require("optuna", "tune")
    return optuna.storages.RDBStorage(f"sqlite:///{out / DB}")


def _first_line(exc: BaseException) -> str:
    # sqlalchemy's messages carry the SQL and a link after the first line
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip()
    return text.splitlines()[0] if text else type(orig).__name__


def _create_storage(out: Path) -> None:
    """Make ``out/optuna.db`` with its (empty) study, under another name first.

    A database cut off while it was made (a full disk: an ``OperationalError`` with its SQL)
    was left as optuna.db, for a resume to trust.
    """
    optuna = require("optuna", "tune")
    part = out / (DB + ".part")
    for f in (part, out / (DB + ".part-journal")):  # a kill's leftovers: quadwind's names
        f.unlink(missing_ok=True)
    try:
        storage = optuna.storages.RDBStorage(f"sqlite:///{part}")
        optuna.create_study(study_name=STUDY, storage=storage)
        storage.engine.dispose()
    except Exception as exc:  # noqa: BLE001 (sqlalchemy's, optuna's: the file is why)
        for f in (part, out / (DB + ".part-journal")):
            f.unlink(missing_ok=True)
        raise _write_error(out / DB, exc) from None
    os.replace(part, out / DB)


def _write_error(db: Path, exc: BaseException) -> OSError:
    why = _first_line(exc)
    code = errno.ENOSPC if "full" in why else errno.EIO
    return OSError(code, f"cannot write the tuning study ({why})", str(db))


def _open_study(out: Path, sampler):
    """The study of ``out/optuna.db`` (made first if there is none); a bad file is one line."""
    optuna = require("optuna", "tune")
    db = out / DB
    if not db.exists():
        _create_storage(out)
    try:
        return optuna.load_study(study_name=STUDY, storage=_storage(out), sampler=sampler)
    except Exception as exc:  # noqa: BLE001 (a file that is no study: its reason is said)
        raise ConfigError(
            f"{db}: not a readable tuning study ({_first_line(exc)}); tune into a new --out "
            "folder, or delete the folder's optuna.db and tune.json to start again"
        ) from None


def _real(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and not math.isnan(v)


def _check_trials(study, db: Path) -> None:
    """Refuse a study holding a gain or score no tune stores (an edit of the database).

    Optuna samples from every trial's gains and ranks every score: an infinite gain was a
    ``ValueError`` deep in its sampler, a score stored as text a ``TypeError`` in ``<``.
    """
    redo = "tune into a new --out folder, or delete the folder's optuna.db and tune.json"
    try:
        trials = study.get_trials(deepcopy=False)
    except Exception as exc:  # noqa: BLE001 (a value Optuna cannot decode: its reason is said)
        why = _first_line(exc)
        raise ConfigError(f"{db}: not a readable tuning study ({why}); {redo}") from None
    for t in trials:
        for name, v in t.params.items():
            low = getattr(t.distributions.get(name), "low", -math.inf)
            high = getattr(t.distributions.get(name), "high", math.inf)
            if not (_real(v) and math.isfinite(v) and low <= v <= high):
                raise ConfigError(
                    f"{db}: trial {t.number}'s {name} = {v!r}: not a number within its "
                    f"bounds [{low:g}, {high:g}]; {redo}"
                )
        for v in t.values or ():
            if not _real(v):
                raise ConfigError(f"{db}: trial {t.number}'s score = {v!r}: not a number; {redo}")


def _refuse_lost_trials(meta: dict, db: Path) -> None:
    """Refuse a resume whose ``tune.json`` records trials when ``optuna.db`` is gone.

    Without the database the resume would start a new study and replace ``best.toml``,
    ``trials.csv`` and ``history.png`` of the finished trials with those of the new few.
    A tune cut off before its database was made (``tune.json`` is written first) has no
    trial to lose, and starts again.
    """
    n = meta.get("n_trials")
    if (isinstance(n, int) and n > 0) or meta.get("status") == "done":
        many = f"{n} finished trials" if isinstance(n, int) else "its finished trials"
        raise ConfigError(
            f"{db}: missing, and tune.json records {many}; put the database back to "
            "resume, or tune into a new --out folder"
        )


def _recover(study, optuna) -> int:
    """Mark trials cut off by a kill as failed and queue their points again."""
    n = 0
    for tr in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study._storage.set_trial_state_values(tr._trial_id, optuna.trial.TrialState.FAIL)
        study.enqueue_trial(tr.params, skip_if_exists=False)
        n += 1
    return n


def run_study(base: Config, spec: TuneSpec, out: Path, progress=None, threads: int = 0):
    """Run (or continue) the study in ``out``; returns the Optuna study."""
    optuna = require("optuna", "tune")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = search_space(base, spec.space)

    def sampler(seed):
        if spec.sampler == "tpe":
            return optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, spec.trials))
        return optuna.samplers.RandomSampler(seed=seed)

    study = _open_study(out, sampler(spec.seed))
    if study.trials:
        # resumed: a sampler seeded as the first session's proposed that session's points
        # again (trial 3 flew trial 1's gains to the last digit); one seeded by the seed and
        # the trials so far goes on elsewhere, and the same resume proposes the same points
        seed = np.random.SeedSequence([spec.seed, len(study.trials)]).generate_state(1)[0]
        study.sampler = sampler(int(seed))
    _recover(study, optuna)
    table = base.selected("controller").table
    if not study.trials:
        # the first trial flies the scenario's own gains, so the best is never worse on the
        # training seeds than not tuning at all
        study.enqueue_trial(default_point(base, space))
    done = len(study.get_trials(states=(optuna.trial.TrialState.COMPLETE,)))
    if progress is not None:
        progress.update(done)
    while done < spec.trials:
        trial = study.ask()
        values = {}
        for key, (lo, hi, scale) in space.items():
            values[key] = trial.suggest_float(key.split(".", 1)[1], lo, hi, log=scale == "log")
        cfg = with_values(base, values)
        check_only_gains(base, cfg, table)
        score, rows, scores = evaluate(cfg, spec, 0, spec.seeds, threads)
        trial.set_user_attr("scores", scores)
        trial.set_user_attr("n_diverged", sum(r["status"] != "ok" for r in rows))
        trial.set_user_attr("rms_pos_after20", [float(r["rms_pos_after20"]) for r in rows])
        study.tell(trial, score)
        done += 1
        if progress is not None:
            progress.update(1)
    return study


def best_config(base: Config, study) -> Config:
    """``base`` with the best trial's gains."""
    table = base.selected("controller").table
    return with_values(base, {f"{table}.{k}": v for k, v in study.best_trial.params.items()})


def write_history(study, path: Path) -> Path:
    """The optimisation history: each trial's score and the best so far (log scale)."""
    from ..report.figures import _plt

    plt = _plt()
    trials = [t for t in study.trials if t.value is not None]
    xs = [t.number for t in trials]
    ys = [t.value for t in trials]
    best, run = [], math.inf
    for y in ys:
        run = min(run, y)
        best.append(run)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(xs, ys, "o", ms=4, color="0.55", label="trial (mean over training seeds)")
    ax.step(xs, best, where="post", color="C3", lw=1.6, label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (lower is better)")
    ax.legend(loc="upper right")
    ax.set_title(f"{study.study_name}: {len(xs)} trials")
    fig.tight_layout()
    from ..outdir import write_atomic

    try:  # under a temporary name: a full disk leaves no truncated history.png
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    finally:
        plt.close(fig)
    return path


def summarize(base: Config, spec: TuneSpec, study, threads: int = 0) -> dict:
    """Held-out scores of the best and the default gains, and the best gains."""
    best = best_config(base, study)
    out = {
        "best_trial": study.best_trial.number,
        "best_params": dict(study.best_trial.params),
        "train_score": study.best_value,
        "n_trials": len([t for t in study.trials if t.value is not None]),
    }
    if spec.heldout:
        for label, cfg in (("best", best), ("default", base)):
            score, rows, _ = evaluate(cfg, spec, HELDOUT_START, spec.heldout, threads)
            rms = [r["rms_pos_after20"] for r in rows if r["status"] == "ok"]
            out[f"heldout_{label}"] = {
                "score": score,
                "n_ok": len(rms),
                "n": spec.heldout,
                "median_rms_pos_after20": sorted(rms)[len(rms) // 2] if rms else math.nan,
            }
    return out


def best_toml(best: Config, spec: TuneSpec, summary: dict, command: str) -> str:
    """The best trial's full resolved config, with how it was found in its header."""
    gains = ", ".join(f"{k} = {v:.6g}" for k, v in summary["best_params"].items())
    head = [
        f"# quadwind tune: best of {summary['n_trials']} trials (trial {summary['best_trial']})",
        # one comment line: a newline in an argument would end it (TOML allows no control
        # character in a comment but a tab)
        f"# {printable(command)}" if command else "# (from the Python API)",
        f"# gains: {gains}",
        f"# training score {summary['train_score']:.6g} over runs 0..{spec.seeds - 1} of seed "
        f"{spec.seed}: quadwind batch best.toml --runs {spec.seeds} --seed {spec.seed}",
        '# fly it, or use it as a base: base = "path/to/best.toml"',
        "",
    ]
    return "\n".join(head) + dumps_toml(best.to_dict())


def tune(base: Config, spec: TuneSpec, out, resume: bool = False, progress=None, command=""):
    """Tune, write ``DIR/{optuna.db, best.toml, tune.json, trials.csv, history.png}``.

    ``out`` must be new (or empty), or with ``resume`` a folder this function made with
    the same :class:`TuneSpec`.
    """
    from .. import outdir

    # a file, '', a read-only place, the working directory: refused as for every --out
    out = outdir.check_target(out)
    marker = out / "tune.json"
    if resume and not marker.is_file():
        raise ConfigError(f"--resume: {out} holds no tuning study (no tune.json); start one")
    if not resume and out.is_dir() and any(out.iterdir()):
        raise ConfigError(
            f"--out {out}: exists and is not empty; give a new folder, or --resume to continue"
        )
    search_space(base, spec.space)  # refuse a bad space before anything is written
    check_duration(base, spec.objective)
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out):
        return _tune(base, spec, out, resume, progress, command)


def _tune(base: Config, spec: TuneSpec, out: Path, resume: bool, progress, command: str):
    from .. import outdir
    from ..output import write_text_atomic

    marker = out / "tune.json"
    if resume:
        meta = _read_marker(marker)
        old = meta["spec"]
        new = spec.to_json()
        # more (or fewer) trials is what resuming is for; anything else is another study
        diff = sorted(k for k in new if k != "trials" and old.get(k) != new[k])
        if diff:

            def short(v):
                text = repr(v)
                return text if len(text) <= 60 else text[:57] + "..."

            was = "; ".join(f"{k} {short(old.get(k))}, now {short(new[k])}" for k in diff)
            raise ConfigError(f"--resume: {out} was tuned with other settings ({was})")
        if (out / DB).exists():
            # a corrupt database: refused before tune.json changes and before any trial
            _check_trials(_open_study(out, None), out / DB)
        else:
            _refuse_lost_trials(meta, out / DB)
        _refuse_foreign_outputs(out)
        meta.update(spec=spec.to_json(), status="running")
        write_text_atomic(marker, json.dumps(meta, indent=1, default=float) + "\n")
        outdir.add_files(out, ["tune.json"])
    else:
        if any(out.iterdir()):  # a tune that started here since the check above
            raise ConfigError(
                f"--out {out}: exists and is not empty; give a new folder, or --resume to continue"
            )
        write_text_atomic(marker, json.dumps({"spec": spec.to_json(), "status": "running"}) + "\n")
        outdir.write_marker(out, "tune", files={})
        outdir.add_files(out, ["tune.json"])
    t0 = time.perf_counter()
    optuna = require("optuna", "tune")
    sqlalchemy = require("sqlalchemy", "tune")
    try:
        study = run_study(base, spec, out, progress, threads=0)
    except (sqlalchemy.exc.OperationalError, optuna.exceptions.StorageInternalError) as exc:
        # a full disk: an OperationalError with its SQL, or optuna's wrapper of one at a
        # commit ("... e.g. exceeding max length"); the trials finished so far are kept
        raise _write_error(out / DB, exc.__cause__ or exc) from None
    summary = summarize(base, spec, study)
    best = best_config(base, study)
    check_only_gains(base, best, base.selected("controller").table)
    write_text_atomic(out / "best.toml", best_toml(best, spec, summary, command))
    _write_trials(study, out / "trials.csv")
    write_history(study, out / "history.png")
    summary["wall_time"] = time.perf_counter() - t0
    meta = {"spec": spec.to_json(), "status": "done", **summary}
    write_text_atomic(marker, json.dumps(meta, indent=1, default=float) + "\n")
    outdir.add_files(out, [n for n in _OUTPUTS if (out / n).is_file()])
    return summary


#: the files a tune writes and a resume replaces (optuna.db it only adds to, through Optuna)
_OUTPUTS = ("tune.json", "best.toml", "trials.csv", "history.png")


def _refuse_foreign_outputs(out: Path) -> None:
    """Refuse a resume that would replace a file of ``out`` that this tune did not write.

    A file is the tune's if the folder's marker records it with the size and hash it has
    (:mod:`quadwind.outdir`); a folder without a marker (an older quadwind's) proves none.
    """
    from .. import outdir

    present = [n for n in _OUTPUTS[1:] if (out / n).exists() or (out / n).is_symlink()]
    if outdir.marker_data(out) is None:
        foreign = present
    else:
        foreign = [n for n in present if n in set(outdir.survey(out).foreign)]
    if foreign:
        raise ConfigError(
            f"--resume: {out / foreign[0]} was not written by this tune, or changed since "
            f"(of {', '.join(foreign)}); move it away to resume, or tune into a new folder"
        )


@contextlib.contextmanager
def _locked(out: Path):
    """Hold an exclusive ``flock`` on folder ``out``; refuse if another tune holds it.

    On the folder itself, as :func:`quadwind.outdir.claim` does, not a file in it: nothing
    is left behind, and ``tune.json`` is replaced (a new inode) at every write.  A folder
    made for this call and held by another tune is that tune's, and stays.
    """
    fd = os.open(out, os.O_RDONLY)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not on POSIX: as outdir.claim, no lock
            pass
        except BlockingIOError:
            raise ConfigError(
                f"--out {out}: another quadwind tune is running in it (one at a time in a "
                "folder); wait for it to end, or stop it, then --resume"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock


def _read_marker(marker: Path) -> dict:
    """``tune.json`` of a tune to resume; one that is not this tune's is one line naming it."""
    text = read_text(marker)  # not UTF-8: one line
    try:
        meta = json.loads(text)
    except ValueError as exc:
        meta = exc
    if not isinstance(meta, dict) or not isinstance(meta.get("spec"), dict):
        why = f"not JSON: {meta}" if isinstance(meta, Exception) else "no tune's record in it"
        raise ConfigError(
            f"{marker}: not a tune's record ({why}); --resume needs the tune.json that tune "
            "wrote (tune into a new --out folder to start again)"
        )
    return meta


def _write_trials(study, path: Path) -> None:
    from ..output import write_text_atomic

    names = sorted({k for t in study.trials for k in t.params})
    lines = [",".join(["trial", "state", "value", "n_diverged", *names])]
    for t in study.trials:
        vals = [str(t.params.get(k, "")) for k in names]
        value = "" if t.value is None else repr(t.value)
        nd = str(t.user_attrs.get("n_diverged", ""))
        lines.append(",".join([str(t.number), t.state.name, value, nd, *vals]))
    write_text_atomic(path, "\n".join(lines) + "\n")
