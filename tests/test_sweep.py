"""Sweeps on real Dask clusters (loopback): replay, resume, lost workers, bad study files."""

from __future__ import annotations

import contextlib
import math
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import distributed  # noqa: E402, F401  (a test dependency: fail, do not skip, without it)
import numpy as np
import pytest

import quadwind  # noqa: E402
from quadwind import cli  # noqa: E402
from quadwind import metrics as metrics_mod  # noqa: E402
from quadwind.cli import commands  # noqa: E402
from quadwind.config import ConfigError  # noqa: E402
from quadwind.runs import sweep  # noqa: E402
from quadwind.runs.batch import run_seeds, simulate_batch  # noqa: E402

SMALL = """
[study]
name = "small"
base = "paper-s1"
seeds = 3
seed = 5
chunk = 2
tolerance = 1.0
success_metric = "final_pos_err"
metrics = ["final_pos_err", "peak_rotor", "power_ratio", "t_enter", "max_D_x"]

[study.set]
"simulation.duration" = 5.0
"wind.direction_deg" = 0.0

[grid]
wind.speed = [4.0, 12.0]
controller.kind = ["rsmc", "pd"]

[random]
vehicle.mass = {normal = [135.0, 5.0]}
"""


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def _cols(table) -> dict:
    return {n: table[n].to_numpy(zero_copy_only=False) for n in table.column_names}


def _same(a, b) -> bool:
    """Bit-identical floats (NaN equal to NaN), or equal strings."""
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    a, b = float(a), float(b)
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    src = _write(d / "small.toml", SMALL)
    out = d / "full"
    res = sweep.run_sweep(src, out, workers=2, progress=False, log=lambda s: None)
    return src, out, res


def test_small_sweep_equals_runs_one_by_one(small_sweep):
    src, out, res = small_sweep
    study = res.study
    assert res.complete and res.chunks_total == 4 * 2 and res.chunks_computed == 8
    cols = _cols(sweep.read_results(out))
    # every (grid point, run) exactly once
    pairs = sorted(zip(cols["point"].tolist(), cols["run"].tolist(), strict=True))
    assert pairs == [(p, r) for p in range(4) for r in range(3)]
    # run seeds are the batch's (the same at every grid point) and the mass is dispersed
    _, seeds = run_seeds(5, 3)
    assert [int(s) for s in cols["run_seed"]] == [seeds[r] for r in cols["run"]]
    assert len(set(np.round(cols["vehicle.mass"], 9))) == 3
    # each run replayed alone through the config loader + simulate + metrics: identical
    for j in range(len(pairs)):
        row = {n: cols[n][j] for n in cols}
        p = study.points[int(row["point"])]
        assert row["wind.speed"] == p.values["wind.speed"]
        assert row["controller.kind"] == p.values["controller.kind"]
        cfg = quadwind.load(study.base, sweep.replay_sets(study, row))
        m = metrics_mod.of_result(quadwind.simulate(cfg))
        assert m["status"] == row["status"]
        for k in study.metrics:
            assert _same(m[k], row[k]), (j, k, m[k], row[k])
    # the printed replay command parses to the same config as the replay sets
    row = {n: cols[n][5] for n in cols}
    argv = shlex.split(sweep.replay_command(study, row))
    assert argv[:3] == ["quadwind", "run", "paper-s1"]
    args = cli.build_parser().parse_args(argv[1:])
    assert commands.load_config(args) == quadwind.load(study.base, sweep.replay_sets(study, row))
    summary = (out / "SUMMARY.md").read_text()
    assert "quadwind run paper-s1 --seed" in summary
    assert (out / "figures" / "heatmap_success.png").exists() is False  # one axis besides `by`
    assert (out / "figures" / "sweep_wind_speed.png").exists()


