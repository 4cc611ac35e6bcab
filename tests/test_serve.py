"""``quadwind serve`` (quadwind.cli.serve): a served command is the command, run warm.

Each test talks to a real server process through the ``quadwind`` script's own entry
(``python -m quadwind``), in a socket folder of its own.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from quadwind.cli import serve as srv

SHORT = ["--set", "simulation.duration=2"]


def quadwind(*argv, env, cwd, **kw):
    return subprocess.run(
        [sys.executable, "-m", "quadwind", *argv],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        **kw,
    )


class Server:
    def __init__(self, **env):
        # a short path: a Unix socket's name has a limit of about 100 characters
        self.dir = Path(tempfile.mkdtemp(prefix="qws", dir="/tmp"))
        self.env = dict(os.environ, QUADWIND_SERVE_DIR=str(self.dir / "sock"), **env)
        self.env.pop("QUADWIND_SERVER", None)
        self.log = self.dir / "server.log"
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "quadwind", "serve", "--idle", "30"],
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + 600  # the first flight may compile the kernel
        while "serving at" not in self.log.read_text():
            assert self.proc.poll() is None, self.log.read_text()
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.2)

    def served(self) -> list[str]:
        return [ln for ln in self.log.read_text().splitlines() if "] quadwind " in ln]

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=60)
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="module")
def server():
    s = Server()
    yield s
    s.close()


@pytest.fixture
def reaper():
    """Kill, after the test, the scripts it started: a failed test must not leave one flying."""
    started = []
    yield started.append
    for p in started:
        if p.poll() is None:
            p.kill()
            p.wait()


def _bits(d: Path) -> dict:
    t = pq.read_table(d / "timeseries.parquet")
    return {c: t[c].to_numpy().view(np.int64) for c in t.column_names}


def test_a_served_run_has_the_bits_of_a_direct_one(server, tmp_path):
    before = len(server.served())
    private = {"preexec_fn": lambda: os.umask(0o077)}  # the server's is 0o022
    argv = ("run", "paper-s1", *SHORT, "--quiet", "--out")
    a = quadwind(*argv, "a", env=server.env, cwd=tmp_path, **private)
    assert a.returncode == 0, a.stderr
    assert len(server.served()) == before + 1  # it was the server's child that flew it
    direct = dict(server.env, QUADWIND_SERVER="off")
    b = quadwind(*argv, "b", env=direct, cwd=tmp_path, **private)
    assert b.returncode == 0, b.stderr
    assert len(server.served()) == before + 1
    ba, bb = _bits(tmp_path / "a"), _bits(tmp_path / "b")
    assert ba.keys() == bb.keys() and len(ba["x"]) == 2001
    for c in ba:
        np.testing.assert_array_equal(ba[c], bb[c], err_msg=c)
    # written in the caller's working directory, with the caller's umask
    assert (tmp_path / "a" / "meta.json").stat().st_mode & 0o777 == 0o600


def test_statuses_streams_and_refusals_pass_through(server, tmp_path):
    before = len(server.served())
    bad = quadwind(
        "run", "paper-s1", "--set", "simulation.dt=-1", "--out", "x", env=server.env, cwd=tmp_path
    )
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "simulation.dt" in bad.stderr
    assert not (tmp_path / "x").exists()
    pd = quadwind(
        "run",
        "paper-s1",
        "--set",
        "controller.kind=pd",
        "--out",
        "pd",
        env=server.env,
        cwd=tmp_path,
    )
    assert pd.returncode == 3 and "diverged at t = 0.7" in pd.stderr
    assert (tmp_path / "pd" / "timeseries.parquet").is_file()  # the data is kept
    listed = quadwind("scenario", "list", env=server.env, cwd=tmp_path)
    assert listed.returncode == 0 and "paper-s1 " in listed.stdout
    assert len(server.served()) == before + 3


def test_another_environment_runs_without_the_server(server, tmp_path):
    before = len(server.served())
    other = dict(server.env, NUMBA_BOUNDSCHECK="0")  # numba reads its settings at import
    p = quadwind("scenario", "list", env=other, cwd=tmp_path)
    assert p.returncode == 0 and "paper-s1 " in p.stdout
    assert len(server.served()) == before
    assert srv.key(other) != srv.key(server.env)
    assert srv.key(dict(server.env, QUADWIND_TRACEBACK="1")) == srv.key(server.env)


def test_ctrl_c_reaches_the_served_command(server, tmp_path, reaper):
    before = len(server.served())
    p = subprocess.Popen(
        [sys.executable, "-m", "quadwind", "batch", "paper-s1", "--runs", "2000", "--out", "mc"],
        env=server.env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a terminal's process gets SIGINT; one started in the background of a shell script
        # (as this suite may be) ignores it from birth, and then so does the served command
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    reaper(p)
    child = _wait_for_child(server, before, p)  # flying
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    time.sleep(1.5)  # the server reaps its children once a second
    assert not Path(f"/proc/{child}").exists()


@pytest.mark.parametrize("fd", [0, 1, 2])
def test_a_closed_standard_stream_runs_the_command_without_the_server(server, tmp_path, fd):
    # the closed stream's number went to the connection, which the child took for it
    before = len(server.served())
    p = quadwind("scenario", "list", env=server.env, cwd=tmp_path, preexec_fn=lambda: os.close(fd))
    assert len(server.served()) == before, p.stderr


def test_a_command_with_stdout_closed_ends_without_a_traceback(server, tmp_path):
    # its exit flushed sys.stdout, which Python sets to None for a closed descriptor
    for env in (server.env, dict(server.env, QUADWIND_SERVER="off")):
        p = quadwind("scenario", "list", env=env, cwd=tmp_path, preexec_fn=lambda: os.close(1))
        assert p.returncode == 0 and p.stderr == "", p.stderr


def test_an_edit_of_any_package_file_changes_the_socket(monkeypatch, tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "scenarios").mkdir(parents=True)
    (pkg / "model.py").write_text("K = 1.0\n")
    (pkg / "scenarios" / "s.toml").write_text("duration = 100.0\n")
    monkeypatch.setattr(srv, "PACKAGE", pkg)
    first = srv.key({})
    (pkg / "model.py").write_text("K = 2.0\n")  # same length, other bytes
    second = srv.key({})
    (pkg / "scenarios" / "s.toml").write_text("duration = 1.50\n")  # a data file
    assert len({first, second, srv.key({})}) == 3


def test_a_killed_script_ends_its_command_and_ignored_signals_stay_ignored(
    server, tmp_path, reaper
):
    # nohup: SIGHUP ignored by the script, so by its command too
    nohup = {"preexec_fn": lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN)}
    p, child = _long_batch(server, tmp_path, reaper, **nohup)
    p.send_signal(signal.SIGHUP)
    time.sleep(1.0)
    assert p.poll() is None and Path(f"/proc/{child}").exists()  # both still flying
    p.kill()  # the script dies without a word: its command must not fly on for minutes
    p.wait()
    deadline = time.monotonic() + 30
    while Path(f"/proc/{child}").exists() and _state(child) != "Z":
        assert time.monotonic() < deadline, "the command outlived its script"
        time.sleep(0.2)


def test_a_script_killed_while_stopped_ends_its_command(server, tmp_path, reaper):
    # Ctrl-Z stops the command with its script; `kill -9 %1` then left the command stopped
    # for good, with the watch that would have ended it.  The script runs as a shell's job
    # does, in a process group of its own under a parent of the same session: in pytest's
    # group, orphaned when the suite itself was started in a new session (setsid, a CI
    # runner), the kernel discards a stop signal, and the script never stopped
    p, child = _long_batch(server, tmp_path, reaper, process_group=0)
    p.send_signal(signal.SIGTSTP)
    deadline = time.monotonic() + 30
    while not (_state(p.pid) == "T" and _state(child) == "T"):
        assert time.monotonic() < deadline, (_state(p.pid), _state(child))
        time.sleep(0.05)
    p.kill()
    p.wait()
    deadline = time.monotonic() + 30
    while _state(child) not in ("Z", "gone"):
        assert time.monotonic() < deadline, f"the command outlived its script: {_state(child)}"
        time.sleep(0.2)


def test_a_command_killed_by_a_signal_kills_its_script_the_same_way(server, tmp_path, reaper):
    p, child = _long_batch(server, tmp_path, reaper)
    os.kill(child, signal.SIGKILL)  # the OOM killer, say
    _, err = p.communicate(timeout=60)
    assert p.returncode == -signal.SIGKILL, err  # as a direct run's process would
    assert b"Traceback" not in err


def _long_batch(server, cwd, reaper, **popen) -> tuple[subprocess.Popen, int]:
    """Start a served batch of minutes; the script's process and the server's child."""
    before = len(server.served())
    argv = ["batch", "paper-s1", "--runs", "4000", "--out", "mc", "--no-progress"]
    p = subprocess.Popen(
        [sys.executable, "-m", "quadwind", *argv],
        env=server.env,
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        **popen,
    )
    reaper(p)
    return p, _wait_for_child(server, before, p)


def _wait_for_child(server, before, p) -> int:
    """The pid of the server's child for ``p``, once it runs the command.

    The server logs the child when it forks it; the command starts only after the script's
    "go", when the child starts the thread that watches the connection (a child killed
    before that has run nothing, and the script would fly the command itself).
    """
    deadline = time.monotonic() + 120
    while len(server.served()) == before:
        assert time.monotonic() < deadline and p.poll() is None
        time.sleep(0.1)
    child = int(server.served()[-1].split("[", 1)[1].split("]", 1)[0])
    while len(os.listdir(f"/proc/{child}/task")) < 2:
        assert time.monotonic() < deadline and p.poll() is None
        time.sleep(0.05)
    return child


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def test_garbage_on_the_socket_leaves_the_server_serving(server, tmp_path):
    (path,) = Path(server.env["QUADWIND_SERVE_DIR"]).glob("*.sock")
    for junk in (b"\x00" * 8 + b"[]", (16).to_bytes(8, "big") + b'{"argv": [1, 2]}', b"x"):
        with socket.socket(socket.AF_UNIX) as s:
            s.connect(str(path))
            s.sendall(junk)
    p = quadwind("scenario", "list", env=server.env, cwd=tmp_path)
    assert p.returncode == 0 and "paper-s1 " in p.stdout
    assert server.proc.poll() is None


def test_a_symlinked_socket_folder_is_not_used(server, tmp_path):
    link = tmp_path / "link"
    link.symlink_to(Path(server.env["QUADWIND_SERVE_DIR"]))
    before = len(server.served())
    p = quadwind(
        "scenario", "list", env=dict(server.env, QUADWIND_SERVE_DIR=str(link)), cwd=tmp_path
    )
    assert p.returncode == 0 and "paper-s1 " in p.stdout
    assert len(server.served()) == before  # run by the script itself


def test_stop_and_a_second_server(tmp_path):
    s = Server()
    try:
        again = quadwind("serve", env=s.env, cwd=tmp_path)
        assert again.returncode == 2 and again.stderr.count("\n") == 1
        assert "already serves" in again.stderr
        sock = Path(s.env["QUADWIND_SERVE_DIR"])
        assert len(list(sock.glob("*.sock"))) == 1
        stop = quadwind("serve", "--stop", env=s.env, cwd=tmp_path)
        assert stop.returncode == 0, stop.stderr
        assert s.proc.wait(timeout=60) == 0
        assert not list(sock.glob("*.sock"))  # its socket is gone
        p = quadwind("scenario", "list", env=s.env, cwd=tmp_path)  # and commands run as before
        assert p.returncode == 0 and "paper-s1 " in p.stdout
        assert quadwind("serve", "--stop", env=s.env, cwd=tmp_path).returncode == 1
    finally:
        s.close()


def test_a_server_whose_socket_is_taken_stops():
    # two servers started at once both bind: the later one's socket replaces the earlier
    # one's, which then served nobody (and no --stop could reach it) until idle for an hour
    s = Server()
    try:
        (path,) = Path(s.env["QUADWIND_SERVE_DIR"]).glob("*.sock")
        path.unlink()
        with socket.socket(socket.AF_UNIX) as other:
            other.bind(str(path))  # the other server's
            assert s.proc.wait(timeout=60) == 0
            assert "its socket was removed or taken" in s.log.read_text()
            assert path.exists()  # the other's is left alone
    finally:
        s.close()


def test_import_quadwind_loads_neither_numpy_nor_numba():
    # what lets the script reach a server in milliseconds
    code = "import sys, quadwind.cli; print('numpy' in sys.modules, 'numba' in sys.modules)"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.stdout.split() == ["False", "False"], p.stderr


def _request(argv, **over) -> dict:
    return {
        "argv": argv,
        "identity": srv.identity(),
        "env": dict(os.environ),
        "streams": [{}, {}, {}],
        "umask": 0o022,
        "rlimits": {},
        "nice": os.getpriority(os.PRIO_PROCESS, 0),
        "ignored": [],
        **over,
    }


class _Script:
    """A script's end of a connection whose request the server's :func:`_answer` took."""

    def __init__(self, request, fds, hang_up=False, others=(), keep=False):
        from quadwind.cli import server

        with tempfile.TemporaryDirectory() as d, socket.socket(socket.AF_UNIX) as lst:
            lst.bind(f"{d}/s")
            lst.listen(1)
            self.sock = socket.socket(socket.AF_UNIX)
            self.sock.connect(f"{d}/s")
            conn, _ = lst.accept()
            srv.send(self.sock, request, fds)
            if hang_up:  # before the child's pid reply, as a script interrupted then does
                self.sock.close()
            me = os.getpid()
            try:
                self.pid, _ = server._answer(conn, lst, others)
            finally:
                if os.getpid() != me:  # a child gone back to the caller's code: pytest's
                    os._exit(7)
            if keep:  # as the server does, until it has reaped the child
                self.conn = conn
            else:
                conn.close()
        self.reply = srv.lines(self.sock)

    def status(self) -> int:
        self.sock.close()  # (again, if it hung up)
        _, status = os.waitpid(self.pid, 0)
        return os.WEXITSTATUS(status) if os.WIFEXITED(status) else -os.WTERMSIG(status)


def test_a_ctrl_c_relayed_before_go_interrupts_the_command(tmp_path):
    # the script passes a Ctrl-C on as soon as it has the child's pid, before its "go"
    # reaches the child: that was "internal error in the served command: KeyboardInterrupt()"
    # (the child waited for "go" outside main()'s handler), and the script died of SIGINT
    err = tmp_path / "err"
    fds = [
        os.open(os.devnull, os.O_RDONLY),
        os.open(os.devnull, os.O_WRONLY),
        os.open(err, os.O_WRONLY | os.O_CREAT, 0o600),
        os.open(tmp_path, os.O_RDONLY),
    ]
    script = _Script(_request(["models"]), fds)
    for fd in fds:
        os.close(fd)
    assert next(script.reply) == f"pid {script.pid}"  # the child has adopted the process
    os.killpg(script.pid, signal.SIGINT)
    time.sleep(0.2)  # the child is waiting for "go": a signal it took now would end it
    try:
        script.sock.sendall(b"go\n")
    except OSError:
        pass
    rest = list(script.reply)
    assert err.read_text() == "quadwind: interrupted\n"
    assert rest == ["exit 130"] and script.status() == 130


def test_a_ctrl_c_for_the_server_just_after_the_fork_is_not_the_commands(tmp_path, monkeypatch):
    # a child holds the relayed signals from the fork on; one that reached it before it had
    # left the server's process group came from the server's terminal, and interrupted the
    # command once it started
    real = os.setpgid

    def setpgid(pid, pgid):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C in the server's terminal, just then
        real(pid, pgid)

    monkeypatch.setattr(os, "setpgid", setpgid)
    err = tmp_path / "err"
    fds = [0, 1, os.open(err, os.O_WRONLY | os.O_CREAT, 0o600), os.open(tmp_path, os.O_RDONLY)]
    script = _Script(_request(["models"]), fds)
    monkeypatch.undo()
    for fd in fds[2:]:
        os.close(fd)
    assert next(script.reply) == f"pid {script.pid}"
    script.sock.sendall(b"go\n")
    assert list(script.reply) == ["exit 0"], err.read_text()
    assert script.status() == 0 and err.read_text() == ""


def test_a_script_gone_before_the_pid_reply_leaves_the_child_silent(tmp_path):
    # a Ctrl-C before the script has the pid ends it with "quadwind: interrupted" and 130;
    # the child then also wrote "internal error in the served command: BrokenPipeError"
    err = tmp_path / "err"
    fds = [0, 1, os.open(err, os.O_WRONLY | os.O_CREAT, 0o600), os.open(tmp_path, os.O_RDONLY)]
    script = _Script(_request(["models"]), fds, hang_up=True)
    for fd in fds[2:]:
        os.close(fd)
    assert script.status() == 1 and err.read_text() == ""


def test_a_signal_just_after_the_fork_does_not_run_the_server_in_the_child(monkeypatch):
    # a Ctrl-C (in the server's terminal) or SIGTERM that reaches a child before it has
    # reset the server's handlers raised KeyboardInterrupt there: the child went back to the
    # server's loop, whose `finally` removed the server's socket
    from quadwind.cli import server

    r, w = os.pipe()

    def child(conn, fds, request):
        os.kill(os.getpid(), signal.SIGINT)  # as if it came between the fork and here
        os.write(w, b"held")
        os._exit(0)

    monkeypatch.setattr(server, "_child", child)
    script = _Script(_request(["models"]), [0, 1, 2, 0])
    os.close(w)
    assert script.status() == 0 and os.read(r, 16) == b"held"
    os.close(r)
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) & set(srv.RELAYED) == set()


def test_a_child_holds_no_connection_of_another_command(monkeypatch):
    # a child that held the connection of a command forked before it kept that command's
    # script, when its child ended without a status line, waiting until this one ended
    from quadwind.cli import server

    r, w = os.pipe()
    running, its_script = socket.socketpair()  # the server's end of a running command's

    def child(conn, fds, request):
        os.write(w, b"held" if _is_open(running.fileno()) else b"closed")
        os._exit(0)

    monkeypatch.setattr(server, "_child", child)
    script = _Script(_request(["models"]), [0, 1, 2, 0], others=[running])
    os.close(w)
    assert script.status() == 0 and os.read(r, 16) == b"closed"
    os.close(r)
    assert _is_open(running.fileno())  # the server's own stays open
    running.close()
    its_script.close()


def _is_open(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True


def test_a_refused_adoption_sends_the_script_on_at_once(monkeypatch):
    # the script waited for the end of its connection, which the server closes when it
    # reaps the child (up to a second later), before it ran the command itself
    from quadwind.cli import server

    def refuse(fds, request):
        raise ValueError("not allowed to raise the maximum limit")

    monkeypatch.setattr(server, "_adopt", refuse)
    script = _Script(_request(["models"]), [0, 1, 2, 0], keep=True)
    script.sock.settimeout(30)
    assert next(script.reply, "") == "refused"
    assert script.status() == 1
    script.conn.close()


def test_a_reset_connection_is_a_missing_status_not_a_traceback(capsys):
    # a child that gave up waiting for "go" (10 s: a script stopped with Ctrl-Z just then)
    # ends with "go" unread, which resets the script's connection: an OSError out of the
    # script's loop over the replies, a traceback
    import select

    ours, server_end = socket.socketpair()
    saved = {sig: signal.getsignal(sig) for sig in (*srv.RELAYED, signal.SIGTSTP)}

    def child():
        server_end.recv(1 << 16)
        server_end.sendall(f"pid {2**22 + 1}\n".encode())  # above any pid: relays reach none
        select.select([server_end], [], [], 30)  # the "go": left unread
        server_end.close()

    t = threading.Thread(target=child)
    t.start()
    try:
        with ours:
            code = srv._talk(ours, _request(["models"]), [])
    finally:
        t.join()
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    assert code == 1 and "ended without an exit status" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# a served command has the caller's powers, no more: a caller the kernel confines otherwise
# than the server runs the command itself

TINY = ["--set", "simulation.duration=0.01", "--quiet"]


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} is not installed (.ci/run installs it)")
    if os.geteuid() != 0:
        pytest.skip(f"{name} confines a caller here only when the tests run as root")
    return path


def _quadwind_line(*argv) -> str:
    return shlex.join([sys.executable, "-m", "quadwind", *argv])


def test_a_caller_without_a_capability_of_the_server_runs_the_command_itself(server, tmp_path):
    # without cap_dac_override, root may not write into another user's folder; the server's
    # child, with every capability, wrote there
    capsh = _tool("capsh")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o755)
    os.chown(locked, 1001, 1001)
    before = len(server.served())
    line = _quadwind_line("run", "paper-s1", *TINY, "--out", str(locked / "out"))
    p = subprocess.run(
        [capsh, "--drop=cap_dac_override", "--", "-c", line],
        env=server.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert len(server.served()) == before, p.stderr
    assert p.returncode != 0 and "Permission denied" in p.stderr, p.stderr
    assert list(locked.iterdir()) == []


def test_a_caller_of_another_group_runs_the_command_itself(server, tmp_path):
    # its files are of the caller's group, as the command's own process writes them (the
    # server's child wrote root:root)
    setpriv = _tool("setpriv")
    before = len(server.served())
    p = subprocess.run(
        [setpriv, "--regid", "1001", "--clear-groups", sys.executable, "-m", "quadwind"]
        + ["run", "paper-s1", *TINY, "--out", "out"],
        env=server.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert len(server.served()) == before
    written = [f for f in (tmp_path / "out").rglob("*") if f.is_file()]
    assert written and {f.stat().st_gid for f in written} == {1001}


def test_a_caller_in_another_network_namespace_runs_the_command_itself(server, tmp_path):
    # unshare -n: the server's child was in the host's network, loopback and all
    unshare = _tool("unshare")
    probe = "import socket; socket.create_connection(('127.0.0.1', 9), 1)"
    host = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    confined = subprocess.run(
        [unshare, "-n", sys.executable, "-c", probe], capture_output=True, text=True
    )
    assert "Network is unreachable" in confined.stderr, (host.stderr, confined.stderr)
    before = len(server.served())
    p = subprocess.run(
        [unshare, "-n", sys.executable, "-m", "quadwind", "scenario", "list"],
        env=server.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0 and "paper-s1 " in p.stdout, p.stderr
    assert len(server.served()) == before


# how the kernel schedules and treats the caller: a fork has the server's, and the child
# kept it (ionice -c3: the command's "none: prio 0"; chrt -i: policy 0)
@pytest.mark.parametrize(
    "wrapper",
    [["ionice", "-c3"], ["chrt", "-i", "0"], ["choom", "-n", "1000", "--"], ["setarch", "-R"]],
    ids=["ionice", "chrt", "choom", "setarch"],
)
def test_a_caller_scheduled_otherwise_than_the_server_runs_the_command_itself(
    server, tmp_path, wrapper
):
    tool = shutil.which(wrapper[0])
    if tool is None:
        pytest.skip(f"{wrapper[0]} is not installed")
    probe = (
        "import os, shutil, subprocess\n"
        "io = shutil.which('ionice')\n"
        "print(os.sched_getscheduler(0), os.sched_getparam(0),\n"
        "      open('/proc/self/personality').read(), open('/proc/self/oom_score_adj').read(),\n"
        "      io and subprocess.run([io, '-p', str(os.getpid())], capture_output=True).stdout)\n"
    )
    plain, wrapped = (
        subprocess.run([*w, sys.executable, "-c", probe], capture_output=True, text=True)
        for w in ([], [tool, *wrapper[1:]])
    )
    assert plain.returncode == wrapped.returncode == 0, (plain.stderr, wrapped.stderr)
    if plain.stdout == wrapped.stdout:
        pytest.skip(f"{shlex.join(wrapper)} changes nothing here (the tests run so already)")
    before = len(server.served())
    p = subprocess.run(
        [tool, *wrapper[1:], sys.executable, "-m", "quadwind", "scenario", "list"],
        env=server.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0 and "paper-s1 " in p.stdout, p.stderr
    assert len(server.served()) == before


def test_a_caller_with_ld_preload_runs_the_command_itself(server, tmp_path):
    # the variable reached the server's child, the library did not: the exec maps it
    before = len(server.served())
    preload = dict(server.env, LD_PRELOAD="libm.so.6")
    p = quadwind("scenario", "list", env=preload, cwd=tmp_path)
    assert p.returncode == 0 and "paper-s1 " in p.stdout, p.stderr
    assert len(server.served()) == before
    for name in ("LD_LIBRARY_PATH", "LD_AUDIT", "GLIBC_TUNABLES", "MALLOC_ARENA_MAX"):
        assert srv.key(dict(server.env, **{name: "1"})) != srv.key(server.env), name


def test_a_served_command_has_the_callers_nice_value_and_resource_limits(server, tmp_path, reaper):
    import resource

    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    soft = min(hard, 700) if hard != resource.RLIM_INFINITY else 700

    def lowered():
        os.nice(10)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))

    p, child = _long_batch(server, tmp_path, reaper, preexec_fn=lowered)
    try:
        nice = int(Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1].split()[16])
        limits = Path(f"/proc/{child}/limits").read_text()
    finally:
        p.kill()
        p.wait()
    assert nice == os.getpriority(os.PRIO_PROCESS, 0) + 10
    (line,) = [ln for ln in limits.splitlines() if ln.startswith("Max open files")]
    assert line.split()[3] == str(soft), line


_LANDLOCKED = """\
import ctypes, os, struct, sys
libc = ctypes.CDLL(None, use_errno=True)
# writes of files and folders handled, none allowed; CAP_SYS_ADMIN instead of no_new_privs
# (which the server would see)
attr = struct.pack("QQQ", (1 << 1) | (1 << 7) | (1 << 8), 0, 0)
fd = libc.syscall(444, ctypes.create_string_buffer(attr), len(attr), 0)
if fd < 0 or libc.syscall(446, fd, 0) != 0:
    sys.exit(77)
