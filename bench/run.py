"""quadwind's benchmark suite (issue 6): every performance target, measured and compared.

Usage::

    python bench/run.py [--quick] [--repeat K] [--heavy-repeat H] [--no-cold] [--markdown]
                        [--targets issue-6|issue-15] [--no-models] [--no-peers]

Each target row gives the median over its repetitions, the target (issue 15's by default;
``--targets issue-6`` compares with quadwind 0.1's), the ratio
measured / target, the spread (min .. max) and whether the median meets the target.
Machines are noisy (and this one may be shared), so the load average is printed before
and after.  Nothing here asserts: a missed target is reported, never raised.

Rows
----
* one ``paper-s1`` RSMC run (100 s at dt = 1e-3, wind, turbulence, full-rate logging) in a
  warm process, and the closed-loop steps per second it implies;
* the flight kernel alone for every case of ``bench/compare.py`` (each controller, von
  Karman, gusts, rotor drag, a six-rotor fault), in steps/s against the kernel target;
* ``quadwind run paper-s1 --out DIR`` end to end in a fresh interpreter (warm numba cache),
  its peak RSS, and the first-ever run with an empty numba cache (``NUMBA_CACHE_DIR``
  pointed at an empty directory: numba then compiles everything and caches it there,
  exactly as after deleting the ``*.nbi``/``*.nbc`` files, without touching the caches of
  the installed package);
* ``quadwind.simulate_batch`` and ``quadwind batch`` with 1,000 flights of 100 s, and the
  peak RSS of a metrics-only batch of 10,000 flights (at 10 s each, to keep it short);
* how cost grows: wall time against the number of runs and against the duration, with a
  least-squares line (slope, intercept, R^2, largest relative residual);
* peers: RotorPy (optional, ``pip install rotorpy``) flying a comparable job, and the
  plain-NumPy oracle ``tests/oracle.py: fly`` of this repository.

``--quick`` shrinks every job (batches of 100, shorter peer runs, no cold compile) and
scales the batch targets with N; the rows say what was measured.  ``--markdown`` prints
the same results as Markdown tables, which is how ``docs/performance.md`` is regenerated.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib.util
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
MB = 1e6
GIB = 1024**3

#: the targets each row is compared with: issue 6 (quadwind 0.1) and issue 15 (speed close to
#: the limit); ``--targets`` picks the set, issue 15 by default
TARGET_SETS = {
    "issue-6": {
        "simulate_sps": 1.0e6,  # RK4 steps/s through quadwind.simulate, full-rate log
        "kernel_sps": None,  # not a target of issue 6
        "cli_wall": 3.0,  # s, warm `quadwind run paper-s1 --out D`
        "batch_1000": 60.0,  # s, 1,000 x 100-s flights on the machine's cores
    },
    "issue-15": {
        "simulate_sps": 1.6e6,
        "kernel_sps": 2.0e6,
        "cli_wall": 0.5,
        "batch_1000": 30.0,
    },
}
TARGETS = dict(TARGET_SETS["issue-15"])

# --------------------------------------------------------------------------------------
# results


@dataclass
class Row:
    """One measured figure: samples, and optionally a target it is compared with."""

    name: str
    unit: str
    samples: list
    target: float | None = None
    sense: str = "<="  # "<=" lower is better, ">=" higher is better
    note: str = ""
    skipped: str = ""

    @property
    def failed(self) -> bool:
        """A run of the command failed (its sample is NaN; the notes say how)."""
        return any(isinstance(x, float) and math.isnan(x) for x in self.samples)

    @property
    def median(self) -> float:
        return math.nan if self.failed else statistics.median(self.samples)

    @property
    def met(self) -> bool | None:
        if self.target is None or not self.samples:
            return None
        if self.failed:
            return False
        return self.median <= self.target if self.sense == "<=" else self.median >= self.target

    @property
    def ratio(self) -> float | None:
        if self.target is None or not self.samples:
            return None
        return self.median / self.target


@dataclass
class Report:
    """Everything a run of the suite found, in the order it was measured."""

    targets: list = field(default_factory=list)
    info: list = field(default_factory=list)
    fits: list = field(default_factory=list)  # (title, x name, points, fit dict)
    peers: list = field(default_factory=list)  # dicts
    notes: list = field(default_factory=list)


def report_from_dict(d: dict) -> Report:
    """The inverse of ``dataclasses.asdict`` for a saved :class:`Report`."""
    return Report(
        targets=[Row(**r) for r in d["targets"]],
        info=[Row(**r) for r in d["info"]],
        fits=[tuple(f) for f in d["fits"]],
        peers=d["peers"],
        notes=d["notes"],
    )


def fmt(x: float, unit: str = "") -> str:
    """A number with 3 significant digits (thousands grouped for big ones)."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    ax = abs(x)
    if ax >= 1e5:
        s = f"{x:,.0f}"
    elif ax >= 100:
        s = f"{x:.0f}"
    elif ax >= 1:
        s = f"{x:.3g}"
    else:
        s = f"{x:.3g}"
    return f"{s} {unit}".strip()


