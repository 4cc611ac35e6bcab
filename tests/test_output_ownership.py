"""Output folders: a file is quadwind's only if quadwind wrote it, as its marker records.

The marker (``.quadwind.json``) is read as a claim, not trusted: its entries must lie
inside the folder, each file must still be what quadwind wrote (size and SHA-256), and a
symlink is never followed.  Each test builds the folder an adversarial pass found (a
marker naming a file outside ``--out``, a user's file it lists, a run copied into a run, a
symlinked ``figures/``, a full disk) and checks that nothing of the user's is deleted,
replaced or written through, and that the refusal names what it refused.

``reproduce`` is tested with its flights, claims, league and report stubbed (its folder
handling, the part under test, is the real one); ``run --force`` is refused before its
flight, so the refusals cost no flight either.
"""

import errno
import hashlib
import json
import shutil
import sys
from pathlib import Path

import pytest

import quadwind.runs.reproduce  # noqa: F401  (its execute module, stubbed below)
from quadwind import outdir
from quadwind.cli import main
from quadwind.config import ConfigError
from quadwind.output import atomic_dir, write_atomic, write_run, write_text_atomic

SHORT = ["--set", "simulation.duration=0.05"]


def run_force(out):
    return main(["run", "hover", *SHORT, "--out", str(out), "--quiet", "--force"])


def fake_run(out: Path, **files) -> Path:
    """A run folder as quadwind writes one (atomically, marked), without flying."""
    files = files or {"meta.json": '{"quadwind_version": "0"}\n', "config.toml": "x = 1\n"}
    with atomic_dir(out, force=True) as tmp:
        for name, text in files.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_text(text)
    return out


def digest(path: Path) -> list:
    return [path.stat().st_size, hashlib.sha256(path.read_bytes()).hexdigest()]


def edit_marker(d: Path, **changes) -> None:
    m = json.loads((d / outdir.MARKER).read_text())
    m.update(changes)
    (d / outdir.MARKER).write_text(json.dumps(m))


@pytest.fixture
def fake_reproduce(monkeypatch):
    """``quadwind reproduce`` with one fake run and one figure: no flight, no league."""
    from quadwind.report.figures import _plt, _save
    from quadwind.runs.reproduce import league

    ex = sys.modules["quadwind.runs.reproduce.execute"]  # the package exports a function so

    calls = {"flights": 0, "figures": []}

    class Spec:
        run_id = "r1"

        def config(self):
            return None

    def execute(spec, runs_dir):
        calls["flights"] += 1
        fake_run(runs_dir / "r1")
        return {**{c: 0 for c in ex.CSV_COLUMNS}, "study": "main", "_reused": False}

    def draw_figures(out, rows, seed, quick):
        calls["figures"].append(out)
        plt = _plt()
        fig, ax = plt.subplots()
        ax.plot([0, 1], [0, 1])
        ax.set_title(f"drawn {len(calls['figures'])} times")  # each drawing is another file
        return _save(fig, out / "figures", "fig4_path")

    def write_report(out, *args, **kwargs):
        write_text_atomic(out / "REPORT.md", "# report\n")

    monkeypatch.setattr(ex, "plan", lambda seed, quick: [Spec()])
    monkeypatch.setattr(ex, "execute", execute)
    monkeypatch.setattr(ex, "evaluate_claims", lambda *a, **k: [])
    monkeypatch.setattr(ex, "draw_figures", draw_figures)
    monkeypatch.setattr(ex, "write_report", write_report)
    monkeypatch.setattr(league, "run_league", lambda *a, **k: ([], {}))
    monkeypatch.setattr(league, "section", lambda *a, **k: "")

    def reproduce(out, *extra):
        return main(["reproduce", "--quick", "--no-progress", "--out", str(out), *extra])

    reproduce.calls = calls
    return reproduce


# --------------------------------------------------------------------------------------
# the marker's entries must resolve inside --out, and be what quadwind wrote


