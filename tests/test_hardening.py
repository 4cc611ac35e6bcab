"""Outputs: no data loss, no silent overwrite, nothing left behind.

Each test reproduces a way output was once lost and fails on the code before its fix: files
we did not write are deleted or overwritten, a race loses a result, a
kill leaves a directory that cannot resume, a bad target fails after the flight with a
traceback, temporary folders stay behind.
"""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from quadwind import load, outdir, simulate
from quadwind.cli import main
from quadwind.config import ConfigError
from quadwind.output import atomic_dir, check_out, write_atomic, write_run

SHORT = ["--set", "simulation.duration=0.05"]


def run(out, *extra):
    return main(["run", "hover", *SHORT, "--out", str(out), *extra])


def leftovers(parent: Path, name: str) -> list:
    return [p.name for p in parent.iterdir() if p.name.startswith(f".{name}.")]


@pytest.fixture(scope="module")
def hover_result():
    return simulate(load("hover", ["simulation.duration=0.05"]))


# --------------------------------------------------------------------------------------
# reproduce keeps the user's files and resumes after a kill


@pytest.fixture(scope="module")
def forced_repro(tmp_path_factory):
    """``reproduce --quick --force`` into a user's directory that holds figures/mine.png."""
    d = tmp_path_factory.mktemp("repro") / "D"
    (d / "runs").mkdir(parents=True)
    (d / "figures").mkdir()
    (d / "figures" / "mine.png").write_bytes(b"user data")
    (d / "notes.txt").write_text("mine too")
    refused = main(["reproduce", "--quick", "--no-progress", "--jobs", "2", "--out", str(d)])
    assert (d / "figures" / "mine.png").read_bytes() == b"user data"
    code = main(
        ["reproduce", "--quick", "--no-progress", "--jobs", "2", "--force", "--out", str(d)]
    )
    return d, refused, code


def test_reproduce_refuses_a_foreign_directory_without_force(forced_repro, capsys):
    d, refused, _ = forced_repro
    assert refused == 2


def test_reproduce_with_force_never_deletes_files_it_did_not_write(forced_repro):
    d, _, code = forced_repro
    assert code == 0
    assert (d / "figures" / "mine.png").read_bytes() == b"user data"
    assert (d / "notes.txt").read_text() == "mine too"
    assert (d / "REPORT.md").is_file() and list((d / "figures").glob("fig4_path*"))
    marker = json.loads((d / ".quadwind.json").read_text())
    assert marker["state"] == "finished"
    assert "figures/mine.png" not in marker["files"] and "REPORT.md" in marker["files"]


def test_reproduce_resumes_after_a_kill_between_the_two_reports(forced_repro, capsys):
    d, _, _ = forced_repro
    # the state a kill after REPORT.md leaves: REPORT.html missing, marker not finished
    (d / "REPORT.html").unlink()
    marker = json.loads((d / ".quadwind.json").read_text())
    marker["state"] = "running"
    (d / ".quadwind.json").write_text(json.dumps(marker))
    capsys.readouterr()
    assert main(["reproduce", "--quick", "--no-progress", "--jobs", "2", "--out", str(d)]) == 0
    assert (d / "REPORT.html").is_file()
    assert "reused" in capsys.readouterr().out
    assert (d / "figures" / "mine.png").read_bytes() == b"user data"
    # finished now: a plain rerun is refused again
    assert main(["reproduce", "--quick", "--no-progress", "--out", str(d)]) == 2


def test_reproduce_force_never_overwrites_a_users_file_of_the_same_name(tmp_path, capsys):
    d = tmp_path / "D"
    d.mkdir()
    (d / "REPORT.md").write_text("my own report")
    assert main(["reproduce", "--quick", "--no-progress", "--force", "--out", str(d)]) == 2
    assert "REPORT.md" in capsys.readouterr().err
    assert (d / "REPORT.md").read_text() == "my own report"
    assert sorted(p.name for p in d.iterdir()) == ["REPORT.md"]


# --------------------------------------------------------------------------------------
# two runs into one --out