def spread(samples: list, unit: str) -> str:
    if any(isinstance(x, float) and math.isnan(x) for x in samples):
        return "a run failed (see the notes)"
    if len(samples) < 2:
        return "-"
    lo, hi, med = min(samples), max(samples), statistics.median(samples)
    rel = (hi - lo) / med * 100 if med else float("nan")
    return f"{fmt(lo)} .. {fmt(hi)} ({rel:.0f}%)"


# --------------------------------------------------------------------------------------
# machine


def machine_info() -> dict:
    """nproc, CPU model, RAM, versions, date, git commit and the load average."""
    info = {"date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")}
    info["nproc"] = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    info["cpu"] = platform.processor() or platform.machine()
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        model = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")]
        mhz = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("cpu MHz")]
        if model:
            info["cpu"] = model[0] + (f" @ {float(mhz[0]):.0f} MHz" if mhz else "")
    except OSError:
        pass
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                info["ram"] = f"{int(line.split()[1]) / 1024**2:.1f} GiB"
                break
    except OSError:
        info["ram"] = "?"
    info["os"] = platform.platform()
    info["python"] = platform.python_version()
    for mod in ("numpy", "numba", "pyarrow", "quadwind", "rotorpy", "scipy"):
        try:
            from importlib.metadata import version

            info[mod] = version(mod)
        except Exception:
            info[mod] = "not installed"
    try:
        info["commit"] = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no", "--", "src"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        if dirty:
            info["commit"] += " + uncommitted changes in src/"
    except (OSError, subprocess.CalledProcessError):
        info["commit"] = "?"
    return info


def load_avg() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "?"


# --------------------------------------------------------------------------------------
# helpers


# A tiny launcher forks the measured command: Linux carries the pre-exec RSS high-water
# mark of a forked child into its ru_maxrss, so forking straight from this (large)
# process would report this process's own RSS as a floor.  The launcher is ~10 MB.
_LAUNCHER = """
import os, sys, time
out = sys.argv[1]
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    fd = os.open(os.devnull, os.O_WRONLY)
    os.dup2(fd, 1)
    os.execvp(sys.argv[2], sys.argv[2:])
_, status, ru = os.wait4(pid, 0)
wall = time.perf_counter() - t0
with open(out, "w") as f:
    f.write("%r %d %d" % (wall, ru.ru_maxrss, os.waitstatus_to_exitcode(status)))
"""


def child(cmd: list, env: dict | None = None) -> tuple[float, float, int, str]:
    """Run ``cmd`` to completion: (wall s, peak RSS bytes, exit code, stderr tail).

    ``os.wait4`` in the launcher gives the resource usage of this one child: its own
    high-water mark, not the largest of all children so far.
    """
    with tempfile.TemporaryFile() as err, tempfile.NamedTemporaryFile("r") as res:
        subprocess.run(
            [sys.executable, "-S", "-c", _LAUNCHER, res.name, *cmd],
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=env,
            check=False,
        )
        err.seek(0)
        tail = err.read().decode(errors="replace")[-400:]
        text = Path(res.name).read_text().split()
    if len(text) != 3:
        return float("nan"), float("nan"), -1, tail
    return float(text[0]), int(text[1]) * 1024.0, int(text[2]), tail


def start_server(qw: list) -> tuple[subprocess.Popen, dict]:
    """Start ``quadwind serve`` in a socket folder of its own; (process, env of its clients)."""
    d = Path(tempfile.mkdtemp(prefix="qwb", dir="/tmp"))
    env = dict(os.environ, QUADWIND_SERVE_DIR=str(d / "sock"))
    env.pop("QUADWIND_SERVER", None)
    log = d / "server.log"
    with open(log, "w") as f:
        proc = subprocess.Popen([*qw, "serve", "--idle", "30"], env=env, stdout=f, stderr=f)
    deadline = time.monotonic() + 600
    while "serving at" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"quadwind serve did not start: {log.read_text()[-400:]}")
        time.sleep(0.2)
    return proc, env


def stop_server(proc: subprocess.Popen, env: dict) -> None:
    proc.terminate()
    proc.wait(timeout=60)
    shutil.rmtree(Path(env["QUADWIND_SERVE_DIR"]).parent, ignore_errors=True)


def quadwind_cmd() -> list:
    """``python -m quadwind``: what the console script runs, from the package this
    interpreter imports (a ``PYTHONPATH`` at another tree included; the installed script
    imports the installed package's entry point, which another tree may not have)."""
    return [sys.executable, "-m", "quadwind"]