def test_interrupted_sweep_resumes_only_missing_chunks(small_sweep, tmp_path):
    src, full_out, full = small_sweep
    out = tmp_path / "resumed"
    first = sweep.run_sweep(src, out, workers=2, progress=False, max_chunks=3, log=lambda s: None)
    assert first.chunks_computed == 3 and not first.complete
    assert not (out / "SUMMARY.md").exists()
    assert len(list((out / "results").glob("*.parquet"))) == 3
    second = sweep.run_sweep(src, out, workers=1, progress=False, log=lambda s: None)
    assert second.chunks_skipped == 3
    assert second.chunks_computed == full.chunks_total - 3
    assert second.complete and (out / "SUMMARY.md").exists()
    a = _cols(sweep.read_results(out))
    b = _cols(sweep.read_results(full_out))
    for k in a:
        if k != "wall_time":
            assert all(_same(x, y) for x, y in zip(a[k], b[k], strict=True)), k
    # a third run (through the CLI) finds nothing to do and rewrites the summary
    (out / "SUMMARY.md").unlink()
    rc = cli.main(["sweep", src, "--out", str(out), "--no-progress"])
    assert rc == 0 and (out / "SUMMARY.md").exists()


def test_changed_study_is_refused_without_force(small_sweep, tmp_path):
    src, out, _ = small_sweep
    other = _write(tmp_path / "other.toml", SMALL.replace("seeds = 3", "seeds = 4"))
    before = sorted(p.name for p in (out / "results").iterdir())
    with pytest.raises(ConfigError, match="another study"):
        sweep.run_sweep(other, out, progress=False, log=lambda s: None)
    assert sorted(p.name for p in (out / "results").iterdir()) == before
    # the keys of the two studies differ even for the same grid point and seeds
    s1, s2 = sweep.load_study(src), sweep.load_study(other)
    assert s1.hash != s2.hash
    assert {c.key for c in sweep.plan_chunks(s1, 2)}.isdisjoint(
        c.key for c in sweep.plan_chunks(s2, 2)
    )


