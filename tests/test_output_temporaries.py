"""Temporary files and leftovers: quadwind writes only entries it created, and cleans only its own.

Each test plants what an adversarial pass (or a careless user) left in an output folder: a
symlink under the name of quadwind's temporary file, a symlink at a final name, a file that
merely looks like a leftover of quadwind's, a hard link as the journal, another command's
output under ``--force``.  None needs a flight: the writers are called directly, and the
commands that refuse do so before their flight.
"""

import json
import os

import pytest
import test_output_ownership as ownership

from quadwind import outdir
from quadwind.config import ConfigError
from quadwind.output import write_atomic, write_text_atomic

fake_run, run_force = ownership.fake_run, ownership.run_force
fake_reproduce = ownership.fake_reproduce  # the fixture: reproduce without its flights


def dead_pid() -> int:
    """A pid no process has now (the leftovers of a writer that died)."""
    for pid in range(4_000_000, 4_100_000):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            continue
    pytest.skip("no free pid found")


@pytest.fixture
def victim(tmp_path):
    v = tmp_path / "victim.txt"
    v.write_text("VICTIM\n")
    return v


def plant(d, name, victim):
    """Symlinks to ``victim`` under every temporary name this process used to take for ``name``."""
    link = d / f".tmp-{os.getpid()}-{name}"
    link.symlink_to(victim)
    return link


# --------------------------------------------------------------------------------------
# a temporary file is always a fresh entry of quadwind's


def test_a_symlink_planted_at_the_temporary_name_is_never_written_through(tmp_path, victim):
    d = tmp_path / "R"
    d.mkdir()
    link = plant(d, "REPORT.md", victim)
    write_text_atomic(d / "REPORT.md", "# report\n")
    assert victim.read_text() == "VICTIM\n"
    assert not (d / "REPORT.md").is_symlink() and (d / "REPORT.md").read_text() == "# report\n"
    assert link.is_symlink()  # the user's link is not ours to remove


def test_a_symlink_planted_at_the_markers_temporary_name_is_never_written_through(tmp_path, victim):
    d = tmp_path / "R"
    d.mkdir()
    plant(d, outdir.MARKER, victim)
    outdir.write_marker(d, "run", files={})
    assert victim.read_text() == "VICTIM\n"
    assert not (d / outdir.MARKER).is_symlink() and outdir.marker_data(d)["kind"] == "run"


def test_a_taken_temporary_name_is_skipped_for_a_fresh_one(tmp_path, victim, monkeypatch):
    tokens = iter(["aaaaaaaa", "aaaaaaaa", "bbbbbbbb"])
    monkeypatch.setattr(outdir.secrets, "token_hex", lambda n: next(tokens))
    d = tmp_path / "R"
    d.mkdir()
    (d / f".tmp-{os.getpid()}-aaaaaaaa-a.txt").symlink_to(victim)
    write_text_atomic(d / "a.txt", "ours\n")
    assert victim.read_text() == "VICTIM\n" and (d / "a.txt").read_text() == "ours\n"


def test_a_symlink_at_the_final_name_is_refused_not_replaced(tmp_path, victim):
    d = tmp_path / "R"
    d.mkdir()
    (d / "trials.csv").symlink_to(victim)
    with pytest.raises(ConfigError, match=r"trials.csv: is a symlink"):
        write_text_atomic(d / "trials.csv", "a,b\n")
    assert (d / "trials.csv").is_symlink() and victim.read_text() == "VICTIM\n"
    assert sorted(p.name for p in d.iterdir()) == ["trials.csv"]  # no temporary left


def test_reproduce_force_never_writes_its_report_or_marker_through_planted_links(
    fake_reproduce, tmp_path, victim
):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    plant(out, "REPORT.md", victim)
    plant(out, outdir.MARKER, victim)
    assert fake_reproduce(out, "--force") == 0
    assert victim.read_text() == "VICTIM\n"
    assert not (out / "REPORT.md").is_symlink() and outdir.marker_data(out) is not None