def test_a_directory_that_appeared_during_the_flight_is_not_replaced(tmp_path, hover_result):
    out = tmp_path / "D"
    # the second command's start check, while D did not exist yet (as in its own process)
    check_out(out)
    seen = dict(outdir._seen)
    write_run(out, hover_result)  # the first command finishes first
    first = (out / "meta.json").read_text()
    outdir._seen.update(seen)
    # the second one's final rename must not replace what the first one wrote, even with
    # --force: that D was not there when it checked
    with pytest.raises(ConfigError, match="another quadwind"):
        with atomic_dir(out, force=True) as tmp:
            (tmp / "meta.json").write_text("{}")
    assert (out / "meta.json").read_text() == first
    assert not leftovers(tmp_path, "D")


def test_two_threads_racing_for_one_out_one_wins_one_gets_a_clear_error(tmp_path):
    out = tmp_path / "D"
    barrier = threading.Barrier(2)
    results = {}

    def writer(i):
        try:
            with atomic_dir(out) as tmp:
                (tmp / "who").write_text(str(i))
                barrier.wait()  # both have checked and written before either renames
            results[i] = "ok"
        except ConfigError as exc:
            results[i] = str(exc)

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(r == "ok" for r in results.values()) == [False, True]
    winner = next(i for i, r in results.items() if r == "ok")
    assert (out / "who").read_text() == str(winner)
    assert "another" in next(r for r in results.values() if r != "ok")
    assert not leftovers(tmp_path, "D")