os.execv(sys.executable, [sys.executable, "-m", "quadwind", *sys.argv[1:]])
"""


def test_a_caller_that_landlock_confines_runs_the_command_itself(server, tmp_path):
    # Landlock leaves no trace in /proc; the server's child wrote where it forbade writes
    if os.geteuid() != 0 or platform.machine() not in ("x86_64", "aarch64", "riscv64"):
        pytest.skip("Landlock without no_new_privs needs root here (syscall 444/446)")
    wrapper = tmp_path / "landlocked.py"
    wrapper.write_text(_LANDLOCKED)
    before = len(server.served())
    p = subprocess.run(
        [sys.executable, str(wrapper), "run", "paper-s1", *TINY, "--out", "out"],
        env=server.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if p.returncode == 77:
        pytest.skip("this kernel has no Landlock")
    assert len(server.served()) == before, p.stderr
    assert p.returncode != 0 and not (tmp_path / "out").exists(), p.stderr


def test_a_caller_that_claims_the_servers_identity_is_still_refused(server, tmp_path):
    # the identity a caller sends is its word; the kernel's account of its process decides
    capsh = _tool("capsh")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o755)
    os.chown(locked, 1001, 1001)
    # this process's identity: the server's
    request = _request(["run", "paper-s1", *TINY, "--out", str(locked / "out")])
    (path,) = Path(server.env["QUADWIND_SERVE_DIR"]).glob("*.sock")
    liar = tmp_path / "liar.py"
    liar.write_text(
        "import json, os, sys\n"
        "from quadwind.cli import serve as srv\n"
        f"s = srv.connect(__import__('pathlib').Path({str(path)!r}))\n"
        "fds = [os.open(os.devnull, os.O_RDONLY), 1, 2, os.open('.', os.O_RDONLY)]\n"
        f"srv.send(s, json.loads({json.dumps(json.dumps(request))}), fds)\n"
        "first = next(srv.lines(s), '')\n"
        "if first.startswith('pid '):\n"
        "    s.sendall(b'go\\n')\n"
        "print(first, *srv.lines(s))\n"
    )
    before = len(server.served())
    p = subprocess.run(
        [capsh, "--drop=cap_dac_override", "--", "-c", shlex.join([sys.executable, str(liar)])],
        env=server.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert not p.stdout.startswith("pid "), p.stdout
    assert len(server.served()) == before
    assert list(locked.iterdir()) == []


def test_an_edited_file_the_server_imported_is_not_served_stale(tmp_path):
    # a module outside the package (pyarrow's parquet/core.py, say) edited in place: the
    # socket's name does not change, and the server ran the command with the old code
    lib = tmp_path / "lib"
    lib.mkdir()
    hook = lib / "sitecustomize.py"  # imported by every interpreter with lib on its path
    hook.write_text("WORD = 'old'\n")
    path = os.pathsep.join(filter(None, [str(lib), os.environ.get("PYTHONPATH")]))
    s = Server(PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1")
    try:
        listed = quadwind("scenario", "list", env=s.env, cwd=tmp_path)
        assert listed.returncode == 0 and len(s.served()) == 1, listed.stderr
        hook.write_text("WORD = 'edited'\n")
        again = quadwind("scenario", "list", env=s.env, cwd=tmp_path)
        assert again.returncode == 0 and "paper-s1 " in again.stdout, again.stderr
        assert len(s.served()) == 1  # run by the script itself
        assert s.proc.wait(timeout=60) == 0
        assert f"{hook} changed" in s.log.read_text()
    finally:
        s.close()


@pytest.mark.parametrize("pidfd", [True, False], ids=["pidfd", "older-kernel"])
def test_the_kernels_account_of_a_peer_of_the_same_identity_matches(monkeypatch, pidfd):
    from quadwind.cli import server

    if not pidfd:  # kernels before 6.5 have no SO_PEERPIDFD: the start time guards the pid
        monkeypatch.setattr(server, "SO_PEERPIDFD", None)
    ours, theirs = socket.socketpair()
    with ours, theirs:
        own = {**srv.identity(), **server.conduct(os.getpid())}
        assert srv.differs(own, server._peer(ours)) is None


def test_where_the_kernel_names_no_peer_a_caller_is_still_served(monkeypatch, tmp_path):
    # macOS and the BSDs have no SO_PEERCRED and no /proc: there the user is the guard, and
    # a server that asked the kernel for the peer's identity declined every command
    monkeypatch.delattr(socket, "SO_PEERCRED")
    err = tmp_path / "err"
    fds = [0, os.open(os.devnull, os.O_WRONLY), os.open(err, os.O_WRONLY | os.O_CREAT, 0o600)]
    fds.append(os.open(tmp_path, os.O_RDONLY))
    script = _Script(_request(["models"]), fds)
    for fd in fds[1:]:
        os.close(fd)
    assert next(script.reply) == f"pid {script.pid}"
    script.sock.sendall(b"go\n")
    assert list(script.reply) == ["exit 0"], err.read_text()
    assert script.status() == 0


def test_a_replaced_compiled_library_is_a_changed_file_and_shared_memory_is_not(tmp_path):
    # a library loaded without a module (libarrow, LLVM: ctypes, the dynamic linker) is
    # known only from the process's mappings; a shared anonymous mapping shows there as
    # "/dev/zero (deleted)", which is no replaced file
    import ctypes
    import mmap

    from quadwind.cli import server

    libm = _loaded("libm.so")  # the interpreter's own
    if libm is None:
        pytest.skip("no libm.so is mapped into this interpreter")
    lib = tmp_path / "libcopy.so"
    shutil.copy(libm, lib)
    ctypes.CDLL(str(lib))
    shared = mmap.mmap(-1, 4096, flags=mmap.MAP_SHARED)
    try:
        imported = server.Imported()
        assert str(lib) in imported.files
        assert imported.changed() is None
        new = tmp_path / "libnew.so"
        shutil.copy(lib, new)
        new.replace(lib)  # as an installer replaces it
        assert imported.changed() == str(lib)
    finally:
        shared.close()


def _loaded(name: str) -> str | None:
    """The path of a library of this name mapped into this process."""
    for line in Path("/proc/self/maps").read_text().splitlines():
        path = line.split(maxsplit=5)[-1]
        if f"/{name}" in path and path.startswith("/"):
            return path.split(" (deleted)")[0]
    return None
