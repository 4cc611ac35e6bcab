"""The console script's fast exit (quadwind.cli.exit): what an exit must still do, it does.

Each test runs a child that calls ``quadwind.cli.entry()`` the way the ``quadwind`` script
does, with its standard streams on pipes (block-buffered, so unflushed output would be lost).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from quadwind.cli import errors


def child(code: str, *argv: str) -> subprocess.CompletedProcess:
    src = "import sys\nsys.argv = ['quadwind', *sys.argv[1:]]\n" + textwrap.dedent(code)
    return subprocess.run(
        [sys.executable, "-c", src, *argv], capture_output=True, text=True, timeout=300
    )


def test_output_and_atexit_handlers_survive_the_fast_exit(tmp_path):
    p = child(
        """
        import atexit
        atexit.register(print, "atexit handler ran")
        from quadwind.cli import entry
        entry()
        print("not reached: entry() ends the process")
        """,
        "scenario",
        "list",
    )
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert any(line.startswith("paper-s1 ") for line in lines)  # the command's output
    assert lines[-1] == "atexit handler ran"
    assert "not reached" not in p.stdout


def test_exit_status_is_the_commands():
    code = "from quadwind.cli import entry\nentry()\n"
    bad = child(code, "run", "paper-s1", "--set", "simulation.dt=-1", "--out", "never")
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "simulation.dt" in bad.stderr
    usage = child(code, "no-such-command")
    assert usage.returncode == 2 and "invalid choice" in usage.stderr
    assert usage.stderr.count("\n") == 1  # one line, like every refusal
    for argv, says in (
        (("batch", "paper-s1", "--runs", "abc", "--out", "x"), "--runs: invalid int value"),
        (("run", "paper-s1"), "required: --out"),
    ):
        p = child(code, *argv)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and says in p.stderr, p.stderr
        assert f"quadwind {argv[0]} --help" in p.stderr
    helped = child(code, "--help")
    assert helped.returncode == 0 and helped.stdout.startswith("usage: quadwind")


def test_a_running_thread_is_waited_for(tmp_path):
    done = tmp_path / "thread-done"
    p = child(
        f"""
        import threading, time
        from pathlib import Path

        def late():
            time.sleep(0.5)
            Path({str(done)!r}).write_text("yes")

        threading.Thread(target=late).start()  # not a daemon: the exit must wait for it
        from quadwind.cli import entry
        entry()
        """,
        "scenario",
        "list",
    )
    assert p.returncode == 0, p.stderr
    assert done.read_text() == "yes"


def test_a_reader_that_stops_reading_ends_the_command_quietly():
    # the read end is closed before the child starts: its first flush of stdout fails
    r, w = os.pipe()
    os.close(r)
    src = (
        "import sys\nsys.argv = ['quadwind', 'scenario', 'list']\n"
        "from quadwind.cli import entry\nentry()\n"
    )
    with os.fdopen(w, "wb") as out:
        p = subprocess.run(
            [sys.executable, "-c", src], stdout=out, stderr=subprocess.PIPE, text=True, timeout=300
        )
    assert p.returncode == 141, p.stderr
    assert p.stderr == ""


def test_a_broken_pipe_elsewhere_is_still_an_error(monkeypatch, capsys):
    # stdout is a pipe whose reader is still there: the broken pipe was another one's
    r, w = os.pipe()
    with os.fdopen(w, "w") as out:
        monkeypatch.setattr(sys, "stdout", out)
        assert not errors.stdout_reader_gone()
        assert errors.last_resort(BrokenPipeError(32, "Broken pipe")) == errors.EXIT_FAILED
        os.close(r)
        assert errors.stdout_reader_gone()
    assert "error: Broken pipe" in capsys.readouterr().err


def test_a_ctrl_c_while_the_parser_is_built_is_an_interruption(monkeypatch, capsys):
    # quadwind serve relays a Ctrl-C to its child as soon as the command starts, which may
    # be before main() has parsed the command line: that was an "internal error"
    import quadwind.cli as cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["models"]) == 130
    assert capsys.readouterr().err == "quadwind: interrupted\n"


def test_a_ctrl_c_while_the_script_looks_for_its_server_is_one_line_and_130(monkeypatch, capsys):
    # the script hashes every file of the package to name its server's socket: a Ctrl-C
    # then came before main()'s handler, and was a traceback
    import quadwind.cli as cli

    def interrupted(argv):
        raise KeyboardInterrupt

    def exits(code):
        raise SystemExit(code)

    monkeypatch.setattr(cli.serve, "forward", interrupted)
    monkeypatch.setattr(cli, "fast_exit", exits)
    with pytest.raises(SystemExit) as exc:
        try:
            cli.entry()
        except KeyboardInterrupt:  # as it escaped: pytest itself would stop here
            pytest.fail("the Ctrl-C escaped entry()")
    assert exc.value.code == 130
    assert capsys.readouterr().err == "quadwind: interrupted\n"