def test_a_writer_that_checked_an_absent_out_never_replaces_what_another_wrote(
    tmp_path, monkeypatch
):
    # the interleaving that made the test above fail once in a full run: the late writer
    # checked --out while it was absent, the other then claimed and filled it, and the late
    # one took the "replace what was checked" path and overwrote the other's result
    out = tmp_path / "D"
    real = outdir.unchanged
    first = threading.Event()
    done = threading.Event()

    def slow_unchanged(path):
        ok = real(path)
        if threading.current_thread().name == "late" and not first.is_set():
            first.set()
            done.wait(10)  # the other writer claims and fills --out meanwhile
        return ok

    monkeypatch.setattr(outdir, "unchanged", slow_unchanged)
    results = {}

    def writer(name):
        try:
            with atomic_dir(out) as tmp:
                (tmp / "who").write_text(name)
                if name == "early":
                    first.wait(10)  # start the swap after the late writer's first check
            results[name] = "ok"
        except ConfigError as exc:
            results[name] = str(exc)
        finally:
            if name == "early":
                done.set()

    threads = [threading.Thread(target=writer, args=(n,), name=n) for n in ("late", "early")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results["early"] == "ok"
    assert "another command wrote it first" in results["late"]
    assert (out / "who").read_text() == "early"
    assert not leftovers(tmp_path, "D")


def test_two_processes_into_one_out(tmp_path):
    out = tmp_path / "D"
    cmd = [sys.executable, "-m", "quadwind", "run", "hover", "--set"]
    cmd += ["simulation.duration=1", "--out", str(out), "--quiet"]
    procs = [subprocess.Popen([*cmd, "--seed", s], stderr=subprocess.PIPE) for s in "12"]
    codes = sorted(p.wait(timeout=300) for p in procs)
    errs = b"".join(p.stderr.read() for p in procs).decode()
    assert codes == [0, 2], errs
    assert "Traceback" not in errs and "--out" in errs
    assert (out / "meta.json").is_file()


# --------------------------------------------------------------------------------------
# sweep


def test_sweep_refuses_a_foreign_directory_and_a_file(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("do not touch")
    assert main(["sweep", "mass-dispersion", "--quick", "--out", str(mine)]) == 2
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["sweep", "mass-dispersion", "--quick", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert "not written by quadwind" in err and "not a directory" in err
    assert "Traceback" not in err


def test_sweep_force_into_a_foreign_directory_deletes_nothing_of_the_user(tmp_path):
    from quadwind.runs.sweep import load_study
    from quadwind.runs.sweep.execute import _prepare_dir

    study = load_study("mass-dispersion", quick=True)
    d = tmp_path / "mine"
    (d / "results").mkdir(parents=True)
    (d / "thesis.tex").write_text("do not touch")
    (d / "results" / "measured.parquet").write_bytes(b"user data")
    with pytest.raises(ConfigError, match="not written by quadwind"):
        _prepare_dir(d, study, False, 8)
    _prepare_dir(d, study, True, 8)
    assert (d / "thesis.tex").read_text() == "do not touch"
    assert (d / "results" / "measured.parquet").read_bytes() == b"user data"
    assert (d / "study.json").is_file()
    # a changed study with --force discards only our chunk files (those the sweep wrote:
    # journaled as written, not recognised by their names)
    ours = d / "results" / f"p00000-r000000-000007-{'0' * 16}.parquet"
    write_atomic(ours, lambda p: p.write_bytes(b"chunk"))
    other = load_study("mass-dispersion", quick=False)
    _prepare_dir(d, other, True, 8)
    assert not ours.exists()
    assert (d / "results" / "measured.parquet").exists() and (d / "thesis.tex").exists()


@pytest.mark.parametrize("name", ["figures/sweep_wind_speed.png", "figures/heatmap_success.svg"])
def test_sweep_force_never_overwrites_a_users_figure(name, tmp_path, capsys):
    d = tmp_path / "mine"
    (d / "figures").mkdir(parents=True)
    (d / name).write_text("mine")
    (d / "notes.txt").write_text("x")
    argv = ["sweep", "mass-dispersion", "--quick", "--out", str(d), "--force", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and name in err and "move it first" in err
    assert sorted(str(p.relative_to(d)) for p in d.rglob("*")) == ["figures", name, "notes.txt"]
    assert (d / name).read_text() == "mine"


def test_a_file_named_like_ours_is_ours_only_if_quadwind_wrote_it(tmp_path):
    def ours(rel):
        return rel.endswith(".png")

    d = tmp_path / "figs"
    d, foreign, _ = outdir.open_dir(d, "figures", None, ours=ours)
    write_atomic(d / "path.png", lambda p: p.write_text("ours"))
    outdir.finish_dir(d, "figures", foreign)
    # after a finished command, an unlisted file is the user's, though named like ours
    (d / "wind.png").write_text("the user's")
    with pytest.raises(ConfigError, match="wind.png, which quadwind did not write"):
        outdir.open_dir(d, "figures", None, ours=ours)
    (d / "wind.png").unlink()
    # a command killed after it wrote a file, before it finished: the file was journaled
    outdir.open_dir(d, "figures", None, ours=ours)
    write_atomic(d / "rotors.png", lambda p: p.write_text("ours, not in the marker yet"))
    # while a user's file dropped into the interrupted folder is not adopted for its name
    (d / "states.png").write_text("the user's")
    with pytest.raises(ConfigError, match="states.png, which quadwind did not write"):
        outdir.open_dir(d, "figures", None, ours=ours)
    (d / "states.png").unlink()
    _, foreign, _ = outdir.open_dir(d, "figures", None, ours=ours)
    assert foreign == set()


# --------------------------------------------------------------------------------------
# dangerous and unwritable targets, refused before the flight


@pytest.mark.parametrize(
    "target", [".", "..", "/", "~", "CWD_PARENT", "UNDER_FILE", "DANGLING", "LONG", "READONLY"]
)
def test_bad_targets_are_refused_before_the_flight(target, tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    flown = []
    monkeypatch.setattr("quadwind.sim.run_kernel", lambda *a, **k: flown.append(1))
    if target == "~":
        target = str(Path.home())
    elif target == "CWD_PARENT":
        target = str(tmp_path)
    elif target == "UNDER_FILE":
        (work / "f").write_text("x")
        target = "f/out"
    elif target == "DANGLING":
        os.symlink(work / "nowhere", work / "link")
        target = "link"
    elif target == "LONG":
        target = "a" * 250
    elif target == "READONLY":
        ro = work / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        if os.access(ro, os.W_OK) and os.geteuid() == 0:
            # root ignores the mode: a read-only bind mount is not available here, so
            # check through a file that cannot be a directory parent instead
            ro.chmod(0o755)
            (ro / "x").write_text("")
            target = "ro/x/y"
        else:
            target = "ro/out"
    before = sorted(p.name for p in work.rglob("*"))
    assert run(target) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadwind: error: --out") and err.count("\n") == 1, err
    assert not flown
    assert sorted(p.name for p in work.rglob("*")) == before


def test_stale_temp_folders_of_killed_runs_are_removed(tmp_path, hover_result):
    out = tmp_path / "D"
    # a killed run's temp folder: a dead PID, our marker, and only files it records
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".D.tmp-{dead.pid}-abcd1234"
    stale.mkdir()
    (stale / "timeseries.parquet").write_bytes(b"x" * 100)
    outdir.write_marker(stale, "run")
    old = tmp_path / f".D.old-{dead.pid}"
    old.mkdir()
    (old / ".quadwind.json").write_text('{"tool": "quadwind", "kind": "run", "files": []}')
    # not ours (no marker): kept
    foreign = tmp_path / f".E.tmp-{dead.pid}-x"
    foreign.mkdir()
    # marked, but holding a file its marker does not record (the user's, or a half-written
    # one: nothing tells them apart): kept
    unrecorded = tmp_path / f".F.tmp-{dead.pid}-abcd1234"
    unrecorded.mkdir()
    (unrecorded / ".quadwind.json").write_text('{"tool": "quadwind", "kind": "run", "files": []}')
    (unrecorded / "timeseries.parquet").write_bytes(b"x" * 100)
    write_run(out, hover_result)
    assert not stale.exists() and not old.exists()
    assert foreign.exists() and (unrecorded / "timeseries.parquet").exists()


def test_a_failure_after_the_flight_leaves_no_temp_folder(tmp_path, monkeypatch, capsys):
    out = tmp_path / "D"

    def fail(path, *a, **k):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr("quadwind.output.write_timeseries", fail)
    monkeypatch.delenv("QUADWIND_TRACEBACK", raising=False)
    assert main(["run", "hover", *SHORT, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and err.count("\n") == 1
    assert not out.exists() and not leftovers(tmp_path, "D")


# --------------------------------------------------------------------------------------
# sweep with a bad scheduler writes nothing


@pytest.mark.parametrize("scheduler", ["tcp://127.0.0.1:1", "notaurl"])
def test_bad_scheduler_writes_nothing(scheduler, tmp_path, capsys):
    out = tmp_path / "S"
    code = main(
        ["sweep", "mass-dispersion", "--quick", "--scheduler", scheduler, "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler" in err and "Traceback" not in err
    assert not out.exists()


# --------------------------------------------------------------------------------------
# umask, symlinked --out


def test_output_folders_follow_the_umask(tmp_path, hover_result):
    old = os.umask(0o022)
    try:
        write_run(tmp_path / "D", hover_result)
    finally:
        os.umask(old)
    assert (tmp_path / "D").stat().st_mode & 0o777 == 0o755


def test_symlinked_out_with_force_leaves_nothing_behind(tmp_path, hover_result):
    real = tmp_path / "real"
    write_run(real, hover_result)
    link = tmp_path / "link"
    link.symlink_to(real)
    write_run(link, hover_result, force=True)
    assert link.is_symlink() and (link / "meta.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def test_run_force_never_replaces_a_foreign_directory(tmp_path, capsys):
    out = tmp_path / "D"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert run(out, "--force") == 2
    assert (out / "keep.txt").read_text() == "mine"
    assert "not written by quadwind" in capsys.readouterr().err
    # a run directory of ours with a user's file added: --force refuses, names the file
    d = tmp_path / "R"
    assert run(d) == 0
    (d / "notes.txt").write_text("mine")
    assert run(d, "--force") == 2
    assert "notes.txt" in capsys.readouterr().err and (d / "notes.txt").exists()


# --------------------------------------------------------------------------------------
# the atomic writers


def test_write_atomic_keeps_the_old_file_when_the_writer_fails_halfway(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("old complete content\n")

    def half(p):
        Path(p).write_text("new, half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_atomic(path, half)
    assert path.read_text() == "old complete content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]


def test_atomic_dir_removes_its_temp_folder_when_the_block_fails(tmp_path):
    out = tmp_path / "D"
    with pytest.raises(RuntimeError):
        with atomic_dir(out) as tmp:
            (tmp / "timeseries.parquet").write_bytes(b"partial")
            assert tmp.parent == tmp_path and tmp.name.startswith(".D.tmp-")
            raise RuntimeError("writer failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