def test_reproduce_never_deletes_a_marker_entry_that_points_outside_out(fake_reproduce, tmp_path):
    out = tmp_path / "work" / "R"
    assert fake_reproduce(out) == 0
    victim = tmp_path / "victim.txt"
    victim.write_text("the user's")
    # an interrupted reproduction (resumed without --force) whose marker names the victim,
    # with the victim's own hash: a path out of the folder is never a file of ours
    h = digest(victim)
    bad = {"figures/../../../victim.txt": h, str(victim): h}
    m = json.loads((out / outdir.MARKER).read_text())
    hashes = {**m.get("hashes", {}), **bad}
    edit_marker(out, state="running", files=m["files"] + sorted(bad), hashes=hashes)
    assert fake_reproduce(out) == 0
    assert victim.read_text() == "the user's"


def test_sweep_force_never_deletes_a_marker_entry_that_points_outside_out(tmp_path):
    from quadwind.runs.sweep import load_study
    from quadwind.runs.sweep.execute import _prepare_dir

    d = tmp_path / "work" / "S"
    _prepare_dir(d, load_study("mass-dispersion", quick=True), True, 8)
    victims = [tmp_path / "abs.txt", tmp_path / "work" / "rel.txt"]
    for v in victims:
        v.write_text("the user's")
    entries = {str(victims[0]): digest(victims[0]), "../rel.txt": digest(victims[1])}
    m = json.loads((d / outdir.MARKER).read_text())
    hashes = {**m.get("hashes", {}), **entries}
    edit_marker(d, files=m["files"] + sorted(entries), hashes=hashes)
    _prepare_dir(d, load_study("mass-dispersion", quick=False), True, 8)  # another study
    assert [v.read_text() for v in victims] == ["the user's"] * 2


