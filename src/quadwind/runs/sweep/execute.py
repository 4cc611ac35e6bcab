"""Running a study on Dask: chunks, their keys, the results directory, resuming.

Chunks are blocks of seeds of one grid point; each runs as one Dask task
(:func:`run_chunk`, one :func:`quadwind.runs.batch.simulate_batch` call on one thread) and
is written as one Parquet file under ``DIR/results/``.  A rerun computes only the chunks
whose file is missing.  Tasks carry their config as plain data and the sources of any
plug-in models, which the worker loads before building the config.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ... import outdir
from ...config import ConfigError
from ...output import write_atomic, write_text_atomic
from ...schema import printable
from ...tables import SWEEP_CHUNK_FILE
from .cluster import close, connect
from .study import MAX_CHUNK, Study, load_study, toml_literal
from .summary import plugin_errors, write_summary


@dataclass(frozen=True)
class Chunk:
    """Runs ``start .. start + n - 1`` of one grid point."""

    point: int
    start: int
    n: int
    key: str

    @property
    def filename(self) -> str:
        return (
            f"p{self.point:05d}-r{self.start:06d}-{self.start + self.n - 1:06d}-{self.key}.parquet"
        )


#: Tasks kept in flight per worker (a bound on the queued work; see :func:`_execute`).
IN_FLIGHT_PER_WORKER = 4


def auto_chunk(seeds: int, n_points: int, workers: int) -> int:
    """Runs per task: ``min(seeds, MAX_CHUNK, max(8, ceil(total / (4 workers))))``.

    About four tasks per worker balance the load (diverged runs finish early) while each
    task still flies at least 8 runs, so scheduling and per-task overhead stay small.
    """
    total = seeds * n_points
    return max(1, min(seeds, MAX_CHUNK, max(8, math.ceil(total / (4 * max(1, workers))))))


def plan_chunks(study: Study, chunk: int) -> list[Chunk]:
    """Every chunk of the study, with its key."""
    out = []
    for p in study.points:
        gv = json.dumps(p.values, sort_keys=True, default=str)
        for start in range(0, study.seeds, chunk):
            n = min(chunk, study.seeds - start)
            key = hashlib.sha256(f"{study.hash}|{gv}|{start}|{n}".encode()).hexdigest()[:16]
            out.append(Chunk(p.index, start, n, key))
    return out


def run_chunk(data: dict, plugins: list, n: int, seed: int, start: int, metrics: tuple) -> dict:
    """One task: runs ``start .. start+n-1`` of the batch ``(config, seed)``, one thread.

    ``data`` is the point's resolved config as plain data and ``plugins`` the sources of the
    plug-in files its models come from (:func:`quadwind.plugins.sources`): a worker process
    loads them first, so plug-in models fly on a cluster too.  Returns plain numpy columns
    (small to ship back to the client).
    """
    from ... import plugins as plugin_mod
    from ...config import from_dict
    from ..batch import simulate_batch

    plugin_mod.install(plugins)
    data = dict(data)
    data.pop("plugins", None)
    cfg = from_dict(data)
    res = simulate_batch(cfg, n, seed, start=start, threads=1)
    m = res.metrics
    out = {"run": m["run"], "run_seed": m["seed"]}
    for k in sorted(cfg.dispersions):
        out[k] = m[k]
    out["status"] = m["status"].astype(str)
    out["reason"] = m["reason"].astype(str)
    for k in metrics:
        out[k] = m[k]
    out["wall_time"] = m["wall_time"]
    return out


def _axis_array(vals: list, n: int):
    import pyarrow as pa

    v = vals[0]
    if all(isinstance(x, bool) for x in vals):
        return pa.array([v] * n, pa.bool_())
    if all(isinstance(x, int | float) and not isinstance(x, bool) for x in vals):
        return pa.array([float(v)] * n, pa.float64())
    if all(isinstance(x, str) for x in vals):
        return pa.array([v] * n, pa.string())
    return pa.array([toml_literal(v)] * n, pa.string())


def chunk_table(study: Study, chunk: Chunk, cols: dict):
    """The Parquet table of one finished chunk: grid values, then the task's columns."""
    import pyarrow as pa

    n = len(cols["run"])
    point = study.points[chunk.point]
    arrays = {"point": pa.array([chunk.point] * n, pa.int32())}
    for a in study.axes:
        arrays[a] = _axis_array([point.values[a]] + study.grid[a], n)
    for k, v in cols.items():
        arrays[k] = pa.array(v)
    return pa.table(arrays)


def _write_atomic(table, path: Path) -> None:
    import pyarrow.parquet as pq

    write_atomic(path, lambda tmp: pq.write_table(table, tmp))


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out: Path
    study: Study
    chunks_total: int
    chunks_skipped: int
    chunks_computed: int
    chunks_failed: int
    runs_computed: int
    wall_time: float
    complete: bool
    chunk_size: int
    summary: Path | None = None
    # runs a plug-in's exception stopped (status "error"), counted with the summary (a
    # complete sweep, summarize=True), and the first of them: "point P, run R: reason"
    errors: int = 0
    first_error: str = ""