def test_a_failed_write_names_the_final_file_not_the_temporary(tmp_path):
    d = tmp_path / "R"
    d.mkdir()

    def write(tmp):  # written, then gone (the folder went away under the writer)
        tmp.write_bytes(b"png")
        tmp.unlink()

    with pytest.raises(OSError) as exc:
        write_atomic(d / "fig.png", write)
    assert exc.value.filename == str(d / "fig.png"), exc.value


# --------------------------------------------------------------------------------------
# the journal is quadwind's own file, never a link to another


def test_a_hard_linked_journal_is_refused_not_appended_to(tmp_path, victim):
    d = fake_run(tmp_path / "R")
    os.link(victim, d / outdir.JOURNAL)
    with pytest.raises(ConfigError, match=r"\.quadwind\.journal: "):
        with outdir.amend(d):
            write_text_atomic(d / "fig.md", "x\n")
    assert victim.read_text() == "VICTIM\n"
    assert not (d / "fig.md").exists()


# --------------------------------------------------------------------------------------
# what merely looks like a leftover of quadwind's is the user's


def test_files_that_look_like_leftovers_are_never_deleted(tmp_path):
    pid = dead_pid()
    names = [f".thesis.old-{pid}", f".budget.tmp-{pid}-final.xlsx", f".tmp-{pid}-my-data.csv"]
    for n in names:
        (tmp_path / n).write_text("the user's")
    fake_run(tmp_path / "new")  # a run written beside them cleans the parent's leftovers
    assert all((tmp_path / n).read_text() == "the user's" for n in names)


def test_a_marked_folder_that_looks_like_a_leftover_but_holds_a_users_file_is_kept(tmp_path):
    pid = dead_pid()
    old = fake_run(tmp_path / "base")
    stale = tmp_path / f".myrun.old-{pid}"
    old.rename(stale)
    (stale / "NOTES.txt").write_text("notes")
    fake_run(tmp_path / "new")
    assert (stale / "NOTES.txt").read_text() == "notes"


def test_a_killed_commands_folder_of_only_its_own_files_is_still_cleaned(tmp_path):
    pid = dead_pid()
    stale = tmp_path / f".new.old-{pid}"
    fake_run(tmp_path / "base").rename(stale)
    fake_run(tmp_path / "new")
    assert not stale.exists()


def test_open_dir_with_force_keeps_a_users_dot_files(tmp_path):
    pid = dead_pid()
    z = tmp_path / "Z"
    z.mkdir()
    (z / "notes.txt").write_text("mine")
    (z / ".notes.old-2023").write_text("d")
    (z / f".tmp-{pid}-my-data.csv").write_text("v")
    outdir.open_dir(z, "sweep", True)
    outdir.finish_dir(z, "sweep")
    assert (z / ".notes.old-2023").read_text() == "d"
    assert (z / f".tmp-{pid}-my-data.csv").read_text() == "v"


# --------------------------------------------------------------------------------------
# --force replaces output of its own kind only; a user's marked folder is never adopted