def timed(fn, reps: int) -> list:
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def linfit(x, y) -> dict:
    """Least-squares line y = a + b x with R^2 and the largest relative residual."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    b, a = np.polyfit(x, y, 1)
    pred = a + b * x
    ss_res = float(np.sum((y - pred) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return {
        "slope": float(b),
        "intercept": float(a),
        "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
        "max_rel_resid": float(np.max(np.abs(y - pred) / y)),
    }


def say(msg: str) -> None:
    print(f"  .. {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------
# the measurements


def time_kernel(cfg, K: int) -> list:
    """Wall times of ``K`` calls of ``cfg``'s flight kernel alone (bundles, noise generator
    and log buffer made beforehand; one warm-up call first)."""
    from quadwind import sim

    args = sim.kernel_args(cfg)
    buf = np.empty((sim.n_log_rows(cfg), args.lay.ncol))
    kernel, args = sim.flight(cfg, args)
    kernel(*args, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), buf)
    return timed(lambda: kernel(*args, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), buf), K)


def kernel_row(name: str, cfg, walls: list) -> Row:
    """The kernel's steps/s for ``walls``, against the kernel target if the set has one."""
    row = Row(name, "steps/s", [cfg.simulation.n_steps / w for w in walls])
    if TARGETS["kernel_sps"]:
        row.target, row.sense = TARGETS["kernel_sps"], ">="
    return row


def bench_single(rep: Report, K: int, quick: bool) -> float:
    """One warm-process paper-s1 run; returns quadwind's closed-loop steps/s."""
    import quadwind

    say("single run (warm process)")
    cfg = quadwind.load("paper-s1")
    n = round(cfg.simulation.duration / cfg.simulation.dt)
    res = quadwind.simulate(cfg)  # loads the cached kernels, first-call dispatch
    if not res.status.ok:
        rep.notes.append(f"paper-s1 run not ok: {res.status}")
    walls = timed(lambda: quadwind.simulate(cfg), K)
    rep.targets.append(
        Row(
            "paper-s1 RSMC, 100 s at dt=1e-3, full-rate log: quadwind.simulate wall",
            "s",
            walls,
            n / TARGETS["simulate_sps"],
            "<=",
            f"{n:,} RK4 steps, {len(res):,} logged rows x {len(res.columns)} columns",
        )
    )
    sps = [n / w for w in walls]
    rep.targets.append(
        Row(
            "closed-loop steps per second through quadwind.simulate, one core",
            "steps/s",
            sps,
            TARGETS["simulate_sps"],
            ">=",
        )
    )

    # The kernel alone (bundles, noise and log buffer made beforehand): what the
    # wrapper around it costs, and what decimated logging saves.
    kw = time_kernel(cfg, K)
    rep.info.append(Row("  kernel only (the flight kernel, buffers made beforehand)", "s", kw))
    rep.targets.append(kernel_row("closed-loop steps per second, kernel only, one core", cfg, kw))
    cfg100 = quadwind.load("paper-s1", ["simulation.log_every=100"])
    quadwind.simulate(cfg100)
    rep.info.append(
        Row(
            "  quadwind.simulate with simulation.log_every=100",
            "s",
            timed(lambda: quadwind.simulate(cfg100), K),
        )
    )
    # Where a step's time goes: the same run with parts switched off in the config.
    for label, sets in (
        ("turbulence off", ["turbulence.enabled=false"]),
        ("wind and turbulence off", ["wind.enabled=false"]),
        ("wind off and log_every=100", ["wind.enabled=false", "simulation.log_every=100"]),
    ):
        c = quadwind.load("paper-s1", sets)
        if not quadwind.simulate(c).status.ok:
            continue
        rep.info.append(
            Row(f"  quadwind.simulate, {label}", "s", timed(lambda c=c: quadwind.simulate(c), K))
        )
    return statistics.median(sps)


def bench_models(rep: Report, K: int) -> None:
    """Kernel-only steps/s of every case of ``bench/compare.py`` (controllers, wind models,
    vehicles), against the kernel target: issue 15 asks for them in the same table.  A case
    that is paper-s1 as it stands is :func:`bench_single`'s kernel row, not timed again."""
    import quadwind
    from quadwind import sim

    spec = importlib.util.spec_from_file_location("qw_compare", REPO / "bench" / "compare.py")
    cmp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cmp)
    say("kernel speed of every model case (compiles the combinations not yet cached)")
    single = sim.config_hash(quadwind.load("paper-s1"))
    for name, (scen, sets) in cmp.CASES.items():
        cfg = quadwind.load(scen, sets)
        if sim.config_hash(cfg) != single:
            rep.targets.append(kernel_row(f"  kernel only, {name}", cfg, time_kernel(cfg, K)))


def bench_duration(rep: Report, K: int, quick: bool) -> None:
    import quadwind

    say("wall vs duration")
    durations = (10.0, 30.0, 100.0) if quick else (10.0, 30.0, 100.0, 300.0)
    pts = []
    for T in durations:
        cfg = quadwind.load("paper-s1", [f"simulation.duration={T}"])
        quadwind.simulate(cfg)
        pts.append((T, statistics.median(timed(lambda c=cfg: quadwind.simulate(c), K))))
    fit = linfit([p[0] for p in pts], [p[1] for p in pts])
    fit["per_step_us"] = fit["slope"] * 1e-3 * 1e6  # dt = 1e-3: slope in s per simulated s
    rep.fits.append(("one paper-s1 run, wall vs simulated duration", "duration s", pts, fit))


