"""``tune``: one tune at a time in a folder, files it cannot read, a full disk, the bounds.

Most tests fly nothing: :func:`quadwind.runs.tune.simulate_batch` is replaced by a stand-in
that scores each run from its gains and records which runs were asked for.  The lock test
runs a real tune in a child process, and the full-disk test one whose files may not grow
past 48 KiB (``RLIMIT_FSIZE``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

from quadwind.cli import main
from quadwind.runs import tune as tune_mod

optuna = pytest.importorskip("optuna")
pytest.importorskip("matplotlib")

ARGS = ["tune", "hover", "--controller", "pd-ff", "--seeds", "2", "--heldout", "3"]
ARGS += ["--no-progress", "--set", "simulation.duration=0.05"]


@pytest.fixture
def objective(tmp_path):
    # hover's 0.05-s flights: a metric without the 20-s window
    f = tmp_path / "objective.toml"
    f.write_text('[objective]\nmetric = "final_pos_err"\n')
    return str(f)


@pytest.fixture
def flights(monkeypatch):
    """The runs each batch of the tune asked for, as ``(start, n)``; nothing is flown."""
    asked = []

    def fake(cfg, n, seed=None, *, start=0, threads=0, **kw):
        asked.append((start, n))
        kp = cfg.models["pd-ff"].Kp[0]
        m = {
            "run": list(range(start, start + n)),
            "status": ["ok"] * n,
            "diverged_at": [float("nan")] * n,
            "reason": [""] * n,
            "final_pos_err": [abs(kp - 1.0) + 0.01 * r for r in range(n)],
            "power_ratio": [1.0] * n,
            "rms_pos_after20": [float("nan")] * n,
        }
        return SimpleNamespace(metrics=m)

    monkeypatch.setattr(tune_mod, "simulate_batch", fake)
    return asked


def _tune(out, objective, *extra):
    return main([*ARGS, "--objective", objective, "--out", str(out), *extra])


def _one_line(capsys, *words, code=2):
    err = capsys.readouterr().err
    assert err.startswith("quadwind: error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    return err


def test_held_out_runs_are_disjoint_from_the_training_runs(tmp_path, objective, flights, capsys):
    # the held-out check flying runs 0.. (the training runs) would praise gains for the
    # seeds they were fitted to; nothing held that
    assert _tune(tmp_path / "t", objective, "--trials", "3") == 0, capsys.readouterr().err
    training = {r for start, n in flights[:3] for r in range(start, start + n)}
    heldout = {r for start, n in flights[3:] for r in range(start, start + n)}
    assert training == {0, 1} and len(flights) == 5  # 3 trials, then best and default
    assert len(heldout) == 3 and not training & heldout, (training, heldout)
    assert all(n == 3 for _, n in flights[3:])


@pytest.mark.parametrize(
    "text, why",
    [
        (b"\xff\xfe garbage", "not UTF-8 text"),
        (b'{"spec": {"scenario": "hover", ', "not JSON"),
        (b'["a list"]', "no tune's record in it"),
        (b'{"spec": "hover"}', "no tune's record in it"),
    ],
    ids=["not-utf8", "cut-off", "a-list", "no-spec"],
)
def test_a_corrupt_tune_json_is_one_line_naming_it(tmp_path, objective, flights, capsys, text, why):
    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "2") == 0
    capsys.readouterr()
    (out / "tune.json").write_bytes(text)
    assert _tune(out, objective, "--trials", "3", "--resume") == 2
    _one_line(capsys, f"{out / 'tune.json'}: ", why)
    assert (out / "tune.json").read_bytes() == text  # untouched


@pytest.mark.parametrize("damage", ["garbage", "truncated", "no-study"])
def test_a_corrupt_optuna_db_is_one_line_naming_it(tmp_path, objective, flights, capsys, damage):
    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "2") == 0
    capsys.readouterr()
    db = out / "optuna.db"
    if damage == "garbage":
        db.write_bytes(b"this is not a database\n" * 100)
    elif damage == "truncated":
        data = db.read_bytes()
        db.write_bytes(data[: len(data) // 3])
    else:
        import sqlite3

        db.unlink()
        sqlite3.connect(db).close()  # an empty SQLite file: a database, but no study
        db.write_bytes(b"")
    before = (out / "tune.json").read_bytes()
    n = len(flights)
    assert _tune(out, objective, "--trials", "3", "--resume") == 2
    _one_line(capsys, f"{db}: not a readable tuning study")
    assert (out / "tune.json").read_bytes() == before and len(flights) == n


CHILD = """
import resource, sys
from types import SimpleNamespace
from quadwind.cli import main
from quadwind.runs import tune