# the figures of summary.draw_figures: one per axis, and the heat map
_FIGURE = re.compile(r"^figures/(sweep_[A-Za-z0-9_]+|heatmap_success)\.(png|svg)$")


_SUBDIRS = ("results", "figures")


def _ours(rel: str) -> bool:
    """A file a sweep writes, by its name (chunk files of a killed sweep are not listed)."""
    parts = rel.split("/")
    return (
        (len(parts) == 2 and parts[0] == "results" and bool(SWEEP_CHUNK_FILE.match(parts[1])))
        or rel in ("study.json", "SUMMARY.md")
        or bool(_FIGURE.match(rel))
    )


def _prepare_dir(out: Path, study: Study, force: bool, chunk: int) -> tuple[int, set]:
    """Check and claim ``DIR`` (see :mod:`quadwind.outdir`).

    Returns the chunk size to use (the recorded one if any) and the files in ``DIR`` that
    quadwind did not write.

    A directory quadwind did not write is refused unless ``force``; even then only
    quadwind's own files (chunk files by name, the marker's files) are ever deleted.
    """
    meta = out / "study.json"
    old = {}
    # a study.json is no proof of a sweep's folder (a user's copy of one is as good): only
    # our marker, and each file's recorded hash, are
    out, foreign, mark = outdir.open_dir(out, "sweep", force, ours=_ours, subdirs=_SUBDIRS)
    if meta.exists():
        try:
            old = json.loads(meta.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = {}
        if old.get("hash") == study.hash:
            return int(old["chunk_size"]), foreign
        if not force:
            raise ConfigError(
                f"{out} holds results of another study ({old.get('name', '?')}, hash "
                f"{str(old.get('hash', '?'))[:12]}; this study is {study.hash[:12]}); "
                "use another --out, or --force to discard them"
            )
    elif (out / "results").exists() and any((out / "results").iterdir()) and not force:
        raise ConfigError(f"{out}/results exists without study.json; use --force to discard it")
    if force:  # another study's output goes: the files provably ours, each checked now
        outdir.remove_ours(out, sorted(outdir.survey(out).files))
    (out / "results").mkdir(parents=True, exist_ok=True)
    doc = {
        "name": study.name,
        "hash": study.hash,
        "chunk_size": chunk,
        "source": study.source,
        "n_points": len(study.points),
        "seeds": study.seeds,
        "n_runs": study.n_runs,
        "study": study.canonical,
    }
    write_text_atomic(meta, json.dumps(doc, indent=1, sort_keys=True, default=str))
    return chunk, foreign


def run_sweep(
    study: Study | str,
    out,
    *,
    scheduler: str | None = None,
    workers: int = 0,
    quick: bool = False,
    force: bool = False,
    progress: bool = True,
    summarize: bool = True,
    max_chunks: int | None = None,
    on_chunk=None,
    log=None,
) -> SweepOutcome:
    """Run (or resume) a study; see the module docstring.

    Parameters
    ----------
    study : Study or str
        A loaded study or a study file / built-in id.
    out : path
        Output directory (``results/``, ``study.json``, ``SUMMARY.md``, ``figures/``).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler; default an embedded local cluster.
    workers : int
        Local cluster workers (0 = cores); also sets the automatic chunk size.
    max_chunks : int, optional
        Stop after this many chunks were written (a test hook for an interrupted sweep).
    on_chunk : callable, optional
        Called with the number of chunks written so far after each one (a test hook).
    log : callable, optional
        Where messages go (default: print to stderr).
    """
    t0 = time.perf_counter()
    log = log or (lambda s: print(printable(s, keep="\n"), file=sys.stderr))
    if isinstance(study, str):
        study = load_study(study, quick=quick)
    if workers < 0:
        raise ConfigError(f"--workers {workers}: must be >= 0")
    out = outdir.check_target(out)  # given as is: Path("") would be "."
    n_guess = workers or os.cpu_count() or 1
    chunk = study.chunk or auto_chunk(study.seeds, len(study.points), n_guess)
    # the scheduler first: a bad --scheduler must leave nothing behind
    client = connect(scheduler, workers, log) if scheduler else None
    try:
        chunk, foreign = _prepare_dir(out, study, force, chunk)
    except BaseException:
        if client is not None:
            client[0].close()
        raise
    res_dir = out / "results"
    outdir.clean_stale(res_dir)  # a killed writer's chunks; never a live one's, nor a user's
    chunks = plan_chunks(study, chunk)
    todo = [c for c in chunks if not (res_dir / c.filename).exists()]
    skipped = len(chunks) - len(todo)
    log(
        f"study {study.name} ({study.hash[:12]}): {len(study.points)} grid points x "
        f"{study.seeds} seeds = {study.n_runs} runs in {len(chunks)} chunks of <= {chunk}; "
        f"{skipped} done, {len(todo)} to run"
    )
    computed = failed = runs = 0
    if todo and client is None:
        _compile_ahead(study, todo, workers, log)
    if todo:
        computed, failed, runs = _execute(
            study, todo, res_dir, client, workers, progress, max_chunks, on_chunk, log
        )
    elif client is not None:
        client[0].close()
    complete = all((res_dir / c.filename).exists() for c in chunks)
    outcome = SweepOutcome(
        out=out,
        study=study,
        chunks_total=len(chunks),
        chunks_skipped=skipped,
        chunks_computed=computed,
        chunks_failed=failed,
        runs_computed=runs,
        wall_time=time.perf_counter() - t0,
        complete=complete,
        chunk_size=chunk,
    )
    if complete and summarize:
        table = read_results(out, study, chunk)
        outcome.summary = write_summary(study, out, table)
        outcome.errors, outcome.first_error = plugin_errors(table)
    outdir.finish_dir(out, "sweep", foreign, complete=complete)
    outcome.wall_time = time.perf_counter() - t0
    return outcome


def _compile_ahead(study, todo, workers, log) -> None:
    """Compile the kernels of the points still to fly, side by side, before the local cluster
    starts: its workers met them one chunk at a time, most waiting on the first's compile.
    (A cluster of other machines compiles into their own caches: not from here.)"""
    from ... import plugins as plugin_mod
    from ..precompile import ahead, point_jobs

    needed = {c.point for c in todo}
    points = [(p.index, p.config) for p in study.points if p.index in needed]
    files = sorted({f for _, cfg in points for f in cfg.plugins.files})
    ahead(point_jobs(points, plugin_mod.sources(files)), workers, log)


def _execute(study, todo, res_dir, client, workers, progress, max_chunks, on_chunk, log):
    from distributed import as_completed

    from ... import plugins as plugin_mod
    from ..progress import Progress

    shipped = {p.index: p.config.to_dict() for p in study.points}
    files = sorted({f for p in study.points for f in p.config.plugins.files})
    plugin_sources = plugin_mod.sources(files)
    computed = failed = runs = 0
    futures = []
    # nothing between the cluster's start and the try: a Ctrl-C there would leave it open
    client, cluster = client or connect(None, workers, log)
    bar = Progress(sum(c.n for c in todo), "runs", enabled=progress)
    try:
        by_key = {}

        def submit(c):
            f = client.submit(
                run_chunk,
                shipped[c.point],
                plugin_sources,
                c.n,
                study.seed,
                c.start,
                study.metrics,
                key=f"quadwind-{c.key}",
                pure=False,
            )
            by_key[f.key] = c
            futures.append(f)
            return f

        # a window of tasks in flight, refilled as they finish: the scheduler, the client
        # and the workers hold a bounded amount of work whatever the study's size
        pending = iter(todo)
        n_workers = len(client.scheduler_info().get("workers", {})) or workers or 1
        window = max(8, IN_FLIGHT_PER_WORKER * n_workers)
        ac = as_completed([submit(c) for c in itertools.islice(pending, window)])
        for fut in ac:
            c = by_key.pop(fut.key)
            try:
                cols = fut.result()
            except Exception as exc:  # a chunk that failed on the cluster (e.g. KilledWorker)
                failed += 1
                log(f"\nchunk {c.filename} failed: {type(exc).__name__}: {exc}")
                cols = None
            futures.remove(fut)
            fut.release()  # its result is written: the cluster need not keep it
            if cols is not None:
                _write_atomic(chunk_table(study, c, cols), res_dir / c.filename)
                computed += 1
                runs += c.n
                bar.update(c.n)
                if on_chunk is not None:
                    on_chunk(computed)
                if max_chunks is not None and computed >= max_chunks:
                    break
            nxt = next(pending, None)
            if nxt is not None:
                ac.add(submit(nxt))
    finally:
        bar.close()
        for f in futures:
            f.cancel()
        close(client, cluster)
    if failed:
        log(f"{failed} chunks failed; rerun the same command to compute them")
    return computed, failed, runs


def read_results(out, study: Study | None = None, chunk: int | None = None):
    """All finished chunks of ``DIR/results`` as one ``pyarrow.Table``, sorted by point, run.

    With ``study`` and ``chunk`` only the chunks of that plan are read.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    res_dir = Path(out) / "results"
    if study is not None:
        files = [res_dir / c.filename for c in plan_chunks(study, chunk)]
        files = [f for f in files if f.exists()]
    else:
        files = sorted(res_dir.glob("p*.parquet"))
    if not files:
        raise ConfigError(f"{res_dir}: no results")
    tbl = pa.concat_tables([pq.read_table(f) for f in files])
    return tbl.sort_by([("point", "ascending"), ("run", "ascending")])