def bench_cli(rep: Report, K: int, quick: bool, tmp: Path) -> None:
    say("CLI start-up")
    qw = quadwind_cmd()
    walls, rss, served = [], [], []
    # a server the user may have running must not serve the plain rows
    direct = dict(os.environ, QUADWIND_SERVER="off")
    # the first call warms the OS file cache (and the numba cache, if it was cold)
    child([*qw, "run", "paper-s1", "--out", str(tmp / "warm"), "--quiet", "--force"], direct)
    server, via = start_server(qw)
    # alternately without and with the server: the VM's speed drifts within minutes
    for i in range(K):
        for env, sink in ((direct, walls), (via, served)):
            out = tmp / f"cli{i}-{len(sink)}-{env is via}"
            w, r, rc, err = child([*qw, "run", "paper-s1", "--out", str(out), "--quiet"], env)
            if rc != 0:  # a failed run is no measurement: NaN, and the row says so
                rep.notes.append(f"quadwind run exited {rc}: {err.strip()}")
                w = r = math.nan
            sink.append(w)
            if sink is walls:
                rss.append(r / MB)
    stop_server(server, via)
    rep.targets.append(
        Row(
            "`quadwind run paper-s1 --out DIR` end to end (warm numba cache)",
            "s",
            walls,
            TARGETS["cli_wall"],
            "<=",
            "interpreter start, imports, cached-kernel load, 100-s run, Parquet",
        )
    )
    rep.targets.append(
        Row("  peak RSS of that process (one 100-s run, full rate, Parquet)", "MB", rss, 300, "<=")
    )
    rep.targets.append(
        Row(
            "  the same, with `quadwind serve` running",
            "s",
            served,
            TARGETS["cli_wall"],
            "<=",
            "the script hands the command to a fork of the warm server (quadwind.cli.serve)",
        )
    )
    code = (
        "import quadwind; r = quadwind.simulate(quadwind.load('paper-s1')); "
        "assert r.status.ok, r.status"
    )
    api = [child([sys.executable, "-c", code]) for _ in range(K)]
    rep.targets.append(
        Row(
            "peak RSS, one 100-s run at full rate via the API (no file written)",
            "MB",
            [a[1] / MB if a[2] == 0 else math.nan for a in api],
            300,
            "<=",
        )
    )
    imp = [child([sys.executable, "-c", "import quadwind.sim"]) for _ in range(K)]
    rep.info.append(Row("  `python -c 'import quadwind.sim'` wall", "s", [a[0] for a in imp]))
    rep.info.append(
        Row("  `python -c 'import quadwind.sim'` peak RSS", "MB", [a[1] / MB for a in imp])
    )


def bench_cold(rep: Report, H: int, tmp: Path) -> None:
    say("first-ever run (empty numba cache: compiles everything)")
    qw = quadwind_cmd()
    walls, warm = [], []
    for i in range(H):
        cache = tmp / f"numba-cache-{i}"
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
        w, _, rc, err = child(
            [*qw, "run", "paper-s1", "--out", str(tmp / f"cold{i}"), "--quiet"], env
        )
        if rc != 0:
            rep.notes.append(f"cold quadwind run exited {rc}: {err.strip()}")
            w = math.nan
        walls.append(w)
        w2, *_ = child([*qw, "run", "paper-s1", "--out", str(tmp / f"cold{i}b"), "--quiet"], env)
        warm.append(w2)
        shutil.rmtree(cache, ignore_errors=True)
    rep.targets.append(
        Row(
            "first-ever `quadwind run paper-s1` (compiles and caches the kernels)",
            "s",
            walls,
            60.0,
            "<=",
            "NUMBA_CACHE_DIR = an empty directory",
        )
    )
    rep.info.append(Row("  the run right after it, with that fresh cache", "s", warm))


