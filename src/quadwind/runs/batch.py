"""Batched Monte-Carlo: N flights in parallel, per-run seeds and dispersions, metrics.

Seeds
    Run ``i`` of a batch with base seed ``S`` uses the child ``SeedSequence(S).spawn(N)[i]``
    (spawn key ``(i,)``, independent of ``N``).  From it come the run's turbulence seed
    (a 63-bit integer: ``quadwind run ... --seed <run_seed>`` replays the run alone) and,
    from a generator seeded with the same child, the run's dispersed parameters.  Run ``i``
    is therefore the same whatever ``N``, the chunking or the thread count.

Dispersions
    ``[dispersions]`` maps ``"section.key"`` to ``{normal = [mean, sd]}``,
    ``{uniform = [low, high]}`` or ``{lognormal = [mu, sigma]}``; a draw for a per-axis gain
    applies to all three axes.  Useful keys: ``vehicle.mass``, ``vehicle.inertia_factor``,
    ``wind.speed_factor``, ``aero.scale``, ``rsmc.delta_p`` ...  A draw outside a
    parameter's valid range is an error for that run only (the run is marked ``invalid``).
    Dispersions change the plant only: before drawing, every unset ``[controller.model]``
    key is fixed to the base config's nominal plant value (:func:`quadwind.sim.freeze_model`),
    so the controller keeps its nominal model of the vehicle.

Parallelism
    Worker threads call the numba kernel, which releases the GIL; each thread reuses one
    log buffer, so memory is bounded by the thread count, not by ``N``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .. import memory
from .. import metrics as metrics_mod
from ..config import Config, ConfigError, with_values
from ..schema import whole_number
from ..sim import (
    Result,
    Status,
    columns,
    compile_kernel,
    freeze_model,
    kernel_args,
    n_log_rows,
    run_kernel,
)

#: The most runs one batch (or one study) may plan: beyond, the per-run results alone
#: (about 400 bytes a run) and the planning time stop being small; split the work.
MAX_RUNS = 1_000_000
# runs handed to the thread pool at a time: bounds the queued work, not the parallelism
_WINDOW = 256


def run_child(root: np.random.SeedSequence, i: int):
    """Child ``i`` of ``root`` and its run seed (a 63-bit integer)."""
    kid = np.random.SeedSequence(root.entropy, spawn_key=(i,), pool_size=root.pool_size)
    return kid, int(kid.generate_state(1, np.uint64)[0] >> np.uint64(1))


def run_seeds(seed: int, n_runs: int, start: int = 0):
    """Children ``start .. start + n_runs - 1`` of ``SeedSequence(seed)`` and their run seeds."""
    root = np.random.SeedSequence(seed)
    pairs = [run_child(root, i) for i in range(start, start + n_runs)]
    return [k for k, _ in pairs], [s for _, s in pairs]


def check_plan(n_runs: int, what: str = "n_runs") -> None:
    """Refuse a plan of more than :data:`MAX_RUNS` runs."""
    if n_runs > MAX_RUNS:
        raise ConfigError(
            f"{what} = {n_runs:,}: more than {MAX_RUNS:,} runs in one batch; split it "
            "(e.g. several batches with different --seed, or a sweep)"
        )


def batch_memory(config: Config, n_runs: int, threads: int, keep_every: int | None) -> int:
    """Bytes a batch needs: one log per thread, the result columns, kept series."""
    from ..sim import n_log_rows

    rows, ncol = n_log_rows(config), len(columns(config))
    need = threads * rows * ncol * 8
    need += n_runs * (len(metrics_mod.NUMERIC_METRICS) + len(config.dispersions) + 8) * 8
    if keep_every is not None:
        need += n_runs * (rows // keep_every + 1) * ncol * 8
    return need


def draw_dispersions(spec: dict, child: np.random.SeedSequence) -> dict:
    """One run's dispersed parameters, drawn in the sorted order of the keys."""
    if not spec:
        return {}
    rng = np.random.Generator(np.random.PCG64(child))
    out = {}
    for key in sorted(spec):
        ((dist, (a, b)),) = spec[key].items()
        if dist == "normal":
            v = rng.normal(a, b)
        elif dist == "uniform":
            v = rng.uniform(a, b)
        else:
            v = rng.lognormal(a, b)
        out[key] = float(v)
    return out