def _start_long_sweep(tmp_path, workers: int) -> subprocess.Popen:
    """``quadwind sweep`` of a study long enough to be running when a Ctrl-C comes."""
    src = _write(
        tmp_path / "long.toml",
        SMALL.replace("seeds = 3", "seeds = 3000")
        .replace('controller.kind = ["rsmc", "pd"]', 'controller.kind = ["pd"]')
        .replace('"simulation.duration" = 5.0', '"simulation.duration" = 2.0'),
    )
    argv = ["sweep", src, "--out", str(tmp_path / "out"), "--workers", str(workers)]
    return subprocess.Popen(
        [sys.executable, "-m", "quadwind", *argv, "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's job has
        # a terminal's process gets SIGINT; one started in the background of a shell script
        # (as this test may be) ignores it from birth, and then so does the sweep, rightly
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def test_quadwind_read_reads_a_sweeps_results_with_their_units(small_sweep, tmp_path):
    # the README's "any table quadwind wrote": a sweep's folder was "no table here"
    _, out, _ = small_sweep
    want = sweep.read_results(out).to_pandas()
    for d in (out, out / "results"):
        df = quadwind.read(d)
        assert df[["point", "run"]].values.tolist() == want[["point", "run"]].values.tolist()
        assert df["final_pos_err"].equals(want["final_pos_err"])
        assert df.attrs["units"]["final_pos_err"] == "m" == quadwind.units(d)["final_pos_err"]
    # only chunk files are chunks: a user's pressure.parquet beside them was a traceback
    import pyarrow as pa
    import pyarrow.parquet as pq

    copy = tmp_path / "copy"
    shutil.copytree(out / "results", copy / "results")
    pq.write_table(pa.table({"x": [1.0]}), copy / "results" / "pressure.parquet")
    assert (
        quadwind.read(copy)[["point", "run"]].values.tolist()
        == want[["point", "run"]].values.tolist()
    )
    (copy / "other").mkdir()
    pq.write_table(pa.table({"x": [1.0]}), copy / "other" / "p00000.parquet")
    with pytest.raises(ConfigError, match="no table here"):
        quadwind.read(copy / "other")


def test_ctrl_c_ends_a_sweep_with_one_line_and_no_port_warning(tmp_path):
    # a terminal's Ctrl-C reaches the whole process group: the client and its workers
    out = tmp_path / "out"
    # and Dask's default dashboard port taken (a Jupyter server, another cluster): no warning
    busy = socket.socket()
    with contextlib.suppress(OSError):  # taken already: the same case
        busy.bind(("127.0.0.1", 8787))
        busy.listen()
    p = _start_long_sweep(tmp_path, 1)

    # a chunk in place; not the hidden temporary file it is written to first (write_atomic),
    # which pathlib's glob also matches and which the interrupt may remove
    def chunks():
        return [f for f in (out / "results").glob("*.parquet") if not f.name.startswith(".")]

    try:
        deadline = time.monotonic() + 300  # a cold cache compiles the kernel first
        while not chunks():
            assert p.poll() is None, p.stderr.read()
            assert time.monotonic() < deadline, "no chunk finished"
            time.sleep(0.1)
        os.killpg(p.pid, signal.SIGINT)
        err = p.communicate(timeout=60)[1]
    finally:
        busy.close()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    # (a worker's first flight on a cold cache announces its compile)
    lines = [ln for ln in err.splitlines() if not ln.startswith("quadwind: compiling")]
    assert lines[-1] == "quadwind: interrupted" and len(lines) == 2, err
    assert lines[0].startswith("study small")
    done = len(chunks())
    assert 1 <= done < 3000  # the finished chunks are kept for the rerun


def test_ctrl_c_while_the_local_cluster_starts_prints_no_traceback(tmp_path):
    # the workers, in the terminal's process group, get the Ctrl-C too: while they import
    # and register it ended each with a traceback (1-3 s into a sweep); now it is ignored
    p = _start_long_sweep(tmp_path, 2)
    import psutil  # Dask's own dependency

    try:
        first = p.stderr.readline()  # the study's line: the cluster starts next
        assert first.startswith("study small"), first
        deadline = time.monotonic() + 60
        while len(psutil.Process(p.pid).children()) < 2:  # the workers' processes, starting
            assert p.poll() is None and time.monotonic() < deadline, "no worker started"
            time.sleep(0.02)
        for delay in (0.0, 0.3, 0.6, 0.9):  # Ctrl-C pressed again and again, as a user does
            time.sleep(delay)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 60
        while p.poll() is None and time.monotonic() < deadline:
            time.sleep(2)  # again while it runs, or shuts down: no press may leave a traceback
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
        err = p.communicate(timeout=60)[1]
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    # (a worker's first flight may announce its compile)
    lines = [ln for ln in err.splitlines() if not ln.startswith("quadwind: compiling")]
    assert "Traceback" not in err and lines == ["quadwind: interrupted"], err


def test_local_workers_drop_only_the_logs_of_a_closing_scheduler(caplog):
    # the race behind a Ctrl-C traceback: a heartbeat in flight as the local scheduler closes
    import logging

    from quadwind.runs.sweep import cluster

    log = logging.getLogger("distributed.worker")
    before = list(log.filters)
    old = signal.getsignal(signal.SIGINT)
    try:
        cluster.dask_setup(None)
        with caplog.at_level(logging.WARNING, logger="distributed.worker"):
            try:
                raise OSError("Stream is closed")
            except OSError:
                log.exception("Failed to communicate with scheduler during heartbeat.")
            log.warning("Scheduler was unaware of this worker; shutting down.")
            log.error("Could not find data: %s", ["x"])
    finally:
        signal.signal(signal.SIGINT, old)
        log.filters[:] = before
        logging.getLogger("distributed.worker.state_machine").filters.clear()
    assert [r.getMessage() for r in caplog.records] == ["Could not find data: ['x']"]


def test_closing_the_local_cluster_kills_a_busy_worker_without_the_nannys_warning(caplog):
    # a worker compiling its first flight cannot stop in the nanny's 4 s: after a Ctrl-C
    # the terminal showed "distributed.nanny - WARNING - Worker process still alive after
    # 4.0 seconds, killing" (once per worker) above "quadwind: interrupted"
    import logging

    from quadwind.runs.sweep import cluster

    nanny = logging.getLogger("distributed.nanny")
    killed = "Worker process still alive after 4.0 seconds, killing"

    class Closing:
        def close(self):
            nanny.warning(killed)
            nanny.warning("Restarting worker")

    with caplog.at_level(logging.WARNING, logger="distributed.nanny"):
        cluster.close(Closing(), Closing())
        nanny.warning(killed)  # outside a close of ours, it is news again
    assert [r.getMessage() for r in caplog.records] == ["Restarting worker"] * 2 + [killed]


def test_the_local_cluster_runs_no_python_in_the_clients_gc_callbacks():
    # Dask's GC diagnosis does: a Ctrl-C landing in it could not stop the sweep, and
    # Python printed it as an ignored exception with its traceback
    import gc

    from quadwind.runs.sweep import cluster

    client, local = cluster.connect(None, 1, lambda line: None)
    try:
        owners = [type(getattr(cb, "__self__", None)).__name__ for cb in gc.callbacks]
    finally:
        cluster.close(client, local)
    assert "GCDiagnosis" not in owners, owners


BAD = {
    "unknown axis": ("wind.speed = [4.0, 12.0]", "wind.sped = [4.0, 12.0]", "wind.sped"),
    "empty grid": ("wind.speed = [4.0, 12.0]", "wind.speed = []", "non-empty"),
    "bad value": ("wind.speed = [4.0, 12.0]", 'wind.speed = [4.0, "fast"]', "fast"),
    "bad distribution": ("[135.0, 5.0]", "[135.0, -5.0]", "vehicle.mass"),
    "unknown distribution": ("{normal = [135.0, 5.0]}", "{gauss = [135.0, 5.0]}", "gauss"),
    "unknown metric": ('"max_D_x"]', '"max_D_w"]', "max_D_w"),
    "unknown table": ("[random]", "[randm]", "randm"),
    "unknown study key": ("chunk = 2", "chunks = 2", "chunks"),
}


def test_a_folder_given_as_the_study_is_named_a_folder(tmp_path, monkeypatch):
    # it was "no such study file", of a folder that exists
    (tmp_path / "s.toml").mkdir()
    with pytest.raises(ConfigError, match=r"s\.toml: a folder, not a study file"):
        sweep.load_study(str(tmp_path / "s.toml"))
    # and a folder named like a built-in study (an earlier --out) does not hide the study
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper-robustness").mkdir()
    assert sweep.load_study("paper-robustness").name == "paper-robustness"


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_study_fails_before_work(case, tmp_path, capsys):
    old, new, needle = BAD[case]
    assert old in SMALL
    src = _write(tmp_path / "bad.toml", SMALL.replace(old, new, 1))
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        sweep.load_study(src)
    out = tmp_path / "out"
    assert cli.main(["sweep", src, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadwind: error:") and needle in err
    assert not out.exists()  # nothing started


def test_quick_reduces_and_runs_the_shipped_study(tmp_path, capsys):
    assert "paper-robustness" in sweep.builtin_study_names()
    full = sweep.load_study("paper-robustness")
    quick = sweep.load_study("paper-robustness", quick=True)
    assert 600 <= full.n_runs <= 1000
    assert full.grid["wind.speed"][0] == 0.0 and full.grid["wind.speed"][-1] == 20.0
    assert quick.grid["wind.speed"] == [0.0, 10.0, 20.0]
    assert quick.seeds == 3 and quick.points[0].config.simulation.duration == 30.0
    assert quick.hash != full.hash
    t0 = time.perf_counter()
    out = tmp_path / "q"
    rc = cli.main(["sweep", "paper-robustness", "--quick", "--out", str(out), "--no-progress"])
    assert rc == 0
    assert time.perf_counter() - t0 < 60
    cols = _cols(sweep.read_results(out))
    assert len(cols["run"]) == quick.n_runs
    text = (out / "SUMMARY.md").read_text()
    assert "Where each controller keeps the path" in text
    assert (out / "figures" / "heatmap_success.png").exists()


def test_wilson_and_bootstrap():
    # Wilson: the interval contains p, is inside [0, 1], and covers at the nominal rate
    rng = np.random.default_rng(3)
    n, p = 40, 0.3
    ks = rng.binomial(n, p, 4000)
    cover = np.mean([lo <= p <= hi for lo, hi in (sweep.wilson(int(k), n) for k in ks)])
    assert 0.93 < cover < 0.97
    assert sweep.wilson(0, 10)[0] == 0.0 and sweep.wilson(10, 10)[1] == 1.0
    med, lo, hi = sweep.bootstrap_median([1.0, 2.0, 3.0, 4.0, 100.0])
    assert med == 3.0 and lo <= med <= hi
    assert sweep.auto_chunk(20, 44, 2) == 20 and sweep.auto_chunk(20, 44, 100) == 8
    assert sweep.auto_chunk(3, 1, 4) == 3


# --------------------------------------------------------------------------------------
# an external cluster: a scheduler and two workers as separate processes


def test_external_cluster_survives_a_killed_worker(loopback_cluster, tmp_path):
    addr, workers = loopback_cluster
    text = (
        SMALL.replace("seeds = 3", "seeds = 24")
        .replace("chunk = 2", "chunk = 4")
        .replace('"simulation.duration" = 5.0', '"simulation.duration" = 20.0')
        .replace('controller.kind = ["rsmc", "pd"]', 'controller.kind = ["rsmc"]')
    )
    src = _write(tmp_path / "ext.toml", text)
    killed = []

    def kill_one(done):
        if done == 1:
            os.killpg(workers[0].pid, signal.SIGKILL)
            killed.append(workers[0].wait(timeout=10))

    res = sweep.run_sweep(
        src,
        tmp_path / "out",
        scheduler=addr,
        progress=False,
        on_chunk=kill_one,
        log=lambda s: None,
    )
    assert killed and killed[0] != 0  # the worker really died mid-sweep
    assert res.complete and res.chunks_failed == 0 and res.chunks_computed == 12
    cols = _cols(sweep.read_results(tmp_path / "out"))
    pairs = sorted(zip(cols["point"].tolist(), cols["run"].tolist(), strict=True))
    assert pairs == [(p, r) for p in range(2) for r in range(24)]
    # identical to the same batches run here in one piece
    study = res.study
    for p in study.points:
        ref = simulate_batch(p.config, 24, study.seed, threads=1).metrics
        sel = cols["point"] == p.index
        for k in ("run_seed", "vehicle.mass", "status", *study.metrics):
            got = cols[k][sel]
            want = ref["seed" if k == "run_seed" else k]
            assert all(_same(x, y) for x, y in zip(got, want, strict=True)), k


def test_plugin_errors_counts_the_error_runs_and_names_the_first():
    import pyarrow as pa

    from quadwind.runs.sweep.summary import plugin_errors

    table = pa.table(
        {
            "point": [1, 0, 0, 2],
            "run": [0, 2, 1, 0],
            "status": ["error", "ok", "error", "diverged"],
            "reason": ["late", "", "ZeroDivisionError in the flight", "tilt"],
        }
    )
    assert plugin_errors(table) == (2, "point 0, run 1: ZeroDivisionError in the flight")
    clean = table.set_column(2, "status", pa.array(["ok", "ok", "diverged", "ok"]))
    assert plugin_errors(clean) == (0, "")


def test_a_complete_sweep_in_which_a_plugin_raised_says_so_and_exits_3(
    tmp_path, capsys, monkeypatch
):
    # the sweep's runs fly in Dask worker processes: the outcome run_sweep reports stands in
    def fake(study, out, **kw):
        return sweep.SweepOutcome(
            Path(out), study, 4, 0, 4, 0, 12, 1.0, True, 3,
            errors=2, first_error="point 0, run 1: ZeroDivisionError",
        )  # fmt: skip

    monkeypatch.setattr(sweep, "run_sweep", fake)
    argv = ["sweep", "paper-robustness", "--quick", "--out", str(tmp_path / "s"), "--no-progress"]
    assert cli.main(argv) == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "2 runs stopped by a plug-in's exception" in err, err
    assert "point 0, run 1: ZeroDivisionError" in err