def bench_batch(rep: Report, K: int, H: int, quick: bool, tmp: Path) -> None:
    import quadwind

    threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    say("batch: wall vs N")
    T = 100.0
    Ns = (1, 10, 100) if quick else (1, 10, 100, 1000)
    cfg = quadwind.load("paper-s1", [f"simulation.duration={T}"])
    quadwind.simulate_batch(cfg, 2, seed=1)  # warm the thread pool and every kernel path
    pts, bad, reasons = [], 0, []
    for N in Ns:
        reps = K if N * T <= 10_000 else H
        ws = []
        for _ in range(reps):
            t0 = time.perf_counter()
            res = quadwind.simulate_batch(cfg, N, seed=1)
            ws.append(time.perf_counter() - t0)
            nok = res.metrics["status"] != "ok"
            bad += int(np.sum(nok))
            for i in np.nonzero(nok)[0]:
                why = f"run {res.metrics['run'][i]} (seed {res.metrics['seed'][i]}): "
                why += f"{res.metrics['status'][i]}, {res.metrics['reason'][i]}"
                if why not in reasons:
                    reasons.append(why)
        pts.append((N, statistics.median(ws), ws))
        say(f"  N={N}: {statistics.median(ws):.2f} s")
    if bad:
        shown = "; ".join(reasons[:3]) + ("; ..." if len(reasons) > 3 else "")
        rep.notes.append(
            f"simulate_batch(paper-s1, seed=1): {len(reasons)} distinct runs not ok "
            f"(out of the largest batch, N={Ns[-1]}): {shown} (replay one alone with "
            "`quadwind run paper-s1 --seed SEED`)"
        )
    fit = linfit([p[0] for p in pts], [p[1] for p in pts])
    fit["runs_per_s"] = 1.0 / fit["slope"]
    fit["threads"] = threads
    rep.fits.append((f"simulate_batch(paper-s1 at {T:g} s), wall vs N", "N", pts, fit))

    # what the second thread buys: the same 20 runs on 1 thread and on all
    n_sp = 20
    one = timed(lambda: quadwind.simulate_batch(cfg, n_sp, seed=1, threads=1), min(K, 3))
    many = timed(lambda: quadwind.simulate_batch(cfg, n_sp, seed=1), min(K, 3))
    rep.info.append(Row(f"  simulate_batch, {n_sp} x {T:g} s, threads=1", "s", one))
    rep.info.append(Row(f"  simulate_batch, {n_sp} x {T:g} s, threads={threads}", "s", many))
    rep.info.append(
        Row(
            f"  parallel speed-up on {threads} threads (ideal {threads})",
            "x",
            [statistics.median(one) / m for m in many],
        )
    )

    N_api, ws_api = pts[-1][0], pts[-1][2]
    scale = N_api / 1000 * T / 100
    rep.targets.append(
        Row(
            f"`quadwind.simulate_batch`: {N_api:,} flights of {T:g} s on {threads} threads",
            "s",
            ws_api,
            TARGETS["batch_1000"] * scale,
            "<=",
            f"target 1,000 x 100 s in {TARGETS['batch_1000']:g} s"
            + (", scaled to this job" if scale != 1 else ""),
        )
    )

    say("batch CLI")
    qw = quadwind_cmd()
    N_cli = 100 if quick else 1000
    walls, rss = [], []
    for i in range(H):
        w, r, rc, err = child(
            [
                *qw,
                "batch",
                "paper-s1",
                "--runs",
                str(N_cli),
                "--out",
                str(tmp / f"batch{i}"),
                "--no-progress",
                "--set",
                f"simulation.duration={T}",
            ]
        )
        if rc != 0:  # a failed run is no measurement
            rep.notes.append(f"quadwind batch exited {rc}: {err.strip()}")
            w = r = math.nan
        walls.append(w)
        rss.append(r / MB)
    scale = N_cli / 1000 * T / 100
    rep.targets.append(
        Row(
            f"`quadwind batch paper-s1 --runs {N_cli}` ({T:g}-s flights) end to end",
            "s",
            walls,
            TARGETS["batch_1000"] * scale,
            "<=",
            "includes start-up and writing runs.parquet"
            + (", target scaled to this job" if scale != 1 else ""),
        )
    )
    rep.targets.append(
        Row(f"  peak RSS of that batch (N={N_cli}, metrics only)", "MB", rss, GIB / MB, "<=")
    )

    say("batch peak RSS at large N")
    N_big = 1000 if quick else 10_000
    rss, walls = [], []
    for i in range(H):
        w, r, rc, err = child(
            [
                *qw,
                "batch",
                "paper-s1",
                "--runs",
                str(N_big),
                "--out",
                str(tmp / f"big{i}"),
                "--no-progress",
                "--set",
                "simulation.duration=10",
            ]
        )
        if rc != 0:
            rep.notes.append(f"quadwind batch (N={N_big}) exited {rc}: {err.strip()}")
            w = r = math.nan
        rss.append(r / MB)
        walls.append(w)
    rep.info.append(Row(f"  wall of the N={N_big:,} x 10-s batch", "s", walls))
    rep.targets.append(
        Row(
            f"peak RSS, `quadwind batch --runs {N_big:,}`, metrics only",
            "MB",
            rss,
            GIB / MB,
            "<=",
            "flights shortened to 10 s (memory is per thread, not per run)",
        )
    )


# --------------------------------------------------------------------------------------
# peers


def load_oracle():
    path = REPO / "tests" / "oracle.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("quadwind_bench_oracle", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up here
    spec.loader.exec_module(mod)
    return mod


def bench_oracle(rep: Report, K: int, quick: bool) -> None:
    import quadwind

    say("NumPy oracle")
    oracle = load_oracle()
    if oracle is None:
        rep.peers.append({"name": "NumPy oracle (tests/oracle.py)", "skipped": "no tests/ dir"})
        return
    # the oracle has no Dryden turbulence: both fly paper-s1 without it
    cfg = quadwind.load("paper-s1", ["turbulence.enabled=false"])
    n_or = 500 if quick else 2000
    ws = timed(lambda: oracle.fly(cfg, n_or), min(K, 3))
    quadwind.simulate(cfg)
    n = round(cfg.simulation.duration / cfg.simulation.dt)
    wq = timed(lambda: quadwind.simulate(cfg), K)
    rep.peers.append(
        {
            "name": "NumPy oracle `tests/oracle.py: fly` (paper-s1, turbulence off)",
            "job": f"{n_or:,} steps at dt=1e-3 vs quadwind {n:,} steps",
            "peer_sps": [n_or / w for w in ws],
            "qw_sps": [n / w for w in wq],
        }
    )