def fake(cfg, n, seed=None, *, start=0, threads=0, **kw):
    kp = cfg.models["pd-ff"].Kp[0]
    m = {"run": list(range(start, start + n)), "status": ["ok"] * n,
         "diverged_at": [float("nan")] * n, "reason": [""] * n,
         "final_pos_err": [abs(kp - 1.0)] * n, "power_ratio": [1.0] * n,
         "rms_pos_after20": [float("nan")] * n}
    return SimpleNamespace(metrics=m)

tune.simulate_batch = fake  # nothing is flown: no kernel to compile or cache
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.exit(main(sys.argv[2:]))
"""


def _full_disk(tmp_path, limit, args):
    """``quadwind args`` in a child whose files may not grow past ``limit`` bytes.

    A file reaching the limit fails with EFBIG ("File too large"), as one on a full disk
    does with ENOSPC (Python ignores SIGXFSZ).
    """
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    p = subprocess.run(
        [sys.executable, str(script), str(limit), *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    return p.returncode, p.stderr.strip()


def test_a_full_disk_while_the_database_is_made_leaves_no_half_made_database(
    tmp_path, objective, flights, capsys
):
    # an empty study's database is ~112 KiB: cut off at 48 KiB it was an OperationalError
    # with its SQL, and the half-made optuna.db stayed for a resume
    out = tmp_path / "t"
    code, err = _full_disk(
        tmp_path, 48 << 10, [*ARGS, "--trials", "2", "--objective", objective, "--out", str(out)]
    )
    assert code == 1, err
    assert err.count("\n") == 0 and f"{out / 'optuna.db'}: cannot write the tuning study" in err
    assert "SELECT" not in err and "INSERT" not in err and "CREATE" not in err, err
    assert sorted(f.name for f in out.iterdir()) == [".quadwind.json", "tune.json"]
    # the resume starts the study afresh: nothing half-made is trusted
    assert _tune(out, objective, "--trials", "2", "--resume") == 0, capsys.readouterr().err
    meta = json.loads((out / "tune.json").read_text())
    assert meta["status"] == "done" and meta["n_trials"] == 2


def test_a_full_disk_during_the_trials_is_one_line_and_the_finished_trials_resume(
    tmp_path, objective, flights, capsys
):
    # "internal error: StorageInternalError: An exception is raised during the commit. This
    # typically happens due to invalid data in the commit, e.g. exceeding max length."
    out = tmp_path / "t"
    args = [*ARGS, "--trials", "400", "--objective", objective, "--out", str(out)]
    code, err = _full_disk(tmp_path, 150 << 10, args)
    assert code == 1, err
    assert err.count("\n") == 0 and f"{out / 'optuna.db'}: cannot write the tuning study" in err
    assert "full" in err or "too large" in err.lower() or "I/O" in err, err
    study = optuna.load_study(study_name=tune_mod.STUDY, storage=f"sqlite:///{out / 'optuna.db'}")
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert 0 < len(done) < 400
    assert _tune(out, objective, "--trials", str(len(done) + 2), "--resume") == 0
    capsys.readouterr()
    assert json.loads((out / "tune.json").read_text())["n_trials"] == len(done) + 2


def test_a_second_tune_in_a_folder_where_one_runs_is_refused(tmp_path, objective):
    # the second tune --resume marked the first's running trial failed, and the first
    # died with UpdateFinishedTrialError at its next tell
    out = tmp_path / "t"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "quadwind", *ARGS, "--objective", objective, "--out", str(out)]
    first = subprocess.Popen(
        [*cmd, "--trials", "100000"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "tune.json").is_file():
            assert first.poll() is None, first.stderr.read()
            assert time.monotonic() < deadline, "the first tune did not start in 120 s"
            time.sleep(0.1)
        for extra in (["--resume"], []):
            try:
                second = subprocess.run(
                    [*cmd, "--trials", "100000", *extra],
                    capture_output=True,
                    text=True,
                    env=env,
                    timeout=60,
                    check=False,
                )
            except subprocess.TimeoutExpired:
                pytest.fail(f"a second tune {extra} ran beside the first")
            err = second.stderr.strip()
            assert second.returncode == 2 and err.count("\n") == 0, err
            assert "another quadwind tune is running in it" in err or not extra, err
            assert first.poll() is None, first.stderr.read()  # the first runs on
    finally:
        first.kill()
        first.wait()


@pytest.mark.parametrize(
    "bounds, words",
    [
        ([0, 5.0, "log"], "a log-scale bound must be > 0"),
        ([-1.0, 5.0, "log"], "a log-scale bound must be > 0"),
        ([5.0, 5.0, "log"], "low must be below high"),
        ([6.0, 5.0, "linear"], "low must be below high"),
        ([True, 5.0, "log"], "numbers"),
        ([1.0, "1e400", "log"], "numbers"),
        ([0.1, 1e300, "log"], "pd-ff.Kp = [1e+300"),
    ],
    ids=["log-zero", "log-negative", "equal", "inverted", "bool", "string", "out-of-range"],
)
def test_bad_bounds_are_refused_before_anything_is_written(
    tmp_path, capsys, flights, bounds, words
):
    f = tmp_path / "objective.toml"
    f.write_text(
        f'[objective]\nmetric = "final_pos_err"\n[tune.space]\nKp = {json.dumps(bounds)}\n'
    )
    out = tmp_path / "t"
    assert _tune(out, str(f)) == 2
    _one_line(capsys, "tune.space.Kp", words)
    assert not out.exists() and flights == []


def test_a_huge_integer_bound_is_refused_in_one_line(tmp_path, capsys, flights):
    f = tmp_path / "objective.toml"
    f.write_text(
        f'[objective]\nmetric = "final_pos_err"\n[tune.space]\nKp = [1, {10**400}, "log"]\n'
    )
    out = tmp_path / "t"
    assert _tune(out, str(f)) == 2
    _one_line(capsys, "tune.space.Kp", "numbers")
    assert not out.exists()


@pytest.mark.parametrize("value", ["5.0", '"1, 5, log"', "{low = 1}"])
def test_bounds_that_are_not_a_list_are_refused_in_one_line(tmp_path, capsys, flights, value):
    f = tmp_path / "objective.toml"
    f.write_text(f"[tune.space]\nKp = {value}\n")
    out = tmp_path / "t"
    assert _tune(out, str(f)) == 2
    _one_line(capsys, "tune.space.Kp", "allowed: [low, high, 'log' | 'linear']")
    assert not out.exists()


def test_a_resume_never_replaces_a_file_the_tune_did_not_write(
    tmp_path, objective, flights, capsys
):
    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "2") == 0, capsys.readouterr().err
    capsys.readouterr()
    mine = 'base = "paper-s1"  # my own notes, not the tune\'s\n'
    (out / "best.toml").write_text(mine)
    assert _tune(out, objective, "--trials", "3", "--resume") == 2
    _one_line(capsys, "best.toml", "was not written by this tune")
    assert (out / "best.toml").read_text() == mine
    # the tune's own files, unchanged, are replaced by a resume as before
    (out / "best.toml").unlink()
    assert _tune(out, objective, "--trials", "3", "--resume") == 0, capsys.readouterr().err
    assert "base" in (out / "best.toml").read_text()


def test_a_resume_of_a_folder_without_a_marker_replaces_none_of_its_files(
    tmp_path, objective, flights, capsys
):
    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "2") == 0, capsys.readouterr().err
    capsys.readouterr()
    (out / ".quadwind.json").unlink(missing_ok=True)  # as an older quadwind left it
    before = (out / "trials.csv").read_bytes()
    assert _tune(out, objective, "--trials", "3", "--resume") == 2
    _one_line(capsys, "was not written by this tune")
    assert (out / "trials.csv").read_bytes() == before


@pytest.mark.parametrize(
    "sql, why",
    [
        ("update trial_params set param_value = 1e308 * 10", "not a number within its bounds"),
        ("update trial_params set param_value = -1.0", "not a number within its bounds"),
        ("update trial_values set value = 'abc'", "score = 'abc': not a number"),
    ],
)
def test_a_resume_of_a_database_with_bad_values_is_one_line_naming_it(
    tmp_path, objective, flights, capsys, sql, why
):
    # an infinite gain was "internal error: ValueError: `nan` is invalid value" from
    # optuna's suggest_float, a text score a TypeError of '<' between float and str
    import sqlite3

    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "2") == 0, capsys.readouterr().err
    capsys.readouterr()
    db = out / "optuna.db"
    with sqlite3.connect(db) as con:
        con.execute(sql)
    con.close()
    before = {n: (out / n).read_bytes() for n in ("tune.json", "trials.csv", "best.toml")}
    n = len(flights)
    assert _tune(out, objective, "--trials", "4", "--resume") == 2
    _one_line(capsys, f"{db}: trial 0's ", why)
    assert len(flights) == n  # refused before any trial
    assert {n: (out / n).read_bytes() for n in before} == before


@pytest.mark.parametrize("cut", ["finished", "cut off"])
def test_a_resume_whose_database_is_missing_is_refused_when_trials_were_recorded(
    tmp_path, objective, flights, capsys, cut
):
    # the resume started a new study: a 300-trial trials.csv became 5 trials, and
    # best.toml, tune.json and history.png were replaced
    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "3") == 0, capsys.readouterr().err
    capsys.readouterr()
    if cut == "cut off":  # killed while it ran: tune.json says running, with no summary
        (out / "tune.json").write_text(json.dumps({**_marker(out), "status": "running"}))
    (out / "optuna.db").unlink()
    before = {n: (out / n).read_bytes() for n in ("tune.json", "trials.csv", "best.toml")}
    n = len(flights)
    assert _tune(out, objective, "--trials", "5", "--resume") == 2
    _one_line(capsys, f"{out / 'optuna.db'}: missing", "3 finished trials")
    assert len(flights) == n and not (out / "optuna.db").exists()
    assert {n: (out / n).read_bytes() for n in before} == before


def _marker(out) -> dict:
    meta = json.loads((out / "tune.json").read_text())
    return {"spec": meta["spec"], "n_trials": meta["n_trials"]}


def test_a_resume_of_a_tune_cut_off_before_its_first_trial_starts_its_study(
    tmp_path, objective, flights, capsys
):
    # tune.json is written before optuna.db is made: no trial was recorded, nothing is lost
    out = tmp_path / "t"
    assert _tune(out, objective, "--trials", "2") == 0, capsys.readouterr().err
    spec = json.loads((out / "tune.json").read_text())["spec"]
    for name in ("optuna.db", "best.toml", "trials.csv", "history.png"):
        (out / name).unlink()
    (out / "tune.json").write_text(json.dumps({"spec": spec, "status": "running"}))
    assert _tune(out, objective, "--trials", "2", "--resume") == 0, capsys.readouterr().err
    assert json.loads((out / "tune.json").read_text())["n_trials"] == 2


def test_best_toml_stays_toml_when_the_command_holds_a_newline(tmp_path, flights, capsys):
    # the command line is a comment at the top of best.toml: a newline in an argument (here
    # the objective file's name) ended the comment, and the rest was read as TOML
    import tomllib

    objective = tmp_path / "obj\n[wind]\nspeed = 99.0\x1b.toml"
    objective.write_text('[objective]\nmetric = "final_pos_err"\n')
    out = tmp_path / "t"
    assert _tune(out, str(objective), "--trials", "2") == 0, capsys.readouterr().err
    text = (out / "best.toml").read_text()
    assert tomllib.loads(text)["wind"]["speed"] != 99.0
    head = text.split("\n[", 1)[0]
    assert "\x1b" not in head and "obj\\x0a[wind]\\x0aspeed = 99.0\\x1b.toml" in head, head
