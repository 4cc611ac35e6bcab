"""A control character the user gave never reaches the terminal or a summary raw.

A key, path or name holding ESC or BEL (``scen\\x1b]0;pwned\\x07``) was printed as it was in
the one-line refusal naming it, which set the terminal's title; a NUL and ``ESC [2J`` in a
TOML key cleared the screen.  Each is now written out as ``\\x1b`` and so on, and the line
stays one line.
"""

import pytest

from quadwind.cli import main
from quadwind.schema import printable

RAW = ("\x1b", "\x07", "\x00", "\x7f", "\x9b")


def _refused(args, capsys) -> str:
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.endswith("\n"), repr(err)
    assert not any(c in err for c in RAW), repr(err)
    return err


def test_printable_escapes_c0_del_and_c1_and_keeps_other_text():
    assert printable("a\x1b]0;t\x07b\x00\x7f\x9b\né ü") == "a\\x1b]0;t\\x07b\\x00\\x7f\\x9b\\x0aé ü"
    assert printable("one\ntwo\tx\r", keep="\n\t") == "one\ntwo\tx\\x0d"
    assert printable("bad byte \udc9b") == "bad byte \\x9b"  # surrogateescape's 0x9b


def test_a_set_key_with_escape_and_bell_is_printed_escaped(tmp_path, capsys):
    key = "scen\x1b]0;pwned\x07.x=1"
    err = _refused(["run", "hover", "--out", str(tmp_path / "o"), "--set", key], capsys)
    assert "--set scen\\x1b]0;pwned\\x07.x" in err, err
    assert not (tmp_path / "o").exists()


def test_an_out_path_with_escape_and_bell_is_printed_escaped(capsys):
    err = _refused(["run", "hover", "--out", "/proc/\x1b]0;pwned\x07/x"], capsys)
    assert "/proc/\\x1b]0;pwned\\x07/x" in err, err


@pytest.mark.parametrize("where", ["config", "plugin", "study"])
def test_a_file_name_with_escape_and_bell_is_printed_escaped(where, tmp_path, capsys):
    bad = str(tmp_path / "a\x1b]0;pwned\x07.toml")
    out = str(tmp_path / "o")
    args = {
        "config": ["run", bad, "--out", out],
        "plugin": ["run", "hover", "--plugin", bad[:-5] + ".py", "--out", out],
        "study": ["sweep", bad, "--out", out],
    }[where]
    err = _refused(args, capsys)
    assert "a\\x1b]0;pwned\\x07." in err, err


def test_a_toml_key_clearing_the_screen_is_printed_escaped(tmp_path, capsys):
    cfg = tmp_path / "clear.toml"
    cfg.write_text('"\\u001b[2J\\u0000" = 1\n')
    err = _refused(["run", str(cfg), "--out", str(tmp_path / "o")], capsys)
    assert "\\x1b[2J\\x00" in err, err


def test_an_unknown_option_with_control_characters_is_one_escaped_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:  # argparse's exit: the console script's status
        main(["run", "hover", "--out", str(tmp_path / "o"), "--bogus\x1b\n"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1, repr(err)
    assert "--bogus\\x1b\\x0a" in err and not any(c in err for c in RAW), repr(err)


def test_the_last_resort_line_is_escaped(capsys):
    from quadwind.cli.errors import last_resort

    assert last_resort(RuntimeError("boom \x1b]0;pwned\x07")) == 1
    err = capsys.readouterr().err
    assert "boom \\x1b]0;pwned\\x07" in err and not any(c in err for c in RAW), repr(err)
    assert last_resort(FileNotFoundError(2, "No such file", "/x/\x1b[2J")) == 1
    err = capsys.readouterr().err
    assert "/x/\\x1b[2J" in err and err.count("\n") == 1, repr(err)


STUDY = """
[study]
name = "tiny\\u001b]0;pwned\\u0007"
description = "first line\\u001b[2J\\nsecond line\\u009b"
base = "hover"
seeds = 2

[study.set]
"simulation.duration" = 0.05

[grid]
"wind.speed" = [0.0, 1.0]
"""


def test_summary_md_escapes_control_characters_of_the_study_name_and_description(
    tmp_path, monkeypatch
):
    # both were written raw into SUMMARY.md, so `cat SUMMARY.md` retitled the terminal
    import pyarrow as pa

    from quadwind.runs.sweep import load_study, summary

    (tmp_path / "tiny.toml").write_text(STUDY)
    study = load_study(str(tmp_path / "tiny.toml"))
    assert "\x1b" in study.name and "\x9b" in study.description
    monkeypatch.setattr(summary, "draw_figures", lambda *a: [])  # no figures needed here
    rows = [(p, r) for p in range(len(study.points)) for r in range(study.seeds)]
    cols = {
        "point": pa.array([p for p, _ in rows], pa.int32()),
        "wind.speed": [study.points[p].values["wind.speed"] for p, _ in rows],
        "run": [r for _, r in rows],
        "run_seed": [1000 + r for _, r in rows],
        "status": ["ok"] * len(rows),
        "reason": [""] * len(rows),
        **{m: [0.5] * len(rows) for m in study.metrics},
        "wall_time": [0.01] * len(rows),
    }
    path = summary.write_summary(study, tmp_path, pa.table(cols))
    text = path.read_text()
    assert not any(c in text for c in RAW), repr(text)
    assert "# Sweep: tiny\\x1b]0;pwned\\x07\n" in text
    assert "first line\\x1b[2J\nsecond line\\x9b\n" in text  # its own lines kept