def _rotorpy():
    """Import RotorPy's pieces; returns a namespace or raises ImportError."""
    from rotorpy.controllers import quadrotor_control
    from rotorpy.environments import Environment
    from rotorpy.simulate import simulate
    from rotorpy.trajectories import circular_traj
    from rotorpy.vehicles import hummingbird_params, multirotor

    # rotorpy 3.0's Dryden module imports torch at the top for its batched (GPU) classes,
    # though the single-vehicle DrydenWind is plain NumPy.  Without torch, a placeholder
    # module satisfies that import only; nothing of torch is ever called on this path.
    placeholder = False
    if importlib.util.find_spec("torch") is None:

        class _NoTorch(types.ModuleType):
            def __getattr__(self, name):
                return lambda *a, **k: None

        sys.modules["torch"] = _NoTorch("torch")
        placeholder = True
    try:
        from rotorpy.wind import dryden_winds
    finally:
        if placeholder:
            del sys.modules["torch"]
    return types.SimpleNamespace(
        SE3Control=quadrotor_control.SE3Control,
        Environment=Environment,
        simulate=simulate,
        ThreeDCircularTraj=circular_traj.ThreeDCircularTraj,
        quad_params=hummingbird_params.quad_params,
        Multirotor=multirotor.Multirotor,
        DrydenGust=dryden_winds.DrydenGust,
    )


def rotorpy_job(rp, rate_hz: int, duration: float) -> tuple[int, float, str]:
    """One vehicle on a 60-m circle at 5 m in Dryden wind; (steps, wall s, exit status)."""
    # RotorPy's gusts and sensor noise draw from NumPy's global generator
    np.random.seed(1)  # noqa: NPY002
    f = 1.0 / 36.0  # pi/18 rad/s, as paper-s1
    traj = rp.ThreeDCircularTraj(
        center=np.array([0.0, 0.0, 5.0]),
        radius=np.array([60.0, 60.0, 0.0]),
        freq=np.array([f, f, 0.0]),
    )
    flat = traj.update(0.0)
    x0 = {
        "x": flat["x"],
        "v": flat["x_dot"],
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(4, 1788.53),
    }
    vehicle = rp.Multirotor(rp.quad_params, initial_state=x0)
    wind = rp.DrydenGust(
        dt=1.0 / rate_hz,
        avg_wind=np.array([5.0, 0.0, 0.0]),
        sig_wind=np.array([1.0, 1.0, 0.5]),
        altitude=5.0,
    )
    env = rp.Environment(
        vehicle=vehicle,
        controller=rp.SE3Control(rp.quad_params),
        trajectory=traj,
        wind_profile=wind,
        sim_rate=rate_hz,
    )
    # rotorpy.simulate.simulate is what Environment.run calls, minus its plotter set-up
    t0 = time.perf_counter()
    out = rp.simulate(
        env.world,
        vehicle.initial_state,
        vehicle,
        env.controller,
        traj,
        wind,
        env.imu,
        env.mocap,
        env.estimator,
        duration,
        1.0 / rate_hz,
        env.safety_margin,
        False,
        terminate=False,
    )
    wall = time.perf_counter() - t0
    return len(out[0]) - 1, wall, out[8].name


def bench_rotorpy(rep: Report, H: int, quick: bool, qw_sps: float) -> None:
    say("RotorPy")
    name = "RotorPy (Multirotor + SE3Control + DrydenGust + ThreeDCircularTraj)"
    try:
        rp = _rotorpy()
    except ImportError as exc:
        rep.peers.append({"name": name, "skipped": f"skipped: pip install rotorpy ({exc})"})
        return
    jobs = [
        (100, 10.0 if quick else 100.0, "default step 0.01 s"),
        (1000, 1.0 if quick else 5.0, "dt = 1e-3"),
    ]
    for rate, T, label in jobs:
        sps, exits = [], set()
        for _ in range(H):
            n, w, ex = rotorpy_job(rp, rate, T)
            sps.append(n / w)
            exits.add(ex)
        rep.peers.append(
            {
                "name": f"{name}, {label}",
                "job": f"{T:g} s = {n:,} steps, exit {'/'.join(sorted(exits))}",
                "peer_sps": sps,
                "qw_sps": [qw_sps],
                "peer_wall_100s": 100.0 * rate / statistics.median(sps),
            }
        )


# --------------------------------------------------------------------------------------
# output


def _overhead(fit: dict) -> str:
    ms = fit["intercept"] * 1e3
    if ms <= 0:
        return f"no measurable fixed per-run overhead (intercept {ms:.1f} ms)"
    return f"fixed per-run overhead {ms:.1f} ms"