def run_config(base: Config, disp: dict, run_seed: int) -> Config:
    """The config of one batch run: its dispersed values applied and its seed set."""
    return with_values(base, {**disp, "simulation.seed": run_seed})


@dataclass
class BatchResult:
    """Outcome of :func:`simulate_batch`.

    ``metrics`` maps each metric name (see :mod:`quadwind.metrics`) and ``run``, ``seed``,
    ``wall_time`` and every dispersed parameter to an array of length ``n_runs``.
    ``timeseries`` holds one decimated :class:`~quadwind.sim.Result` per run if asked
    (each carries its run's config); nothing else per run is kept, so memory stays bounded.
    ``timing`` splits ``wall_time`` into ``compile_s`` (the flight kernel's compiles and
    cache loads, 0 when it was in memory) and ``flight_s`` (the rest), with ``compile`` as
    :class:`~quadwind.sim.Result`'s.
    """

    metrics: dict
    n_runs: int
    seed: int
    wall_time: float
    timeseries: list | None = None
    timing: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        # the dataclass repr printed every metric's array: one line that says what is here
        counts: dict = {}
        for st in self.metrics.get("status", ()):
            counts[st] = counts.get(st, 0) + 1
        outcome = ", ".join(f"{n} {st}" for st, n in sorted(counts.items())) or "no runs"
        kept = "" if self.timeseries is None else "; .timeseries: the kept series"
        return (
            f"<quadwind.BatchResult {self.n_runs} runs, seed {self.seed}: {outcome}; "
            f"{self.wall_time:.2f} s; .table(): per-run metrics with units{kept}>"
        )

    def table(self):
        """The metrics as a ``pyarrow.Table``, each field with its unit and definition."""
        from ..output import metrics_table

        return metrics_table(self.metrics, {"n_runs": self.n_runs, "seed": self.seed})


