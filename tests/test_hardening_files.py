"""Files and strings a user can hand quadwind: replay paths that are not files, and text.

A measured-wind file that is a device, a FIFO or an unreadable pseudo-file is refused in one
line naming it, before anything is read; a large record is estimated from its size before
it is read, and a line too long for a CSV row is refused without holding it.  A string
holding a NUL byte is one line, exit 2; one holding other control characters is written to
config.toml escaped, so that every written config reads back to the same config.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tomllib
import tracemalloc

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_hardening_input import refuse

import quadwind
from quadwind.cli import main
from quadwind.config import dumps_toml, with_values
from quadwind.config import load as load_config
from quadwind.models.wind.replay import read_replay

REPLAY = ["--set", "wind.enabled=true"]


def _limited():
    # the child may not grow past 3 GiB: without the check /dev/zero was read into memory
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


@pytest.mark.parametrize("kind", ["device", "fifo"])
def test_a_replay_that_is_not_a_regular_file_is_refused_before_it_is_opened(tmp_path, kind):
    # /dev/zero grew to 18 GB in 40 s (the header was read as one endless line); a FIFO
    # blocked the open forever
    if kind == "device":
        path = "/dev/zero"
    else:
        path = str(tmp_path / "wind.fifo")
        os.mkfifo(path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "quadwind", "run", "hover", *REPLAY]
    cmd += ["--set", f"wind.replay={path}", "--out", str(out)]
    try:
        p = subprocess.run(
            cmd, capture_output=True, text=True, timeout=60, preexec_fn=_limited, check=False
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"quadwind run with wind.replay = {path} did not end in 60 s")
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert err.count("\n") == 0 and path in err and "not a regular file" in err, err
    assert not out.exists()


def test_an_unreadable_replay_names_the_file(tmp_path, capsys):
    # /proc/self/mem is a regular file whose first read fails: "Input/output error", exit 1,
    # without the file's name
    err = refuse(
        ["run", "hover", *REPLAY, "--set", "wind.replay=/proc/self/mem"],
        tmp_path,
        capsys,
        "wind.replay = '/proc/",
        "cannot read (Input/output error)",
    )
    assert "mem'" in err, err


def test_a_large_replay_is_estimated_from_its_size_before_it_is_read(tmp_path, capsys):
    # a sparse 256-MiB file: a header, then zeros; its lines were counted by reading it,
    # and its one long line was then read whole (a 2-GB one peaked at 4.4 GB)
    f = tmp_path / "mast.csv"
    f.write_bytes(b"t,u,v,w\n0")
    os.truncate(f, 256 << 20)
    err = refuse(
        ["run", "hover", *REPLAY, "--set", f"wind.replay={f}", "--max-memory", "1G"],
        tmp_path,
        capsys,
        "mast.csv",
        "reading it needs about",
        "up to 33,554,431 samples x 4 columns",
        "--max-memory",
    )
    assert "more than 1.0 GiB" in err, err


def test_a_line_too_long_for_a_row_is_refused_without_holding_it(tmp_path, capsys):
    f = tmp_path / "one-line.csv"
    f.write_bytes(b"t,u,v,w\n0")
    os.truncate(f, 256 << 20)
    tracemalloc.start()
    try:
        with pytest.raises(quadwind.ConfigError) as exc:
            read_replay(f)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(exc.value)
    assert "one-line.csv" in msg and "row 2: longer than 1,048,576 characters" in msg, msg
    assert peak < 64 << 20, f"{peak / 2**20:.0f} MiB held to refuse it"
    # the command line refuses it the same way, once the estimate fits
    refuse(
        ["run", "hover", *REPLAY, "--set", f"wind.replay={f}", "--max-memory", "1T"],
        tmp_path,
        capsys,
        "one-line.csv",
        "row 2: longer than",
    )


# --------------------------------------------------------------------------------------
# strings: NUL bytes and control characters


@pytest.mark.parametrize(
    "how",
    ["set-replay", "set-description", "file-replay", "file-plugin", "file-description"],
)
def test_a_nul_byte_in_a_string_is_one_line_exit_2(tmp_path, capsys, how):
    # "internal error: ValueError: embedded null byte", exit 1, for a path; a description
    # holding one wrote a config.toml that could not be read back
    where, key = how.split("-")
    args = ["run"]
    if where == "set":
        name = {"replay": "wind.replay", "description": "scenario.description"}[key]
        args += ["hover", *REPLAY, "--set", f'{name}="a\\u0000b"']
    else:
        text = {
            "replay": '[wind]\nenabled = true\nreplay = "a\\u0000b.csv"\n',
            "plugin": '[plugins]\nfiles = ["a\\u0000b.py"]\n',
            "description": '[scenario]\ndescription = "a\\u0000b"\n',
        }[key]
        f = tmp_path / "nul.toml"
        f.write_text('base = "hover"\n' + text)
        args += [str(f), "--allow-plugins"]
    refuse(args, tmp_path, capsys, "'a\\x00b", "holds a NUL byte", "without NUL bytes")


def test_a_nul_byte_from_python_is_a_config_error():
    cfg = quadwind.load("hover")
    with pytest.raises(quadwind.ConfigError, match="scenario.description = 'a\\\\x00b': holds"):
        with_values(cfg, {"scenario.description": "a\x00b"})
    with pytest.raises(quadwind.ConfigError, match="plug-in 'p\\\\x00.py': holds a NUL byte"):
        quadwind.load("hover", plugins=["p\x00.py"])


def test_a_run_with_control_characters_in_its_strings_can_be_rerun(tmp_path, capsys):
    # a newline in the description made config.toml invalid TOML ("Illegal character '\n'")
    desc = 'line one\nline two\ttab \x1b[31mred\x1b[0m del\x7f bell\x07 "q" \\'
    out = tmp_path / "run"
    args = ["run", "hover", "--set", "simulation.duration=0.05"]
    args += ["--set", f"scenario.description={dumps_toml({'v': desc})[4:].strip()}"]
    assert main([*args, "--out", str(out)]) == 0, capsys.readouterr().err
    first = load_config(str(out / "config.toml"))
    assert first.scenario.description == desc
    again = tmp_path / "again"
    assert main(["run", str(out / "config.toml"), "--out", str(again)]) == 0
    capsys.readouterr()
    assert (again / "config.toml").read_text() == (out / "config.toml").read_text()


CONTROL = st.sampled_from([chr(c) for c in [*range(1, 32), 127]] + ['"', "\\", "'", "#", "="])
TEXT = st.text(
    st.one_of(CONTROL, st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00")),
    max_size=24,
)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(name=TEXT, description=TEXT)
def test_every_written_config_reads_back_to_the_same_config(tmp_path, name, description):
    cfg = with_values(
        quadwind.load("hover"), {"scenario.name": name, "scenario.description": description}
    )
    text = dumps_toml(cfg.to_dict())
    assert tomllib.loads(text)["scenario"]["description"] == description
    f = tmp_path / "config.toml"
    f.write_text(text, encoding="utf-8")
    assert load_config(str(f)).to_dict() == cfg.to_dict()


def test_a_key_holding_control_characters_is_written_quoted_and_escaped():
    data = {"dispersions": {"a\nb": 1.0}, "s": {"k\x1b": "v\x7f"}}
    assert tomllib.loads(dumps_toml(data)) == data