def text_report(rep: Report, info: dict, argv: list, loads: tuple) -> str:
    L = []
    L.append("quadwind benchmark suite")
    L.append(f"command : {' '.join(argv)}")
    L.append(
        f"machine : {info['nproc']} cores, {info['cpu']}, {info.get('ram', '?')} RAM; {info['os']}"
    )
    L.append(
        f"versions: python {info['python']}, numpy {info['numpy']}, numba {info['numba']}, "
        f"pyarrow {info['pyarrow']}, quadwind {info['quadwind']} ({info['commit']}), "
        f"rotorpy {info['rotorpy']}"
    )
    L.append(f"date    : {info['date']}; load average before {loads[0]}, after {loads[1]}")
    L.append("")
    L.append("TARGETS (median of n; ratio = median / target)")
    w = 74
    L.append(
        f"{'what':<{w}} {'median':>12} {'target':>12} {'ratio':>6} {'met':>4} {'n':>2}  spread"
    )
    for r in rep.targets:
        met = {True: "yes", False: "NO", None: ""}[r.met]
        L.append(
            f"{r.name[:w]:<{w}} {fmt(r.median, r.unit):>12} {r.sense + ' ' + fmt(r.target):>12} "
            f"{r.ratio:6.2f} {met:>4} {len(r.samples):>2}  {spread(r.samples, r.unit)}"
        )
        if r.note:
            L.append(f"{'':4}({r.note})")
    L.append("")
    L.append("DETAILS")
    for r in rep.info:
        L.append(
            f"{r.name[:w]:<{w}} {fmt(r.median, r.unit):>12}   n={len(r.samples)}  "
            f"{spread(r.samples, r.unit)}"
        )
    L.append("")
    L.append("HOW COST GROWS (least squares on the medians)")
    for title, xname, pts, fit in rep.fits:
        L.append(f"{title}:")
        L.append("  " + ", ".join(f"{xname.split()[0]}={p[0]:g}: {p[1]:.3f} s" for p in pts))
        L.append(
            f"  wall = {fit['intercept']:.4f} s + {fit['slope']:.5f} s x {xname.split()[0]};"
            f"  R^2 = {fit['r2']:.5f}; largest relative residual {fit['max_rel_resid'] * 100:.1f}%"
        )
        if "per_step_us" in fit:
            L.append(f"  -> {fit['per_step_us']:.3f} us per closed-loop step; {_overhead(fit)}")
        if "runs_per_s" in fit:
            L.append(
                f"  -> {fit['runs_per_s']:.1f} runs/s on {fit['threads']} threads; fixed batch "
                f"overhead {fit['intercept'] * 1e3:.0f} ms"
            )
    L.append("")
    L.append("PEERS (steps per second; ratio = quadwind / peer)")
    for p in rep.peers:
        if "skipped" in p:
            L.append(f"{p['name']}: {p['skipped']}")
            continue
        ps, qs = statistics.median(p["peer_sps"]), statistics.median(p["qw_sps"])
        line = (
            f"{p['name']}: {fmt(ps)} steps/s (n={len(p['peer_sps'])}, spread "
            f"{spread(p['peer_sps'], '')}); quadwind {fmt(qs)} steps/s; ratio {qs / ps:,.0f}x"
        )
        L.append(line)
        L.append(f"    job: {p['job']}")
        if "peer_wall_100s" in p:
            L.append(f"    100 simulated seconds would take {p['peer_wall_100s']:.1f} s wall")
    if rep.notes:
        L.append("")
        L.append("NOTES")
        L.extend(f"- {n}" for n in rep.notes)
    return "\n".join(L)


def markdown_report(rep: Report, info: dict, argv: list, loads: tuple) -> str:
    L = []
    L.append(f"- Command: `{' '.join(argv)}`")
    L.append(f"- Date: {info['date']}; load average before {loads[0]}, after {loads[1]}")
    L.append(
        f"- Machine: {info['nproc']} cores, {info['cpu']}, {info.get('ram', '?')} RAM, {info['os']}"
    )
    L.append(
        f"- Versions: Python {info['python']}, NumPy {info['numpy']}, numba {info['numba']}, "
        f"pyarrow {info['pyarrow']}, SciPy {info['scipy']}, quadwind {info['quadwind']} "
        f"(commit {info['commit']}), RotorPy {info['rotorpy']}"
    )
    L.append("")
    L.append("| target | median | target | ratio | met | n | spread (min .. max) |")
    L.append("| --- | ---: | ---: | ---: | :---: | ---: | --- |")
    for r in rep.targets:
        met = {True: "yes", False: "**no**", None: ""}[r.met]
        name = r.name + (f" <br><sub>{r.note}</sub>" if r.note else "")
        L.append(
            f"| {name} | {fmt(r.median, r.unit)} | {r.sense} {fmt(r.target, r.unit)} | "
            f"{r.ratio:.2f} | {met} | {len(r.samples)} | {spread(r.samples, r.unit)} |"
        )
    L.append("")
    L.append("| detail | median | n | spread |")
    L.append("| --- | ---: | ---: | --- |")
    for r in rep.info:
        L.append(
            f"| {r.name.strip()} | {fmt(r.median, r.unit)} | {len(r.samples)} | "
            f"{spread(r.samples, r.unit)} |"
        )
    L.append("")
    for title, xname, pts, fit in rep.fits:
        x = xname.split()[0]
        L.append(f"**{title}**")
        L.append("")
        L.append(f"| {xname} | " + " | ".join(f"{p[0]:g}" for p in pts) + " |")
        L.append("| --- |" + " ---: |" * len(pts))
        L.append("| wall s | " + " | ".join(f"{p[1]:.3f}" for p in pts) + " |")
        L.append("")
        extra = ""
        if "per_step_us" in fit:
            extra = f" That is {fit['per_step_us']:.3f} us per closed-loop step; {_overhead(fit)}."
        if "runs_per_s" in fit:
            extra = (
                f" That is {fit['runs_per_s']:.1f} runs/s on {fit['threads']} threads and a "
                f"fixed batch overhead of {fit['intercept'] * 1e3:.0f} ms."
            )
        L.append(
            f"Fit: wall = {fit['intercept']:.4f} s + {fit['slope']:.5f} s x {x}, "
            f"R^2 = {fit['r2']:.5f}, largest relative residual "
            f"{fit['max_rel_resid'] * 100:.1f}%.{extra}"
        )
        L.append("")
    L.append(
        "| peer | job | peer steps/s | quadwind steps/s | quadwind / peer | peer wall for 100 s |"
    )
    L.append("| --- | --- | ---: | ---: | ---: | ---: |")
    for p in rep.peers:
        if "skipped" in p:
            L.append(f"| {p['name']} | {p['skipped']} | | | | |")
            continue
        ps, qs = statistics.median(p["peer_sps"]), statistics.median(p["qw_sps"])
        wall = f"{p['peer_wall_100s']:.1f} s" if "peer_wall_100s" in p else ""
        L.append(f"| {p['name']} | {p['job']} | {fmt(ps)} | {fmt(qs)} | {qs / ps:,.0f}x | {wall} |")
    if rep.notes:
        L.append("")
        L.extend(f"- Note: {n}" for n in rep.notes)
    return "\n".join(L)