def simulate_batch(
    config: Config,
    n_runs: int,
    seed: int | None = None,
    *,
    threads: int = 0,
    keep_timeseries: bool = False,
    keep_every: int = 100,
    start: int = 0,
    progress=None,
    max_memory: int | None = None,
) -> BatchResult:
    """Fly ``n_runs`` flights of ``config`` that differ in seed and dispersions.

    Parameters
    ----------
    config : Config
        Base configuration; its ``[dispersions]`` table says what varies per run.
    n_runs : int
        Number of runs.
    seed : int, optional
        Base seed (default ``config.simulation.seed``).
    threads : int
        Worker threads (0 = all cores).
    keep_timeseries : bool
        Keep each run's time series, decimated by ``keep_every`` rows.  Without it the runs
        skip the Euler-angle columns, which no metric reads (about a tenth of a flight).
    start : int
        Index of the first run (a chunk of a larger batch: runs ``start .. start+n-1``).
    progress : callable, optional
        Called with 1 after each finished run.
    max_memory : int, optional
        Bytes the batch may use (default: most of the memory available); a batch that
        needs more is refused before any flight.

    Returns
    -------
    BatchResult
    """
    if not isinstance(config, Config):
        raise ConfigError(f"simulate_batch() needs a quadwind Config, got {type(config).__name__}")
    # each a whole number, checked here: "2", 2.5 or -1 used to fail inside NumPy's
    # SeedSequence or the thread pool, and int(seed) took 1.5 as 1
    n_runs, threads, keep_every, start = (
        whole_number(name, v)
        for name, v in (
            ("n_runs", n_runs),
            ("threads", threads),
            ("keep_every", keep_every),
            ("start", start),
        )
    )
    if n_runs < 1:
        raise ConfigError(f"n_runs = {n_runs}: must be >= 1")
    if threads < 0:
        raise ConfigError(f"threads = {threads}: must be >= 0 (0 = all cores)")
    if keep_every < 1:
        raise ConfigError(f"keep_every = {keep_every}: must be >= 1")
    logged = n_log_rows(config) - 1  # rows after t = 0
    if keep_timeseries and keep_every > logged:
        # the kept series would be the row of t = 0 alone (and its config's log_every
        # more than the flight's steps, which the config refuses after the flights)
        raise ConfigError(
            f"keep_every = {keep_every}: more than the {logged:,} rows each run logs after "
            f"t = 0 (simulation.duration / dt / log_every); allowed: 1 to {logged}"
        )
    if start < 0:
        raise ConfigError(f"start = {start}: must be >= 0")
    seed = config.simulation.seed if seed is None else whole_number("seed", seed)
    if seed < 0:
        raise ConfigError(f"seed = {seed}: must be >= 0")
    if progress is not None and not callable(progress):
        raise ConfigError(f"progress = {progress!r}: must be a callable (or None)")
    check_plan(n_runs)
    threads = threads or (os.cpu_count() or 1)
    config = freeze_model(config)  # dispersions move the plant, not the controller's model
    ncol = len(columns(config))
    need = batch_memory(
        config, n_runs, min(threads, n_runs), keep_every if keep_timeseries else None
    )
    limit, where = memory.budget(max_memory)
    if limit is not None and need > limit:
        raise ConfigError(
            f"the batch needs {memory.fmt(need)} (logs of {min(threads, n_runs)} threads, "
            f"{n_runs:,} result rows{', kept series' if keep_timeseries else ''}), more than "
            f"{memory.fmt(limit)} ({where}); raise simulation.log_every, use fewer threads "
            "or runs"
        )
    root = np.random.SeedSequence(seed)
    disp_keys = sorted(config.dispersions)
    # the results go straight into their columns: no per-run objects for a big batch
    out: dict = {
        "run": np.arange(start, start + n_runs, dtype=np.int64),
        "seed": np.zeros(n_runs, dtype=np.int64),
    }
    for k in disp_keys:
        out[k] = np.full(n_runs, math.nan)
    out["status"] = np.empty(n_runs, dtype=object)
    out["reason"] = np.empty(n_runs, dtype=object)
    for k in metrics_mod.NUMERIC_METRICS:
        out[k] = np.full(n_runs, math.nan)
    out["wall_time"] = np.zeros(n_runs)
    kept: list = [None] * n_runs if keep_timeseries else None
    local = threading.local()
    # without dispersions the runs differ in their seed alone, which only the noise reads:
    # the kernel's argument bundles are built once (~3 ms a run, ~4 % of a 100-s flight);
    # they are read-only in the kernel, so the threads share them
    shared = None if disp_keys else kernel_args(config, angles=keep_timeseries)

    def store(i, m, disp, wall):
        for k in disp_keys:
            out[k][i] = disp.get(k, math.nan)
        out["status"][i] = m["status"]
        out["reason"][i] = m.get("reason", "")
        for k in metrics_mod.NUMERIC_METRICS:
            out[k][i] = m[k]
        out["wall_time"][i] = wall

    def work(i):
        t0 = time.perf_counter()
        kid, run_seed = run_child(root, start + i)  # drawn when the run starts: lazy plan
        out["seed"][i] = run_seed
        disp = draw_dispersions(config.dispersions, kid)
        try:
            cfg = run_config(config, disp, run_seed)
        except ConfigError as exc:
            # an out-of-range draw spoils this run only; its values are kept to show why
            m = {k: math.nan for k in metrics_mod.NUMERIC_METRICS}
            m["status"] = "invalid"
            m["reason"] = str(exc)
            store(i, m, disp, 0.0)
            return
        nrows = n_log_rows(cfg)
        buf = getattr(local, "buf", None)
        if buf is None or buf.shape[0] < nrows:
            buf = local.buf = np.empty((nrows, ncol))
        # the metrics do not read the Euler angles: a batch that keeps no series skips them
        timing: dict = {}
        data, status = run_kernel(cfg, log=buf, angles=kept is not None, args=shared, timing=timing)
        if timing.get("compile"):  # a dispersed draw that changes the kernel's types
            compiles.append(timing["compile_s"])
        res = Result(data=data, config=cfg, status=status)
        m = metrics_mod.of_result(res)
        m["reason"] = status.reason
        if kept is not None:
            # the kept rows are every keep_every-th logged row: say so in their config
            every = cfg.simulation.log_every * keep_every
            kcfg = with_values(cfg, {"simulation.log_every": every})
            kept[i] = Result(data=data[::keep_every].copy(), config=kcfg, status=status)
        store(i, m, disp, time.perf_counter() - t0)

    def run_and_report(i):
        work(i)
        if progress is not None:
            progress(1)

    t0 = time.perf_counter()
    # compiled before the threads start, its time apart: the other threads' first flights
    # waited for it, and their wait counted as flight time
    first = compile_kernel(config, args=shared)
    compiles = [first["compile_s"]]
    if threads == 1:
        for i in range(n_runs):
            run_and_report(i)
    else:
        with ThreadPoolExecutor(max_workers=threads) as ex:
            # a window of runs at a time: the queue stays small whatever n_runs is
            for lo in range(0, n_runs, _WINDOW * threads):
                list(ex.map(run_and_report, range(lo, min(n_runs, lo + _WINDOW * threads))))
    wall = time.perf_counter() - t0
    spent = float(sum(compiles))
    return BatchResult(
        metrics=out,
        n_runs=n_runs,
        seed=seed,
        wall_time=wall,
        timeseries=kept,
        timing={
            "compile_s": spent,
            "compile": "compiled" if len(compiles) > 1 else first["compile"],
            "flight_s": wall - spent,
        },
    )


