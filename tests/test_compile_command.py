"""The flight kernel's compile, said apart from the flight, and ``quadwind compile``.

The commands run in fresh processes over an empty ``QUADWIND_CACHE_DIR`` (what a first run of
a combination meets) with short flights; the compiles are of combinations the rest of the
suite flies too (paper-s1 with rsmc and pd, motor-failure).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

NOTICE = "quadwind: compiling flight kernels"
SHORT = ["--set", "simulation.duration=1.0"]


def _quadwind(cache, *argv, **env):
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(cache), QUADWIND_SERVER="off", **env)
    return subprocess.run(
        [sys.executable, "-m", "quadwind", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )


def _kernel_files(cache):
    d = cache / "kernels" / "combinations"
    return sorted(p.name for p in d.rglob("*") if p.is_file()) if d.is_dir() else []


def test_a_first_run_reports_its_compile_apart_from_its_flight(tmp_path):
    cache = tmp_path / "cache"
    first = _quadwind(cache, "run", "paper-s1", "--set", "controller.kind=pd", *SHORT,
                      "--out", str(tmp_path / "first"))  # fmt: skip
    assert first.returncode in (0, 3), first.stderr[-2000:]  # PD diverges in paper-s1
    assert NOTICE in first.stderr
    lines = first.stdout.splitlines()
    said = [ln for ln in lines if "compiled the flight kernel in" in ln]
    assert len(said) == 1 and "(once for this combination of models)" in said[0], lines
    meta = json.loads((tmp_path / "first" / "meta.json").read_text())
    assert meta["compile_s"] > 1.0  # a compile takes seconds, a one-second flight far less
    assert 0 < meta["flight_s"] < meta["compile_s"]
    assert meta["compile_s"] + meta["flight_s"] == pytest.approx(meta["wall_time_s"], abs=1e-5)
    # the headline's time is the flight's own, not the compile's
    rows_in = float(lines[0].split(" rows in ")[1].split(" s ")[0])
    assert rows_in == pytest.approx(meta["flight_s"], abs=1e-3)

    again = _quadwind(cache, "run", "paper-s1", "--set", "controller.kind=pd", *SHORT,
                      "--out", str(tmp_path / "again"))  # fmt: skip
    assert again.returncode == first.returncode, again.stderr[-2000:]
    assert NOTICE not in again.stderr
    assert "compiled the flight kernel" not in again.stdout
    meta2 = json.loads((tmp_path / "again" / "meta.json").read_text())
    assert meta2["compile_s"] < meta["compile_s"] / 4  # a load from numba's cache
    for name in ("timeseries.parquet", "metrics.json"):  # timing alone: the same flight
        assert (tmp_path / "first" / name).read_bytes() == (tmp_path / "again" / name).read_bytes()


def test_compile_fills_an_empty_cache_in_parallel_and_the_runs_after_it_compile_nothing(
    tmp_path,
):
    cache = tmp_path / "cache"
    p = _quadwind(cache, "compile", "paper-s1", "hover", "--jobs", "2")
    assert p.returncode == 0, p.stderr[-2000:]
    lines = p.stdout.splitlines()
    assert lines[0].startswith("compiling 2 flight kernels in 2 processes"), lines
    done = [ln for ln in lines if ln.strip().startswith("compiled in ")]
    assert len(done) == 2, lines
    assert any("paper-s1 (rsmc, circle" in ln for ln in done)
    assert any("hover (none, hover" in ln for ln in done)
    assert lines[-1].startswith("2 flight kernels: 2 compiled in "), lines
    assert lines[-1].endswith(", 0 already cached"), lines

    # the same combination by another route (a TOML file, an override that changes no type)
    again = _quadwind(cache, "compile", "paper-s1", "--set", "aero.scale=0.5")
    assert again.returncode == 0, again.stderr[-2000:]
    assert "already cached: paper-s1 --set aero.scale=0.5 (rsmc" in again.stdout
    assert again.stdout.splitlines()[-1] == "1 flight kernel: 0 compiled, 1 already cached"

    run = _quadwind(cache, "run", "hover", *SHORT, "--out", str(tmp_path / "run"))
    assert run.returncode in (0, 3), run.stderr[-2000:]
    assert NOTICE not in run.stderr
    assert "compiled the flight kernel" not in run.stdout


def test_compile_flies_each_kernel_once_whatever_the_configs_that_share_it(tmp_path):
    from quadwind.runs.precompile import Job, kernels, processes

    found = kernels(
        [
            Job("paper-s1"),
            Job("paper-s1", ("simulation.seed=7", "aero.scale=0.2")),
            Job("paper-s1", ("controller.kind=pd",)),
            # the same module, other signatures: the event code compiles in with a gust,
            # a hexarotor's tuples have six rotors
            Job("paper-s1", ("gusts=[{start = 1.0, duration = 1.0, amplitude = 1.0}]",)),
            Job("motor-failure"),
        ]
    )
    assert [k.jobs for k in found] == [2, 1, 1, 1]
    assert [k.shown for k in found] == [
        "paper-s1",
        "paper-s1 --set controller.kind=pd",
        "paper-s1 --set gusts=[{start = 1.0, duration = 1.0, amplitude = 1.0}]",
        "motor-failure",
    ]
    assert "gusts" in found[2].models and "gusts" not in found[0].models
    assert found[3].models.endswith("6 rotors, faults")
    # the loop is one generated module for every law called by address; what compiles apart
    # is the law of each structure: rsmc's quadrotor law (two signatures of the loop, one
    # worker), pd's, and rsmc's hexarotor law (its vehicle model has six rotors)
    loops = {k.module.split()[0] for k in found}
    assert len(loops) == 1 and all(k.module.split()[1].startswith("law_") for k in found)
    assert found[0].module == found[2].module
    assert len({found[0].module, found[1].module, found[3].module}) == 3
    for k in found:  # as in an empty cache
        k.cached = False
    assert processes(found, 8) == 3 and processes(found, 1) == 1


def test_the_default_compile_covers_every_builtin_scenario_and_the_reproduction():
    from quadwind.config import builtin_names
    from quadwind.runs.precompile import builtin_jobs
    from quadwind.runs.reproduce.league import CONTROLLERS as LEAGUE
    from quadwind.runs.reproduce.plan import CONTROLLERS, VARIANTS

    jobs = builtin_jobs()
    assert {j.source for j in jobs if not j.sets} >= set(builtin_names())
    kinds = {s.split("=")[1] for j in jobs for s in j.sets if s.startswith("controller.kind=")}
    assert kinds >= set(CONTROLLERS) | set(LEAGUE)
    # every reading's overrides (a seed, a step, a duration change no kernel)
    for over, _, _ in VARIANTS.values():
        assert any(all(f"{k}=" in " ".join(j.sets) for k in over) for j in jobs), over
    assert not any(s.startswith("simulation.") for j in jobs for s in j.sets)


@pytest.mark.parametrize(
    "argv, says",
    [
        (["paper-s1", "nosuch-scenario"], "nosuch-scenario"),
        (["paper-s1", "--set", "controller.kind=nosuch"], "controller.kind"),
        (["paper-s1", "--set", "nosuch.key=1"], "nosuch"),
        (["--set", "controller.kind=pd"], "--set controller.kind=pd: applies to the SCENARIO"),
        (["paper-s1", "--jobs", "-1"], "--jobs -1: must be >= 0"),
        (["paper-s1", "--plugin", "nosuch.py"], "nosuch.py"),
    ],
)
def test_compile_refuses_bad_input_in_one_line_before_anything_compiles(tmp_path, argv, says):
    cache = tmp_path / "cache"
    p = _quadwind(cache, "compile", *argv)
    assert p.returncode == 2, (p.stdout, p.stderr)
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert p.stdout == ""
    assert _kernel_files(cache) == []  # not even a generated module


def test_compile_with_the_jit_off_compiles_nothing(tmp_path):
    cache = tmp_path / "cache"
    p = _quadwind(cache, "compile", "paper-s1", NUMBA_DISABLE_JIT="1")
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines()[-1] == "1 flight kernel: 0 compiled, 1 already cached"
    run = _quadwind(
        cache, "run", "paper-s1", "--set", "simulation.duration=0.02",
        "--out", str(tmp_path / "run"), NUMBA_DISABLE_JIT="1",
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["compile_s"] == 0
    assert meta["flight_s"] == pytest.approx(meta["wall_time_s"], abs=1e-5)


def test_a_batch_reports_its_compile_apart_from_its_flights(tmp_path):
    from quadwind.cli import main

    out = tmp_path / "batch"
    code = main(
        ["batch", "paper-s1", *SHORT, "--runs", "3", "--threads", "2", "--out", str(out),
         "--no-progress"]
    )  # fmt: skip
    assert code == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["compile_s"] >= 0 and meta["flight_s"] > 0
    assert meta["compile_s"] + meta["flight_s"] == pytest.approx(meta["wall_time_s"], abs=1e-5)


def test_the_compile_wait_has_one_figure_in_the_notice_and_every_page_that_gives_it():
    from quadwind.address import LAW_COMPILE_WAIT
    from quadwind.dispatch import COMPILE_WAIT, COMPILING

    figure = re.match(r"\d+-\d+ s", COMPILE_WAIT).group(0)
    law = re.match(r"\d+-\d+ s", LAW_COMPILE_WAIT).group(0)
    assert figure in COMPILING
    root = Path(__file__).resolve().parents[1]
    for page in ("README.md", "docs/extending.md", "docs/performance.md"):
        text = " ".join((root / page).read_text().split())
        assert f"{figure} of CPU" in text, page
        assert f"{law} of CPU" in text, page  # a controller law's own compile
        assert "bench/compile_wait.py" in text, page  # the command that measures it
        # no other figure for a new combination's compile
        assert not re.search(r"compile of about \d+-\d+ s|\b30-60 s\b", text), page


class _Stop(Exception):
    """Raised by a stand-in of ``precompile.ahead``: the command stops where it compiles."""


def _stop_at_ahead(monkeypatch) -> dict:
    from quadwind.runs import precompile

    seen: dict = {}

    def ahead(jobs, workers=0, log=None):
        seen.update(jobs=list(jobs), workers=workers)
        raise _Stop

    monkeypatch.setattr(precompile, "ahead", ahead)
    return seen


def test_reproduce_compiles_its_kernels_ahead_before_any_flight(tmp_path, monkeypatch):
    from quadwind import sim
    from quadwind.runs.precompile import reproduce_jobs
    from quadwind.runs.reproduce import reproduce

    seen = _stop_at_ahead(monkeypatch)
    monkeypatch.setattr(sim, "simulate", lambda *a, **k: pytest.fail("a flight came first"))
    with pytest.raises(_Stop):
        reproduce(tmp_path / "r", quick=True, jobs=2, progress=False)
    assert seen["workers"] == 2
    assert seen["jobs"] == reproduce_jobs(quick=True, seed=1)


def test_a_local_sweep_compiles_its_points_kernels_ahead_before_its_cluster_starts(
    tmp_path, monkeypatch
):
    from quadwind.runs import sweep
    from quadwind.runs.sweep import execute

    seen = _stop_at_ahead(monkeypatch)
    monkeypatch.setattr(execute, "connect", lambda *a, **k: pytest.fail("the cluster came first"))
    study = tmp_path / "s.toml"
    study.write_text(
        '[study]\nname = "two-kernels"\nbase = "paper-s1"\nseeds = 2\n\n'
        '[study.set]\n"simulation.duration" = 1.0\n\n'
        '[grid]\nwind.speed = [4.0, 12.0]\ncontroller.kind = ["rsmc", "pd"]\n'
    )
    with pytest.raises(_Stop):
        sweep.run_sweep(str(study), tmp_path / "out", workers=2, progress=False, log=print)
    assert seen["workers"] == 2
    # four points, two kernels: the wind speeds differ in a number only
    kinds = [j.data["controller"]["kind"] for j in seen["jobs"]]
    assert sorted(kinds) == ["pd", "rsmc"]


def test_compiling_ahead_takes_the_kernels_side_by_side_and_leaves_one_to_its_flight(tmp_path):
    code = (
        "from quadwind.runs.precompile import Job, ahead, kernels\n"
        "one = [Job('paper-s1')]\n"
        "assert ahead(one, 2, print) == 0.0\n"  # one kernel: no process would gain
        "assert not kernels(one)[0].cached\n"
        "two = one + [Job('paper-s1', ('controller.kind=pd',))]\n"
        "ahead(two, 2, print)\n"
        "print('cached after:', [k.cached for k in kernels(two)])\n"
    )
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(tmp_path / "cache"))
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900
    )
    assert p.returncode == 0, p.stderr[-2000:]
    lines = p.stdout.splitlines()
    assert lines[0].startswith("quadwind: compiling 2 flight kernels in 2 processes before"), lines
    assert lines[1].startswith("quadwind: compiled 2 flight kernels in "), lines
    assert lines[2] == "cached after: [True, True]"


def test_a_script_without_a_main_guard_is_not_run_again_by_the_compiles_ahead(tmp_path):
    script = tmp_path / "mine.py"
    script.write_text(
        "from quadwind.runs.precompile import Job, ahead\n"
        "print('the script ran')\n"
        "two = [Job('paper-s1'), Job('paper-s1', ('controller.kind=pd',))]\n"
        "print('ahead:', ahead(two, 2, print))\n"
    )
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(tmp_path / "cache"))
    p = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=600
    )
    assert p.returncode == 0, p.stderr[-2000:]
    # its flights compile as they come, as before: no worker imported the script again
    assert p.stdout.splitlines() == ["the script ran", "ahead: 0.0"], p.stdout


@pytest.mark.parametrize("to", ["group", "command"])
def test_ctrl_c_stops_the_compiles_at_once_with_one_line_and_no_worker_left(tmp_path, to):
    import time

    env = dict(os.environ, QUADWIND_CACHE_DIR=str(tmp_path / "cache"), QUADWIND_SERVER="off")
    p = subprocess.Popen(
        [sys.executable, "-m", "quadwind", "compile", "paper-s1", "hover", "--jobs", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own process group, as a terminal's Ctrl-C reaches it
        # a terminal's process gets SIGINT; one started in the background of a shell script
        # (as this suite may be) ignores it from birth, and then so does the command, rightly
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert p.stdout.readline().startswith("compiling 2 flight kernels in 2 processes")
        time.sleep(3.0)  # the workers started and compile (10 s and more each)
        t0 = time.perf_counter()
        # a terminal's Ctrl-C reaches the workers too; a supervisor's SIGINT the command alone
        (os.killpg if to == "group" else os.kill)(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=120)
        took = time.perf_counter() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, (out, err)
    assert err.strip() == "quadwind: interrupted", err
    assert took < 5.0  # not after the workers' compiles
    # every process of the group goes (the pool's helpers once init has reaped them)
    for _ in range(20):
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.5)
    else:
        pytest.fail("a process of the command outlived it by 10 s")


def test_a_reproduction_run_keeps_its_compile_apart_in_its_meta(tmp_path, monkeypatch):
    from quadwind import sim
    from quadwind.runs import reproduce as rp

    spec = rp.plan(1, quick=True)[0]
    real = sim.simulate

    def compiled_first(cfg):  # as a first flight of its combination: the compile timed apart
        res = real(cfg)
        res.timing = {"compile_s": 12.5, "compile": "compiled", "flight_s": res.wall_time}
        res.wall_time += 12.5
        return res

    monkeypatch.setattr(sim, "simulate", compiled_first)
    rp.execute(spec, tmp_path)
    meta = json.loads((tmp_path / spec.run_id / "meta.json").read_text())
    assert meta["compile_s"] == 12.5
    assert meta["compile_s"] + meta["flight_s"] == pytest.approx(meta["wall_time_s"], abs=1e-5)