PARTS = ("single", "duration", "models", "cli", "cold", "batch", "peers")


def main(argv: list | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller jobs (about a minute)")
    ap.add_argument(
        "--repeat", type=int, default=None, help="repetitions of cheap rows (5; quick 3)"
    )
    ap.add_argument(
        "--heavy-repeat", type=int, default=1, help="repetitions of the long rows (batches, peers)"
    )
    ap.add_argument("--no-cold", action="store_true", help="skip the empty-cache compile row")
    ap.add_argument("--no-peers", action="store_true", help="skip RotorPy and the oracle")
    ap.add_argument(
        "--targets",
        choices=sorted(TARGET_SETS),
        default="issue-15",
        help="which issue's targets the rows are compared with (default issue-15)",
    )
    ap.add_argument(
        "--no-models",
        action="store_true",
        help="skip the kernel rows of the other controllers and wind models",
    )
    ap.add_argument(
        "--only",
        metavar="PARTS",
        help=f"comma-separated parts to measure, of {','.join(PARTS)} (default: all)",
    )
    ap.add_argument("--markdown", action="store_true", help="print Markdown tables")
    ap.add_argument("--save", metavar="FILE", help="also write the raw results as JSON")
    ap.add_argument("--load", metavar="FILE", help="print saved results; measure nothing")
    a = ap.parse_args(argv)
    out = markdown_report if a.markdown else text_report
    if a.load:
        saved = json.loads(Path(a.load).read_text())
        print(out(report_from_dict(saved["report"]), saved["info"], saved["cmd"], saved["loads"]))
        return 0
    TARGETS.update(TARGET_SETS[a.targets])
    K = a.repeat or (3 if a.quick else 5)
    H = max(1, a.heavy_repeat)
    if K < 1:
        ap.error("--repeat must be >= 1")
    parts = set(PARTS) if not a.only else set(a.only.split(","))
    if not parts <= set(PARTS):
        ap.error(f"--only {a.only}: each part must be one of {', '.join(PARTS)}")

    info = machine_info()
    before = load_avg()
    rep = Report()
    tmp = Path(tempfile.mkdtemp(prefix="quadwind-bench-"))
    try:
        qw_sps = bench_single(rep, K, a.quick) if parts & {"single", "peers"} else None
        if "duration" in parts:
            bench_duration(rep, K, a.quick)
        if "models" in parts and not a.no_models:
            bench_models(rep, K)
        if "cli" in parts:
            bench_cli(rep, K, a.quick, tmp)
        if "cold" in parts and not (a.quick or a.no_cold):
            bench_cold(rep, H, tmp)
        if "batch" in parts:
            bench_batch(rep, K, H, a.quick, tmp)
        if "peers" in parts and not a.no_peers:
            bench_oracle(rep, K, a.quick)
            bench_rotorpy(rep, H, a.quick, qw_sps)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    loads = (before, load_avg())
    cmd = ["python", "bench/run.py", *argv]
    if a.save:
        cmd = [c for c in cmd if c not in ("--markdown",)]
        i = cmd.index("--save")
        del cmd[i : i + 2]
        blob = {"report": asdict(rep), "info": info, "cmd": cmd, "loads": loads}
        Path(a.save).write_text(json.dumps(blob, indent=1))
    print(out(rep, info, cmd, loads))
    return 0


if __name__ == "__main__":
    sys.exit(main())
