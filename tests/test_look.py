"""Looking at runs: the run headline and metrics.json, ``plot``, ``compare``, ``animate``,
``vehicle``, ``tune`` from the command line, and the progress display."""

from __future__ import annotations

import io
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import quadwind
from quadwind.cli import main
from quadwind.metrics import HEADLINE, METRIC_UNITS

SHORT = ["--set", "simulation.duration=25", "--set", "simulation.log_every=10"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("look")
    a, b = root / "rsmc", root / "se3"
    assert main(["run", "paper-s1", *SHORT, "--out", str(a), "--quiet"]) == 0
    assert main(["run", "paper-s1", *SHORT, "--set", "controller.kind=se3", "--out", str(b)]) == 0
    return root, a, b


def test_run_prints_the_headline_and_writes_metrics_json(runs, capsys):
    root, _, _ = runs
    out = root / "printed"
    assert main(["run", "paper-s1", *SHORT, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    cfg = quadwind.load("paper-s1", ["simulation.duration=25", "simulation.log_every=10"])
    res = quadwind.simulate(cfg)
    for line in res.headline():
        assert line in text
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "ok" and doc["simulated_s"] == pytest.approx(25.0)
    for k, v in res.metrics().items():
        got = doc["metrics"][k]
        if isinstance(v, float) and not math.isfinite(v):
            assert got is None
        else:
            assert got == v
        assert doc["units"][k] == METRIC_UNITS.get(k, "")
    meta = json.loads((out / "meta.json").read_text())
    assert meta["models"]["controller"] == "rsmc" and meta["models"]["turbulence"] == "dryden"


def test_a_diverging_run_says_when_keeps_its_data_and_exits_3(tmp_path, capsys):
    out = tmp_path / "pd"
    code = main(["run", "paper-s1", "--set", "controller.kind=pd", "--out", str(out)])
    assert code == 3
    text = capsys.readouterr().out
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"].startswith("diverged")
    t = doc["metrics"]["diverged_at"]
    assert 0 < t < 100
    assert f"simulated: {doc['simulated_s']:.2f} s" in text
    assert doc["simulated_s"] < 100  # not the configured duration
    assert "diverged" in text
    assert (out / "timeseries.parquet").is_file()


def _png_has_content(path) -> bool:
    from matplotlib import image

    img = image.imread(path)
    return img.shape[0] > 100 and float(np.std(img[..., :3])) > 0.02


def test_plot_a_run_folder_draws_its_standard_figures(runs, capsys):
    _, a, _ = runs
    assert main(["plot", str(a)]) == 0
    for name in ("path", "states", "errors", "rotors", "wind", "disturbance"):
        assert _png_has_content(a / "figures" / f"{name}.png"), name
        assert (a / "figures" / f"{name}.svg").stat().st_size > 5000


def test_plot_refuses_a_folder_that_is_neither(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    assert main(["plot", str(tmp_path / "x")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    # a batch's folder was told to "run 'quadwind reproduce --out DIR' first", a file that
    # it was "no such folder"
    batch, afile = tmp_path / "b", tmp_path / "f"
    assert (
        main(["batch", "hover", "--runs", "1", *SHORT, "--out", str(batch), "--no-progress"]) == 0
    )
    afile.write_text("")
    capsys.readouterr()
    for d, says in ((batch, "a batch folder (runs.parquet"), (afile, "a file, not a folder")):
        assert main(["plot", str(d)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and says in err and "reproduce --out" not in err, err


def test_compare_overlays_runs_and_tabulates_their_metrics(runs, capsys):
    root, a, b = runs
    out = root / "cmp"
    assert main(["compare", str(a), str(b), "--out", str(out)]) == 0
    table = (out / "compare.md").read_text()
    for d in (a, b):
        m = json.loads((d / "metrics.json").read_text())["metrics"]
        row = next(r for r in table.splitlines() if r.startswith(f"| {d.name} |"))
        assert f"{m['rms_pos_after20']:.4g}" in row
    assert all(f"{h} (" in table for h in HEADLINE if METRIC_UNITS[h])
    for name in ("compare_path", "compare_errors", "compare_rotors"):
        assert _png_has_content(out / f"{name}.png")


def test_compare_says_a_run_a_plugin_stopped_was_stopped_by_an_error_not_diverged(runs, tmp_path):
    from quadwind.runs import look
    from quadwind.sim import Result, Status

    _, a, _ = runs
    res = quadwind.simulate(quadwind.load("paper-s1", SHORT[1::2]))  # the runs' own config
    why = "plug-in p.py: trajectory model 'p': its code raised ZeroDivisionError in the flight"
    stopped = Result(res.data[:50], res.config, Status("error", float(res.data[49, 0]), why))
    stopped.save(tmp_path / "stopped")
    table = look.compare_table([a, tmp_path / "stopped"])
    row = next(r for r in table.splitlines() if r.startswith("| stopped |"))
    assert row.startswith("| stopped | stopped by an error after 0.49 s |"), row
    assert "diverged" not in table  # it said "diverged at 0.49 s"
    assert look.read_run(tmp_path / "stopped")[0]["_status"] == "stopped by an error after 0.49 s"


def test_compare_never_writes_into_a_users_folder(runs, tmp_path):
    _, a, b = runs
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "compare.md").write_text("my notes")
    assert main(["compare", str(a), str(b), "--out", str(mine)]) == 2
    assert (mine / "compare.md").read_text() == "my notes"
    assert sorted(p.name for p in mine.iterdir()) == ["compare.md"]
    # its own folder it rewrites
    out = tmp_path / "c"
    assert main(["compare", str(a), str(b), "--out", str(out)]) == 0
    assert main(["compare", str(b), str(a), "--out", str(out)]) == 0


def test_plot_never_writes_over_a_users_files(runs, tmp_path, capsys):
    _, a, _ = runs
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "path.png").write_text("my figure")
    assert main(["plot", str(a), "--out", str(mine)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "--force" not in err  # plot has none
    assert sorted(p.name for p in mine.iterdir()) == ["path.png"]
    assert (mine / "path.png").read_text() == "my figure"
    # the default folder, DIR/figures, is refused the same way when the user's files are in it
    run = tmp_path / "run"
    shutil.copytree(a, run, ignore=shutil.ignore_patterns("figures"))
    (run / "figures").mkdir()
    (run / "figures" / "path.png").write_text("my figure")
    assert main(["plot", str(run)]) == 2
    assert (run / "figures" / "path.png").read_text() == "my figure"
    # a folder plot wrote it writes again
    out = tmp_path / "figs"
    assert main(["plot", str(a), "--out", str(out)]) == 0
    assert main(["plot", str(a), "--out", str(out)]) == 0
    assert _png_has_content(out / "path.png")


@pytest.mark.parametrize("damage", ["meta", "parquet", "csv"])
def test_a_damaged_run_folder_is_one_line_and_nothing_is_written(runs, tmp_path, capsys, damage):
    _, a, b = runs
    run = tmp_path / "run"
    shutil.copytree(a, run, ignore=shutil.ignore_patterns("figures"))
    if damage == "meta":
        (run / "meta.json").write_text("{bad")
        named = "meta.json"
    elif damage == "parquet":
        (run / "timeseries.parquet").write_bytes(b"")
        named = "timeseries.parquet"
    else:
        (run / "timeseries.parquet").unlink()
        (run / "timeseries.csv").write_text("garbage\n1\n")
        named = "timeseries.csv"
    capsys.readouterr()
    for argv in (
        ["plot", str(run), "--out", str(tmp_path / "p")],
        ["compare", str(run), str(b), "--out", str(tmp_path / "c")],
        ["animate", str(run), "--out", str(tmp_path / "a.gif")],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err and "internal error" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_animate_refuses_a_target_it_cannot_write_before_drawing(runs, tmp_path, capsys):
    _, a, _ = runs
    (tmp_path / "afile").write_text("mine")
    assert main(["animate", str(a), "--out", str(tmp_path / "afile" / "a.gif")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file, not a directory" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    for argv in (["animate", str(a), "--out", ""], ["plot", str(a), "--out", ""]):
        assert main(argv) == 2
        assert "--out '': an empty path" in capsys.readouterr().err


def test_a_second_command_into_a_folder_being_written_is_refused(runs, tmp_path, capsys):
    import fcntl

    _, a, b = runs
    out = tmp_path / "c"
    assert main(["compare", str(a), str(b), "--out", str(out)]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    fd = os.open(out, os.O_RDONLY)  # what a compare still writing into it holds
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        capsys.readouterr()
        assert main(["compare", str(b), str(a), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "another quadwind command is writing into it" in err
        assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    finally:
        os.close(fd)
    assert main(["compare", str(b), str(a), "--out", str(out)]) == 0


def test_compare_needs_two_runs_and_writes_nothing_otherwise(runs, tmp_path):
    _, a, _ = runs
    assert main(["compare", str(a), "--out", str(tmp_path / "c")]) == 2
    assert main(["compare", str(a), str(tmp_path / "nope"), "--out", str(tmp_path / "c")]) == 2
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("frames", ["1", "1001", "-3"])
def test_animate_refuses_a_frame_count_outside_2_to_1000_in_one_line(
    runs, tmp_path, capsys, frames
):
    _, a, _ = runs
    gif = tmp_path / "flight.gif"
    assert main(["animate", str(a), "--out", str(gif), "--frames", frames]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"quadwind: error: --frames {frames}: allowed: 2 to 1000", err
    assert not list(tmp_path.iterdir())  # nothing written


def test_animate_by_default_draws_the_frame_count_the_readme_states():
    from quadwind.cli import build_parser

    args = build_parser().parse_args(["animate", "D", "--out", "f.gif"])
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"draws {args.frames} frames evenly spaced in time" in readme
    assert 2 <= args.frames <= 1000  # inside what --frames accepts


def test_animate_writes_a_gif_whose_frames_move(runs, tmp_path, monkeypatch):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    draws = []
    draw = FigureCanvasAgg.draw
    monkeypatch.setattr(FigureCanvasAgg, "draw", lambda self: draws.append(1) or draw(self))
    _, a, _ = runs
    gif = tmp_path / "flight.gif"
    assert main(["animate", str(a), "--out", str(gif), "--frames", "24"]) == 0
    im = Image.open(gif)
    assert im.n_frames == 24
    # each frame drawn once, and the still (matplotlib's own save draws each one twice)
    assert len(draws) == im.n_frames + 1
    frames = []
    for i in (0, im.n_frames - 1):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB"), float))
    assert np.abs(frames[0] - frames[1]).mean() > 0.1  # the vehicle and cursor moved
    assert main(["animate", str(a), "--out", str(gif)]) == 2  # no silent overwrite
    assert main(["animate", str(a), "--out", str(tmp_path / "f.avi")]) == 2
    # both files carry the animation's signature, so --force may replace them
    from quadwind.report.animate import frame_path, signed

    assert signed(gif) and signed(frame_path(gif))
    assert main(["animate", str(a), "--out", str(gif), "--frames", "2", "--force"]) == 0
    assert Image.open(gif).n_frames == 2


def test_animate_never_replaces_a_file_it_did_not_write(runs, tmp_path, capsys):
    # a user's my.gif went with --force, and a user's z-frame.png (the still's name beside
    # z.gif) without it
    _, a, _ = runs
    mine, still = tmp_path / "my.gif", tmp_path / "z-frame.png"
    mine.write_bytes(b"GIF89a mine")
    still.write_bytes(b"mine")
    for out, user in ((mine, mine), (tmp_path / "z.gif", still)):
        for force in ([], ["--force"]):
            assert main(["animate", str(a), "--out", str(out), "--frames", "2", *force]) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and f"{user} exists and was not written" in err, err
    assert mine.read_bytes() == b"GIF89a mine" and still.read_bytes() == b"mine"
    assert not (tmp_path / "z.gif").exists() and not (tmp_path / "my-frame.png").exists()
    from quadwind.runs.look import check_animation_target

    assert check_animation_target(tmp_path / "A.GIF") == tmp_path / "A.GIF"  # was refused


def test_a_runs_own_figures_and_animation_go_with_its_force(runs, tmp_path, capsys):
    # 'quadwind plot RUN' and 'animate RUN --out RUN/a.gif' write into the run's folder: a
    # later 'run --force' of it called them "files quadwind did not write" and stopped
    _, a, _ = runs
    run = tmp_path / "run"
    shutil.copytree(a, run)
    assert main(["plot", str(run)]) == 0
    assert main(["animate", str(run), "--out", str(run / "a.gif"), "--frames", "2"]) == 0
    rerun = ["run", "paper-s1", *SHORT, "--out", str(run), "--quiet", "--force"]
    assert main(rerun) == 0
    assert not (run / "a.gif").exists() and not (run / "figures").exists()
    # a user's file in the figures' folder is the user's: plot keeps it, and so must --force
    assert main(["plot", str(run)]) == 0
    (run / "figures" / "notes.txt").write_text("mine")
    assert main(["plot", str(run)]) == 0
    capsys.readouterr()
    assert main(rerun) == 2
    assert "(figures/notes.txt)" in capsys.readouterr().err
    assert (run / "figures" / "notes.txt").read_text() == "mine"
    (run / "figures" / "notes.txt").unlink()
    assert main(rerun) == 0
    capsys.readouterr()
    for name in ("notes.txt", "sub/b", "sub/c", "sub/d"):  # a user's files stop it
        (run / name).parent.mkdir(exist_ok=True)
        (run / name).write_text("mine")
    assert main(rerun) == 2
    err = capsys.readouterr().err
    assert "(notes.txt, sub/b, sub/c and 1 more)" in err and (run / "sub" / "d").exists()


def test_animate_a_plugin_runs_folder_with_allow_plugins(runs, tmp_path, capsys, monkeypatch):
    # a plug-in run's config.toml names its files: the refusal offered --allow-plugins,
    # which animate did not accept ("unrecognized arguments"), so none could be animated
    import quadwind.report.animate as drawing

    drawn = []

    def draw(cols, positions, path, title, frames):  # the frames: test_animate_writes_a_gif
        drawn.append(len(positions))
        path.write_bytes(b"GIF89a")
        return path

    monkeypatch.setattr(drawing, "animate", draw)
    _, a, _ = runs
    run = tmp_path / "plugin-run"
    shutil.copytree(a, run)
    spiral = Path(__file__).resolve().parents[1] / "examples" / "plugins" / "spiral.py"
    text = (run / "config.toml").read_text()
    assert text.count("\nfiles = []\n") == 1
    (run / "config.toml").write_text(text.replace("\nfiles = []\n", f'\nfiles = ["{spiral}"]\n'))
    gif = tmp_path / "flight.gif"
    assert main(["animate", str(run), "--out", str(gif)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "allow them with --allow-plugins" in err and not gif.exists()
    assert main(["animate", str(run), "--out", str(gif), "--allow-plugins"]) == 0
    assert drawn == [4] and gif.read_bytes() == b"GIF89a"  # drawn with the config's 4 rotors


def test_animate_refuses_a_run_that_logged_no_row_in_one_line(runs, tmp_path, capsys):
    from quadwind.sim import Result, Status, columns

    _, a, _ = runs
    cfg = quadwind.load(str(a / "config.toml"))
    why = "plug-in p.py: trajectory model 'p': its code raised ZeroDivisionError in the flight"
    empty = Result(np.empty((0, len(columns(cfg)))), cfg, Status("error", 0.0, why))
    run = empty.save(tmp_path / "no-row")  # a plug-in that raised at t = 0
    gif = tmp_path / "flight.gif"
    assert main(["animate", str(run), "--out", str(gif)]) == 2  # was 1: an internal error
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal" not in err and not gif.exists()
    assert "no-row: the run logged no row (stopped by an error after 0.00 s)" in err


def test_vehicle_list_and_show(capsys):
    assert main(["vehicle", "list"]) == 0
    names = [ln.split()[0] for ln in capsys.readouterr().out.splitlines()]
    assert {"paper", "crazyflie", "hummingbird", "hexarotor"} <= set(names)
    assert main(["vehicle", "show", "crazyflie"]) == 0
    assert "mass" in capsys.readouterr().out
    assert main(["vehicle", "show", "../scenarios/paper-s1"]) == 2


def test_tune_from_the_command_line_writes_best_toml_that_reruns(tmp_path, capsys):
    out = tmp_path / "t"
    args = ["tune", "paper-s1", "--controller", "pd-ff", "--trials", "2", "--seeds", "1"]
    args += ["--heldout", "0", "--set", "simulation.duration=25", "--out", str(out)]
    assert main([*args, "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "best of 2 trials" in text
    meta = json.loads((out / "tune.json").read_text())
    best = quadwind.load(str(out / "best.toml"))
    assert best.selected("controller").name == "pd-ff"
    from quadwind.runs.batch import simulate_batch
    from quadwind.runs.tune import Objective

    m = simulate_batch(best, 1, seed=0).metrics
    score = Objective().score({k: m[k][0] for k in m}, 25.0)
    assert score == pytest.approx(meta["train_score"], rel=1e-12)
    # resuming with more trials flies only the new one
    assert main([*args[:5], "3", *args[6:], "--resume", "--no-progress"]) == 0
    assert json.loads((out / "tune.json").read_text())["n_trials"] == 3


def test_progress_without_a_terminal_writes_plain_lines():
    from quadwind.runs.progress import Progress

    buf = io.StringIO()
    bar = Progress(4, "runs", stream=buf)
    for _ in range(4):
        bar.update()
    bar.close()
    text = buf.getvalue()
    assert "\r" not in text and "4/4" in text
    assert all(ln.strip() for ln in text.splitlines())


def test_threads_asking_for_a_new_kernel_at_once_get_one_module():
    """A batch's threads reach the first flight together: one import, one compilation."""
    import threading

    from quadwind import dispatch

    cfg = quadwind.load("calm", ["controller.kind=pd-ff"])
    key = dispatch._key("flight", dispatch._specs(cfg, dispatch.FLIGHT_FAMILIES))
    saved = dispatch._MODULES.pop(key, None)
    barrier = threading.Barrier(6)
    got = []

    def ask():
        barrier.wait()
        got.append(dispatch.flight_kernel(cfg))

    threads = [threading.Thread(target=ask) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 6 and all(fn is got[0] for fn in got)
    if saved is not None:
        assert dispatch._MODULES[key] is not saved  # it was imported afresh, once
