"""Gain tuning: the search touches only the gains, best.toml reruns the best trial, resume."""

from __future__ import annotations

import json
import math

import pytest

import quadwind
from quadwind.runs import tune as tune_mod
from quadwind.runs.tune import Objective, TuneSpec

optuna = pytest.importorskip("optuna")
pytest.importorskip("matplotlib")

# short flights: the objective's window (t >= 20 s) must not be empty
SETS = ["simulation.duration=24", "simulation.dt=0.002", "wind.speed_factor=0.5"]


@pytest.fixture(scope="module")
def base():
    return quadwind.load("paper-s1", SETS)


def spec(**kw):
    d = dict(scenario="paper-s1", controller="rsmc", trials=4, seeds=2, heldout=2, sets=SETS)
    d.update(kw)
    return TuneSpec(**d)


@pytest.fixture(scope="module")
def tuned(base, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "t"
    summary = tune_mod.tune(base, spec(), out)
    return out, summary


def test_tune_writes_its_files_and_the_first_trial_is_the_default(tuned, base):
    out, summary = tuned
    for name in ("best.toml", "trials.csv", "history.png", "optuna.db", "tune.json"):
        assert (out / name).stat().st_size > 0, name
    study = optuna.load_study(study_name=tune_mod.STUDY, storage=f"sqlite:///{out / 'optuna.db'}")
    first = study.trials[0].params
    for k, v in first.items():
        assert v == pytest.approx(sum(getattr(base.rsmc, k)) / 3)
    assert summary["train_score"] <= study.trials[0].value
    meta = json.loads((out / "tune.json").read_text())
    assert meta["status"] == "done" and meta["n_trials"] == 4


def test_best_toml_reruns_the_best_trial_exactly(tuned):
    out, summary = tuned
    cfg = quadwind.load(str(out / "best.toml"))
    score, _, _ = tune_mod.evaluate(cfg, spec(), 0, 2)
    assert score == summary["train_score"]  # bit for bit: same config, same seeds
    for k, v in summary["best_params"].items():
        assert getattr(cfg.rsmc, k) == (v, v, v)


def test_tuning_changes_only_the_controller_section(tuned, base):
    out, _ = tuned
    best = quadwind.load(str(out / "best.toml"))
    a, b = base.to_dict(), best.to_dict()
    assert {k for k in a if a[k] != b.get(k)} <= {"rsmc"}
    moved = base.replace(**{"vehicle.mass": base.vehicle.mass * 1.1})
    with pytest.raises(quadwind.ConfigError, match=r"tuning changed \[vehicle\]"):
        tune_mod.check_only_gains(base, moved, "rsmc")


def test_resume_continues_without_flying_finished_trials_again(base, tmp_path):
    out = tmp_path / "r"
    tune_mod.tune(base, spec(trials=2, heldout=0), out)
    st = optuna.load_study(study_name=tune_mod.STUDY, storage=f"sqlite:///{out / 'optuna.db'}")
    before = {t.number: (t.datetime_start, t.value) for t in st.trials}
    before_files = [p.name for p in out.iterdir()]
    # a trial cut off by kill -9: asked, never told
    cut = st.ask()
    cut.suggest_float("eta_p", 0.05, 20.0, log=True)
    # resume must say the settings differ when they do, and write nothing
    with pytest.raises(quadwind.ConfigError, match=r"other settings \(seeds 2, now 3\)"):
        tune_mod.tune(base, spec(trials=3, heldout=0, seeds=3), out, resume=True)
    assert sorted(p.name for p in out.iterdir()) == sorted(n for n in before_files)
    with pytest.raises(quadwind.ConfigError, match="other settings"):
        tune_mod.tune(base, spec(trials=3, heldout=1), out, resume=True)
    tune_mod.tune(base, spec(trials=3, heldout=0), out, resume=True)  # more trials: allowed
    st = optuna.load_study(study_name=tune_mod.STUDY, storage=f"sqlite:///{out / 'optuna.db'}")
    states = [t.state.name for t in st.trials]
    assert states.count("FAIL") == 1 and states.count("RUNNING") == 0
    assert states.count("COMPLETE") == 3
    for t in st.trials:
        if t.number in before and t.state.name == "COMPLETE":
            assert (t.datetime_start, t.value) == before[t.number]  # not flown again
    # the cut trial's point is flown again first
    rerun = [t for t in st.trials if t.number > cut.number]
    assert rerun and rerun[0].params["eta_p"] == cut.params["eta_p"]


def test_a_resumed_study_does_not_propose_the_first_sessions_points_again(base, tmp_path):
    # its sampler, seeded as the first session's, flew trial 1's gains again as trial 2
    out = tmp_path / "r"
    tune_mod.tune(base, spec(trials=2, heldout=0, seeds=1), out)
    tune_mod.tune(base, spec(trials=3, heldout=0, seeds=1), out, resume=True)
    st = optuna.load_study(study_name=tune_mod.STUDY, storage=f"sqlite:///{out / 'optuna.db'}")
    first, resumed = st.trials[1].params, st.trials[2].params
    assert first.keys() == resumed.keys() and all(first[k] != resumed[k] for k in first)


def test_a_used_folder_is_refused_without_resume(base, tmp_path):
    (tmp_path / "mine.txt").write_text("not ours\n")
    with pytest.raises(quadwind.ConfigError, match="exists and is not empty"):
        tune_mod.tune(base, spec(), tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]
    with pytest.raises(quadwind.ConfigError, match="no tuning study"):
        tune_mod.tune(base, spec(), tmp_path, resume=True)
    # a file, or an empty path, is named as what it is
    with pytest.raises(quadwind.ConfigError, match="mine.txt: exists and is not a directory"):
        tune_mod.tune(base, spec(), tmp_path / "mine.txt")
    with pytest.raises(quadwind.ConfigError, match="--out '': an empty path"):
        tune_mod.tune(base, spec(), "")
    assert (tmp_path / "mine.txt").read_text() == "not ours\n"


def test_objective_scores_and_refusals():
    ob = Objective(effort_weight=0.5, diverged=100.0)
    ok = {"status": "ok", "rms_pos_after20": 2.0, "power_ratio": 1.2, "diverged_at": math.nan}
    assert ob.score(ok, 100.0) == pytest.approx(2.6)
    early = {**ok, "status": "diverged", "diverged_at": 10.0}
    late = {**ok, "status": "diverged", "diverged_at": 90.0}
    assert ob.score(early, 100.0) == pytest.approx(190.0)
    assert ob.score(late, 100.0) == pytest.approx(110.0)
    with pytest.raises(quadwind.ConfigError, match="objective.metric = 'rms'"):
        Objective(metric="rms")
    with pytest.raises(quadwind.ConfigError, match="objective.effort_weight = -1"):
        Objective(effort_weight=-1)
    with pytest.raises(quadwind.ConfigError, match="tune --trials 0: allowed"):
        spec(trials=0)


def test_search_space_refuses_a_gain_the_controller_does_not_have(base):
    with pytest.raises(quadwind.ConfigError, match=r"tune.space.mass: not a gain of \[rsmc\]"):
        tune_mod.search_space(base, {"mass": (0.1, 1.0, "log")})
    with pytest.raises(quadwind.ConfigError, match=r"tune.space.eta_p = \[2.0, 1.0"):
        tune_mod.search_space(base, {"eta_p": (2.0, 1.0, "log")})


def test_a_flight_too_short_for_the_objective_is_refused_before_any(tmp_path, capsys, monkeypatch):
    flown = []
    monkeypatch.setattr(tune_mod, "simulate_batch", lambda *a, **k: flown.append(1))
    from quadwind.cli import main

    out = tmp_path / "t1"
    args = ["tune", "paper-s1", "--controller", "pd", "--set", "simulation.duration=2"]
    args += ["--trials", "3", "--seeds", "1", "--heldout", "1", "--out", str(out)]
    assert main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "simulation.duration = 2:" in err and "rms_pos_after20" in err and ">= 20 s" in err
    assert not out.exists() and not flown
    # a metric without a window needs no minimum; a windowed effort metric does
    short = quadwind.load("paper-s1", ["simulation.duration=2"])
    tune_mod.check_duration(short, Objective(metric="final_pos_err"))
    tune_mod.check_duration(quadwind.load("paper-s1", ["simulation.duration=20"]), Objective())
    with pytest.raises(quadwind.ConfigError, match="objective.effort_metric peak_rotor_after20"):
        tune_mod.check_duration(
            short, Objective(metric="final_pos_err", effort_metric="peak_rotor_after20")
        )


@pytest.mark.parametrize(
    "option, value, allowed",
    [
        ("--seeds", "1000001", "from 1 to 1,000,000 (flights per trial)"),
        ("--heldout", "1000001", "from 0 to 1,000,000 (flights of the held-out check)"),
        ("--trials", str(tune_mod.MAX_TRIALS + 1), "from 1 to 100,000"),
    ],
)
def test_too_many_flights_or_trials_are_refused_before_anything_is_written(
    tmp_path, capsys, monkeypatch, option, value, allowed
):
    # --seeds 99999999 was refused by the first batch, after optuna.db and tune.json were
    # written ('status: running'), and --resume of that folder failed the same way
    flown = []
    monkeypatch.setattr(tune_mod, "simulate_batch", lambda *a, **k: flown.append(1))
    from quadwind.cli import main

    out = tmp_path / "t"
    args = ["tune", "paper-s1", "--controller", "pd", "--trials", "2", "--seeds", "1"]
    assert main([*args, option, value, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == f"quadwind: error: tune {option} {value}: allowed: an integer {allowed}\n"
    assert not out.exists() and not flown


def test_a_plugin_raising_in_flight_stops_the_tuning_in_one_line(
    base, tmp_path, capsys, monkeypatch
):
    from quadwind.cli import main

    real = tune_mod.simulate_batch

    def raising(cfg, n, **kw):  # the last flight's plug-in raised (status "error")
        res = real(cfg, n, **kw)
        res.metrics["status"][-1], res.metrics["diverged_at"][-1] = "error", 0.049
        res.metrics["reason"][-1] = "plug-in p.py: trajectory model 'p': its code raised Oops"
        return res

    monkeypatch.setattr(tune_mod, "simulate_batch", raising)
    args = ["tune", "paper-s1", *(a for s in SETS for a in ("--set", s)), "--controller", "pd"]
    args += ["--trials", "2", "--seeds", "2", "--heldout", "1", "--out", str(tmp_path / "t")]
    assert main([*args, "--no-progress"]) == 3  # was 0: "best of 2 trials", no word of it
    # on a cold cache the first flight says "compiling flight kernels" first
    err = "".join(
        ln for ln in capsys.readouterr().err.splitlines(True) if "compiling flight" not in ln
    )
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "tune: run 1 stopped by an error after t = 0.0490 s: plug-in p.py:" in err
    assert not (tmp_path / "t" / "best.toml").exists()


def test_the_command_says_when_the_defaults_beat_the_best_trial_on_held_out_runs(
    tmp_path, capsys, monkeypatch
):
    # best.toml was written with no word that its gains scored worse than the defaults
    from quadwind.cli import main

    def printed(best: float, default: float) -> str:
        held = [
            {"score": x, "n_ok": 8, "n": 8, "median_rms_pos_after20": 1.0} for x in (best, default)
        ]
        summary = {"n_trials": 2, "best_trial": 1, "train_score": 1.5, "best_params": {"k": 1.0}}
        summary.update(heldout_best=held[0], heldout_default=held[1])
        monkeypatch.setattr(tune_mod, "tune", lambda *a, **k: summary)
        args = ["tune", "paper-s1", "--controller", "pd", "--trials", "2", "--seeds", "3"]
        assert main([*args, "--out", str(tmp_path / "t"), "--no-progress"]) == 0
        return capsys.readouterr().out

    worse = printed(2.163, 2.005)
    assert "the default gains score better on the held-out runs (2.005 < 2.163)" in worse
    assert "fits its 3 training seeds" in worse
    assert "the default gains score better" not in printed(1.9, 2.005)