def test_run_force_never_replaces_a_reproduction(fake_reproduce, tmp_path, capsys):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    capsys.readouterr()
    assert run_force(out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds quadwind reproduce output, not a run" in err, err
    assert (out / "REPORT.md").is_file() and (out / "runs" / "r1").is_dir()


def test_run_force_never_replaces_a_sweep(tmp_path, capsys):
    from quadwind.runs.sweep import load_study
    from quadwind.runs.sweep.execute import _prepare_dir

    d = tmp_path / "S"
    _prepare_dir(d, load_study("mass-dispersion", quick=True), True, 8)
    assert run_force(d) == 2
    assert "holds quadwind sweep output, not a run" in capsys.readouterr().err
    assert (d / "study.json").is_file()


def test_reproduce_never_adopts_a_marked_folder_it_does_not_write(fake_reproduce, tmp_path):
    x = tmp_path / "X"
    fake_run(x / "runs" / "r1")  # its own run, where it writes it: ours
    fake_run(x / "myrun", **{"meta.json": "{}\n"})  # a user's copy of a run
    assert fake_reproduce(x) == 2
    assert fake_reproduce.calls["flights"] == 0
    assert (x / "myrun" / "meta.json").is_file() and outdir.marker_data(x) is None


def test_reproduce_still_adopts_its_own_runs_of_a_folder_not_yet_marked(fake_reproduce, tmp_path):
    x = tmp_path / "X"
    fake_run(x / "runs" / "r1")
    assert fake_reproduce(x) == 0
    assert list(outdir.marker_data(x)["dirs"]) == ["runs/r1"]


# --------------------------------------------------------------------------------------
# a refusal says what to do with what it names


def test_a_symlinked_file_is_not_called_a_folder(fake_reproduce, tmp_path, victim, capsys):
    out = tmp_path / "R"
    assert fake_reproduce(out) == 0
    (out / "REPORT.md").unlink()
    (out / "REPORT.md").symlink_to(victim)
    capsys.readouterr()
    assert fake_reproduce(out, "--force") == 2
    err = capsys.readouterr().err
    assert "REPORT.md is a symlink" in err and "folder" not in err, err
    assert victim.read_text() == "VICTIM\n"


def test_a_symlinked_folder_is_still_called_one(fake_reproduce, tmp_path, capsys):
    out = tmp_path / "R"
    out.mkdir()
    (tmp_path / "pics").mkdir()
    (out / "figures").symlink_to(tmp_path / "pics")
    assert fake_reproduce(out, "--force") == 2
    assert "replace it with a folder of its own" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# the cache's files too: a generated kernel, a plug-in's copy, the package's code graph


def test_a_generated_kernel_is_never_written_through_a_planted_temporary(tmp_path, victim):
    from quadwind import dispatch

    path = tmp_path / "gen" / "kernel_abc.py"
    path.parent.mkdir()
    (path.parent / f".{path.name}.{os.getpid()}.tmp").symlink_to(victim)
    dispatch._write_once(path, "X = 1\n")
    assert victim.read_text() == "VICTIM\n" and path.read_text() == "X = 1\n"


def test_a_plugins_copy_is_never_written_through_a_planted_temporary(tmp_path, victim, monkeypatch):
    from quadwind import plugins
    from quadwind.fingerprint import code_digest

    monkeypatch.setenv("QUADWIND_CACHE_DIR", str(tmp_path / "cache"))
    data = b"X = 1\n"
    name = plugins._module_name("probe_copy", code_digest(data.decode())).rpartition(".")[2]
    d = tmp_path / "cache" / "plugins"
    d.mkdir(parents=True)
    (d / f".{name}.py.{os.getpid()}.tmp").symlink_to(victim)
    with pytest.raises(ConfigError, match="registers no model"):  # after its copy was made
        plugins._load("probe_copy", data, "probe_copy.py")
    assert victim.read_text() == "VICTIM\n" and (d / f"{name}.py").read_bytes() == data


def test_the_code_graph_and_stamp_are_never_written_through_planted_temporaries(
    tmp_path, victim, monkeypatch
):
    from quadwind import fingerprint

    root = tmp_path / "pkg"
    cache = root / "kernels" / "__pycache__"
    cache.mkdir(parents=True)
    kernel = "import numba\n\n\n@numba.njit\ndef f(x):\n    return x\n"
    (root / "kernels" / "k.py").write_text(kernel)
    for name in ("quadwind-graph.json", fingerprint.STAMP):
        (cache / f".{name}.{os.getpid()}.tmp").symlink_to(victim)
    monkeypatch.setattr(fingerprint, "PACKAGE", root)
    monkeypatch.setattr(fingerprint, "SOURCE", root)
    fingerprint.refresh_numba_cache()
    assert victim.read_text() == "VICTIM\n"
    assert json.loads((cache / fingerprint.STAMP).read_text())["files"]