@pytest.mark.parametrize("how", ["listed", "listed-without-hash", "changed"])
def test_run_force_never_replaces_a_file_the_marker_only_claims(how, tmp_path, capsys):
    out = fake_run(tmp_path / "R")
    if how == "changed":  # a file of ours the user edited since: theirs now
        (out / "config.toml").write_text("my own edits")
        mine = out / "config.toml"
    else:
        mine = out / "thesis.tex"
        mine.write_text("do not touch")
        m = json.loads((out / outdir.MARKER).read_text())
        if how == "listed":
            edit_marker(out, files=m["files"] + ["thesis.tex"])
        else:  # a marker of an older quadwind: names only, no hashes
            edit_marker(out, files=m["files"] + ["thesis.tex"], hashes=None)
    before = mine.read_text()
    assert run_force(out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and mine.name in err, err
    assert mine.read_text() == before
    if how == "listed-without-hash":
        assert "records no content hashes" in err


def test_reproduce_force_over_a_marker_without_hashes_replaces_nothing(
    fake_reproduce, tmp_path, capsys
):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    edit_marker(out, hashes=None)  # as an older quadwind wrote it: names only
    (out / "REPORT.md").write_text("my edited report")
    capsys.readouterr()
    assert fake_reproduce(out, "--force") == 2
    err = capsys.readouterr().err
    assert "REPORT.md" in err and "records no content hashes" in err, err
    assert (out / "REPORT.md").read_text() == "my edited report"


def test_a_legacy_looking_meta_json_does_not_make_a_folder_ours(tmp_path, capsys):
    out = tmp_path / "R"
    out.mkdir()
    (out / "meta.json").write_text('{"quadwind_version": "0.1", "mine": "notes"}')
    assert run_force(out) == 2
    assert "not written by quadwind" in capsys.readouterr().err
    assert json.loads((out / "meta.json").read_text())["mine"] == "notes"
    assert sorted(p.name for p in out.iterdir()) == ["meta.json"]


# --------------------------------------------------------------------------------------
# symlinks are never followed out of --out; foreign entries are named, nested runs too


def test_run_force_names_a_complete_run_copied_inside_and_keeps_it(tmp_path, capsys):
    out = fake_run(tmp_path / "R")
    earlier = fake_run(tmp_path / "earlier", **{"meta.json": "{}\n", "notes.md": "old run"})
    shutil.copytree(earlier, out / "earlier")
    assert run_force(out) == 2
    err = capsys.readouterr().err
    assert "earlier/ (a folder of its own)" in err, err
    assert (out / "earlier" / "notes.md").read_text() == "old run"


def test_run_force_names_a_symlink_to_a_folder_inside_out(tmp_path, capsys):
    out = fake_run(tmp_path / "R", **{"meta.json": "{}\n", "sub/a.txt": "ours"})
    (out / "latest").symlink_to(out / "sub")
    assert run_force(out) == 2
    assert "latest (a symlink)" in capsys.readouterr().err
    assert (out / "latest").is_symlink() and (out / "sub" / "a.txt").is_file()


def test_reproduce_force_never_writes_through_a_figures_symlink(fake_reproduce, tmp_path, capsys):
    pics = tmp_path / "pics"
    pics.mkdir()
    (pics / "fig4_path.png").write_bytes(b"my own figure")
    out = tmp_path / "R"
    out.mkdir()
    (out / "figures").symlink_to(pics)
    assert fake_reproduce(out, "--force") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "figures is a symlink" in err, err
    assert fake_reproduce.calls["flights"] == 0  # refused before any flight
    assert (pics / "fig4_path.png").read_bytes() == b"my own figure"
    assert sorted(p.name for p in pics.iterdir()) == ["fig4_path.png"]


def test_reproduce_refuses_a_users_file_in_a_run_folder_before_any_flight(
    fake_reproduce, tmp_path, capsys
):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    (out / "runs" / "r1" / "notes.txt").write_text("the user's")
    capsys.readouterr()
    assert fake_reproduce(out, "--force") == 2
    assert "(notes.txt)" in capsys.readouterr().err
    assert fake_reproduce.calls["flights"] == 1  # the first reproduction's only
    assert (out / "runs" / "r1" / "notes.txt").read_text() == "the user's"


def test_sweep_never_writes_through_a_results_symlink(tmp_path):
    from quadwind.runs.sweep import load_study
    from quadwind.runs.sweep.execute import _prepare_dir

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    d = tmp_path / "S"
    d.mkdir()
    (d / "results").symlink_to(elsewhere)
    with pytest.raises(ConfigError, match="results is a symlink"):
        _prepare_dir(d, load_study("mass-dispersion", quick=True), True, 8)
    assert list(elsewhere.iterdir()) == [] and not (d / "study.json").exists()


def test_a_users_figure_in_an_interrupted_reproduction_is_never_adopted(
    fake_reproduce, tmp_path, monkeypatch, capsys
):
    ex = sys.modules["quadwind.runs.reproduce.execute"]
    out = tmp_path / "R"
    draw = ex.draw_figures

    def killed(*args):  # the figures are drawn, then the command is stopped
        draw(*args)
        raise KeyboardInterrupt

    monkeypatch.setattr(ex, "draw_figures", killed)
    assert fake_reproduce(out) == 130
    assert json.loads((out / outdir.MARKER).read_text())["state"] == "running"
    monkeypatch.setattr(ex, "draw_figures", draw)
    # the user's files, one named like reproduce's own figures
    (out / "figures" / "fig10_mine.png").write_bytes(b"the user's")
    (out / "figures" / "notes.txt").write_text("the user's")
    capsys.readouterr()
    assert fake_reproduce(out) == 2  # the resume does not take it for a figure of its own
    assert "figures/fig10_mine.png, which quadwind did not write" in capsys.readouterr().err
    (out / "figures" / "fig10_mine.png").rename(tmp_path / "fig10_mine.png")
    assert fake_reproduce(out) == 0  # resumed: its own figure (journaled) is its own
    (tmp_path / "fig10_mine.png").rename(out / "figures" / "fig10_mine.png")
    assert fake_reproduce(out, "--force") == 2
    assert fake_reproduce.calls["flights"] == 2
    marker = json.loads((out / outdir.MARKER).read_text())
    assert "figures/notes.txt" not in marker["files"] and "figures/fig4_path.png" in marker["files"]
    assert (out / "figures" / "fig10_mine.png").read_bytes() == b"the user's"
    assert (out / "figures" / "notes.txt").read_text() == "the user's"


def test_plot_of_a_reproduction_redraws_only_its_own_figures(fake_reproduce, tmp_path, capsys):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    assert main(["plot", str(out)]) == 0
    assert fake_reproduce(out, "--force") == 0  # the redrawn figures are still its own
    # a folder with a metrics.csv that quadwind reproduce did not write is not drawn into
    mine = tmp_path / "mine"
    (mine / "figures").mkdir(parents=True)
    shutil.copy(out / "metrics.csv", mine / "metrics.csv")
    (mine / "figures" / "fig4_path.png").write_bytes(b"my own figure")
    capsys.readouterr()
    assert main(["plot", str(mine)]) == 2
    assert "not written by quadwind reproduce" in capsys.readouterr().err
    assert (mine / "figures" / "fig4_path.png").read_bytes() == b"my own figure"


def test_animate_force_never_writes_through_a_symlinked_still(tmp_path):
    from quadwind.report.animate import SIGNATURE
    from quadwind.runs.look import check_animation_target

    kept = tmp_path / "talk" / "flight-frame.png"  # an earlier animation's still, kept
    kept.parent.mkdir()
    kept.write_bytes(f"PNG {SIGNATURE}".encode())
    (tmp_path / "flight-frame.png").symlink_to(kept)
    with pytest.raises(ConfigError, match="flight-frame.png is a symlink"):
        check_animation_target(tmp_path / "flight.gif", force=True)


# --------------------------------------------------------------------------------------
# a full disk: nothing truncated under its final name, and the error names the file


def test_a_full_disk_leaves_no_truncated_figure_and_names_it(fake_reproduce, tmp_path, capsys):
    from matplotlib.figure import Figure

    savefig = Figure.savefig

    def full_disk(self, fname, *args, **kwargs):
        if str(fname).endswith(".svg"):
            Path(fname).write_text("<svg><!-- cut")  # what the disk took before it filled
            raise OSError(errno.ENOSPC, "No space left on device")
        return savefig(self, fname, *args, **kwargs)

    out = tmp_path / "R"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", full_disk)
        assert fake_reproduce(out) == 1  # the CLI's status for a failing file system
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"{out / 'figures' / 'fig4_path.svg'}: No space left on device" in err
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["fig4_path.png"]


def test_a_full_disk_while_a_run_is_written_names_the_file(tmp_path, monkeypatch, capsys):
    from quadwind import output
    from quadwind.cli.errors import last_resort

    def full_disk(path, result, fmt="parquet"):
        Path(path).write_bytes(b"PAR1 cut")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(output, "write_timeseries", full_disk)
    out = tmp_path / "R"
    with pytest.raises(OSError) as exc:
        write_run(out, None)
    assert last_resort(exc.value) == 1
    err = capsys.readouterr().err
    assert f"{out / 'timeseries.parquet'}: No space left on device" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing left, no temp folder


# --------------------------------------------------------------------------------------
# every entry must be ours, not any of them


def test_a_folder_of_our_run_and_a_users_file_is_not_ours(tmp_path, capsys):
    from quadwind.runs.reproduce.execute import _ours

    # without a marker at its top, a folder of only our runs is ours (an interrupted
    # command's), and one that also holds a user's file is not
    d = tmp_path / "D"
    fake_run(d / "runs" / "r1")
    (d / "notes.txt").write_text("the user's")
    with pytest.raises(ConfigError, match="not written by quadwind"):
        outdir.open_dir(d, "reproduce", False, ours=_ours)
    assert not (d / outdir.MARKER).exists()
    _, foreign, _ = outdir.open_dir(d, "reproduce", True, ours=_ours)
    assert "notes.txt" in foreign and (d / "notes.txt").read_text() == "the user's"
    # a run folder holding a user's file: run --force names it and keeps it
    out = fake_run(tmp_path / "R")
    (out / "notes.txt").write_text("the user's")
    assert run_force(out) == 2
    assert "(notes.txt)" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "the user's"


def test_a_folder_of_only_our_output_stays_replaceable(fake_reproduce, tmp_path):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    marker = json.loads((out / outdir.MARKER).read_text())
    assert marker["state"] == "finished" and "REPORT.md" in marker["hashes"]
    assert list(marker["dirs"]) == ["runs/r1"]
    assert not (out / outdir.JOURNAL).exists()
    assert fake_reproduce(out, "--force") == 0
    d = fake_run(tmp_path / "run")
    outdir.check_owned(d, True)  # all ours: replaceable
    write_atomic(tmp_path / "x.txt", lambda p: p.write_text("x"))