def write_batch(out, cfg: Config, res: BatchResult, force: bool = False, command: str = "") -> None:
    """Write a batch into ``out``, atomically: ``runs.parquet`` (units in its schema),
    ``config.toml`` (the resolved base config with its dispersions: ``quadwind batch
    config.toml --runs N --seed S`` flies the same runs), ``meta.json`` and kept series."""
    import numba
    import pyarrow.parquet as pq

    from ..config import dumps_toml
    from ..fingerprint import code_fingerprint
    from ..output import MODEL_FAMILIES, atomic_dir, naming, version, write_run_files
    from ..sim import config_hash

    statuses = [str(s) for s in res.metrics.get("status", [])]
    meta = {
        "quadwind_version": version(),
        "scenario": cfg.scenario.name,
        "seed": res.seed,
        "n_runs": res.n_runs,
        "n_ok": sum(s == "ok" for s in statuses),
        "config_hash": config_hash(cfg),
        "code_fingerprint": code_fingerprint(),
        "models": {f: cfg.selected(f).name for f in MODEL_FAMILIES},
        "dispersions": {k: dict(v) for k, v in cfg.dispersions.items()},
        "wall_time_s": round(res.wall_time, 6),
        "compile_s": round(res.timing.get("compile_s", 0.0), 6),
        "flight_s": round(res.timing.get("flight_s", res.wall_time), 6),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "command": command,
        "rerun": f"quadwind batch config.toml --runs {res.n_runs} --seed {res.seed}",
    }
    with atomic_dir(out, force) as tmp:
        with naming(tmp / "runs.parquet"):  # a full disk names the file
            pq.write_table(res.table(), tmp / "runs.parquet")
        with naming(tmp / "config.toml"):
            (tmp / "config.toml").write_text(dumps_toml(cfg.to_dict()))
        with naming(tmp / "meta.json"):
            (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        if res.timeseries is not None:
            ts = tmp / "timeseries"
            ts.mkdir()
            for i, r in enumerate(res.timeseries):
                if r is not None:
                    d = ts / f"run_{i:06d}"
                    d.mkdir()
                    write_run_files(d, r, command=command)


__all__ = ["BatchResult", "Status", "run_seeds", "simulate_batch", "write_batch"]
