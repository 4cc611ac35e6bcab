"""``quadwind serve``: the server, and the forked child that runs one command.

See :mod:`quadwind.cli.serve` for what the script sends and when it runs a command itself.
"""

from __future__ import annotations

import io
import os
import platform
import signal
import socket
import struct
import sys
import threading
import time

from .errors import say
from .exit import exit_status, run_exit_handlers
from .serve import (
    POSIX,
    RELAYED,
    connect,
    differs,
    identity,
    key,
    lines,
    private,
    receive,
    same_user,
    serve_dir,
)

POLL_S = 1.0  # how often the server reaps its finished children
LOOK_S = 5.0  # how often it hashes its files, to stop when they change
N_FDS = 4  # stdin, stdout, stderr, the working directory
# Linux 6.5; Python 3.11 lacks the name.  77 where the architecture takes the generic
# numbers (elsewhere another option's, whose int would be closed as a descriptor)
SO_PEERPIDFD = getattr(socket, "SO_PEERPIDFD", None)
if SO_PEERPIDFD is None and platform.machine() in ("x86_64", "i686", "aarch64", "riscv64"):
    SO_PEERPIDFD = 77
# ioprio_get's number: its own on x86, the generic table's where the architecture uses it
IOPRIO_GET = {"x86_64": 252, "i686": 290, "aarch64": 31, "riscv64": 31}.get(platform.machine())
IOPRIO_WHO_PROCESS = 1


def _stamp(path: str) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    # the inode and the change time too: a copy that keeps the time (cp -p, rsync -t, a
    # reinstall) is another file
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


class Imported:
    """The files of the modules and libraries this process has loaded, as they were then.

    A command runs the code the server loaded, not what is on disk now.  The socket's
    name (:func:`quadwind.cli.serve.key`) covers the package's own files; an edit of a
    dependency in place (pyarrow's ``parquet/core.py``) leaves it as it was, so the server
    itself compares, before each command, every file of ``sys.modules`` and every file
    mapped into it (``/proc/self/maps``: the compiled libraries) with what it was when
    loaded: 2-3 ms for the 800 files of a warm server.
    """

    def __init__(self) -> None:
        self.files: dict[str, tuple | None] = {}
        self._modules = -1
        self._update()

    def _update(self) -> None:
        if len(sys.modules) == self._modules:  # nothing imported since: nothing new mapped
            return
        self._modules = len(sys.modules)
        for module in list(sys.modules.values()):
            path = getattr(module, "__file__", None)
            if isinstance(path, str):
                self.files.setdefault(path, _stamp(path))
        try:
            with open("/proc/self/maps") as f:
                maps = f.read().splitlines()
        except OSError:  # not Linux: the modules' files alone
            maps = []
        for line in maps:
            fields = line.split(maxsplit=5)
            # a shared anonymous mapping is "/dev/zero (deleted)": no file of code
            if len(fields) == 6 and fields[5].startswith("/") and not fields[5].startswith("/dev/"):
                path = fields[5]
                if path.endswith(" (deleted)"):  # replaced since it was loaded
                    self.files.setdefault(path[: -len(" (deleted)")], None)
                else:
                    self.files.setdefault(path, _stamp(path))

    def changed(self) -> str | None:
        """The first file that is not as it was when loaded, or None."""
        self._update()
        for path, was in self.files.items():
            if _stamp(path) != was:
                return path
        return None


def _ioprio(pid: int) -> str:
    if IOPRIO_GET is None:  # an architecture whose number is not known here: not compared
        return ""
    import ctypes  # numba's import has loaded it: no cost in the server

    libc = ctypes.CDLL(None, use_errno=True)
    got = libc.syscall(IOPRIO_GET, IOPRIO_WHO_PROCESS, pid)
    return str(got) if got >= 0 else f"unreadable: {os.strerror(ctypes.get_errno())}"


def conduct(pid: int) -> dict[str, str]:
    """How the kernel schedules process ``pid`` and treats it, beyond what it may do.

    Its scheduling policy (with the reset-on-fork flag) and real-time priority (``chrt``),
    I/O priority (``ionice``), ``oom_score_adj`` (``choom``) and personality (``setarch``:
    address randomisation, the 32-bit layout).  A fork has the server's, which the child
    does not change; a caller whose differ runs the command itself.  (The nice value,
    CPU affinity, resource limits and umask the child takes from the script:
    :func:`_adopt`.)
    """
    found = {}
    try:
        found["sched"] = f"{os.sched_getscheduler(pid)} {os.sched_getparam(pid).sched_priority}"
    except OSError as exc:
        found["sched"] = f"unreadable: {exc.strerror}"
    found["ioprio"] = _ioprio(pid)
    for name in ("oom_score_adj", "personality"):
        try:
            with open(f"/proc/{pid}/{name}") as f:
                found[name] = f.read().strip()
        except OSError as exc:
            found[name] = f"unreadable: {exc.strerror}"
    return found


def _peer(conn: socket.socket) -> dict | None:
    """The identity of the process at the other end of ``conn``, as the kernel tells it.

    What the caller sends of itself is its word; this is the kernel's account of the
    process that connected (``SO_PEERCRED``).  None if it cannot be known.
    """
    pid = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12))[0]
    if pid <= 0:  # in a pid namespace this one does not see
        return None
    try:
        pidfd = -1 if SO_PEERPIDFD is None else conn.getsockopt(socket.SOL_SOCKET, SO_PEERPIDFD)
    except OSError:
        pidfd = -1
    try:
        start = _started(pid)
        found = {**identity(pid), **conduct(pid)}
        # the peer may have ended and its pid gone to another process: what was read is
        # the peer's only if the peer is still there
        if pidfd >= 0:
            signal.pidfd_send_signal(pidfd, 0)  # ProcessLookupError once it has ended
        elif _started(pid) != start:  # older kernels: a pid of another process's since
            return None
        return found
    except OSError:
        return None
    finally:
        if pidfd >= 0:
            os.close(pidfd)


def _started(pid: int) -> str:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[19]  # field 22, after the command's name


def _warm() -> None:
    """Do once what every command's process would: imports, numba's set-up, the kernel load."""
    import pyarrow.parquet  # noqa: F401  (the writers of every run folder)

    from .. import metrics, output, sim  # noqa: F401

    cfg = sim.load("paper-s1", ["simulation.duration=0.01"])
    sim.simulate(cfg)


def _valid(request) -> bool:
    if not isinstance(request, dict):
        return False
    argv, env, streams = request.get("argv"), request.get("env"), request.get("streams")
    return (
        isinstance(argv, list)
        and all(isinstance(a, str) for a in argv)
        and isinstance(env, dict)
        and all(isinstance(k, str) and isinstance(v, str) for k, v in env.items())
        and isinstance(streams, list)
        and len(streams) == 3
        and all(isinstance(s, dict) for s in streams)
        and isinstance(request.get("umask"), int)
        and isinstance(request.get("rlimits"), dict)
        and isinstance(request.get("nice"), int)
        and isinstance(request.get("ignored"), list)
    )


def _adopt(fds: list[int], request: dict) -> None:
    """Become the script's process: its streams, place, environment, limits and signals."""
    import resource

    os.setpgid(0, 0)  # a Ctrl-C in the server's terminal is not meant for the command
    for sig in RELAYED:  # nor one held since the fork (the script cannot know this pid yet)
        signal.signal(sig, signal.SIG_IGN)  # which discards it
    for target, fd in enumerate(fds[:3]):
        os.dup2(fd, target)
    os.fchdir(fds[3])
    for fd in fds:
        if fd > 2:
            os.close(fd)
    # the streams as the script's Python had set them up (PYTHONUNBUFFERED, the locale's
    # encoding and errors, line buffering on a terminal)
    made = []
    for fd, mode, spec in zip((0, 1, 2), "rww", request["streams"], strict=True):
        raw = io.FileIO(fd, mode, closefd=False)
        unbuffered = mode == "w" and bool(spec.get("write_through"))  # python -u
        made.append(
            io.TextIOWrapper(
                raw
                if unbuffered
                else (io.BufferedReader if mode == "r" else io.BufferedWriter)(raw),
                encoding=str(spec.get("encoding") or "utf-8"),
                errors=str(spec.get("errors") or "strict"),
                line_buffering=bool(spec.get("line_buffering")),
                write_through=unbuffered,
            )
        )
    sys.stdin, sys.stdout, sys.stderr = made
    os.environ.clear()
    os.environ.update(request["env"])
    os.umask(request["umask"])
    for name, (soft, hard) in request["rlimits"].items():
        which = getattr(resource, name, None)
        if which is not None and resource.getrlimit(which) != (soft, hard):
            resource.setrlimit(which, (soft, hard))  # ValueError above the hard limit: refused
    if request.get("affinity") is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, request["affinity"])
    if os.getpriority(os.PRIO_PROCESS, 0) != request["nice"]:
        os.setpriority(os.PRIO_PROCESS, 0, request["nice"])  # PermissionError: refused
    for sig in (*RELAYED, signal.SIGTSTP):
        signal.signal(sig, signal.SIG_IGN if int(sig) in request["ignored"] else signal.SIG_DFL)
    if int(signal.SIGINT) not in request["ignored"]:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.argv = ["quadwind", *request["argv"]]


def _watch(conn: socket.socket, done: threading.Event) -> None:
    """End the command if the script goes away before it has its exit status (kill -9)."""
    try:
        conn.settimeout(None)
        while conn.recv(64):
            pass
    except OSError:
        pass
    if not done.is_set():
        try:
            os.killpg(0, signal.SIGTERM)
        except OSError:
            pass


def _child(conn: socket.socket, fds: list[int], request: dict) -> None:
    """In the forked child: become the script's process, run its command, never return."""
    code = 1
    try:
        _adopt(fds, request)
    except BaseException:  # noqa: BLE001 - this copy cannot be the script's: it runs it itself
        try:  # at once: not once the server has reaped this child and closed its connection
            conn.sendall(b"refused\n")
        except BaseException:  # noqa: BLE001, S110
            pass
        os._exit(1)
    try:
        conn.sendall(f"pid {os.getpid()}\n".encode())
        conn.settimeout(10.0)
        go = next(lines(conn), None)
    except OSError:  # the script went away (a Ctrl-C before it had the pid): it has said so
        go = None
    if go != "go":
        os._exit(1)  # run nothing
    try:
        done = threading.Event()
        threading.Thread(target=_watch, args=(conn, done), daemon=True).start()
        from . import main

        try:
            # the relayed signals, held since the fork (_answer), reach the command only
            # where main()'s or this handler is ready for them: one relayed before "go" or
            # while the child got ready is the command's interruption, not an internal error
            signal.pthread_sigmask(signal.SIG_UNBLOCK, RELAYED)
            code = main(request["argv"])
        except SystemExit as exc:  # argparse's --help and its usage errors
            code = exc.code
        except KeyboardInterrupt:  # a Ctrl-C relayed before main() was ready for it
            print("quadwind: interrupted", file=sys.stderr)
            code = 130
        code = exit_status(code)
        try:
            main_thread = threading.main_thread()
            for t in threading.enumerate():  # as the interpreter's exit: wait for them
                if t is not main_thread and not t.daemon:
                    t.join()
            run_exit_handlers()
        except KeyboardInterrupt:  # a second Ctrl-C after the command: its status stands
            pass
        signal.pthread_sigmask(signal.SIG_BLOCK, RELAYED)  # so does a signal while it reports
        done.set()
        try:
            conn.sendall(f"exit {code}\n".encode())
        except OSError:  # the script is gone (killed): nobody to tell, nothing went wrong
            pass
    except BaseException as exc:  # noqa: BLE001 - the child must end here, whatever happened
        try:
            say(f"quadwind: internal error in the served command: {exc!r}")
            if request["env"].get("QUADWIND_TRACEBACK"):
                import traceback

                traceback.print_exc()
            sys.stderr.flush()
        except BaseException:  # noqa: BLE001, S110
            pass
    finally:
        os._exit(code if isinstance(code, int) else 1)


def _prepare_dir(d) -> None:
    from ..schema import ConfigError

    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not private(d):
        raise ConfigError(
            f"serve: {d}: must be a folder of yours (not a symlink) that nobody else may "
            "open (mode 0700); set QUADWIND_SERVE_DIR to another"
        )


def serve(idle_minutes: float = 60.0, stream=None) -> int:
    """Serve commands until stopped, idle for ``idle_minutes``, or the files change."""
    from ..schema import ConfigError

    out = stream or sys.stderr
    if not POSIX:
        raise ConfigError("serve: needs fork and Unix sockets that pass descriptors (POSIX)")
    d = serve_dir()
    _prepare_dir(d)
    own_key = key()
    path = d / f"{own_key}.sock"
    if len(str(path)) >= 100:
        raise ConfigError(
            f"serve: {path}: {len(str(path))} characters, over a socket path's "
            "limit; set QUADWIND_SERVE_DIR to a shorter folder"
        )
    busy = connect(path)
    if busy is not None:
        busy.close()
        raise ConfigError(
            f"a server already serves this code at {path} (`quadwind serve --stop` stops it)"
        )
    print("quadwind serve: loading (numba, the kernels) ...", file=out, flush=True)
    _warm()
    imported = Imported()
    # A fork copies only the forking thread; a lock another thread holds stays held in the
    # child.  The native threads started here (OpenBLAS's, jemalloc's in pyarrow) are shut
    # down or reset around a fork by their libraries' own handlers, as for multiprocessing's
    # fork; a Python thread would not be.
    if threading.active_count() > 1:
        raise RuntimeError(f"{threading.active_count()} Python threads before the first fork")

    def terminated(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminated)  # `kill`: stop as for Ctrl-C, socket removed
    signal.signal(signal.SIGHUP, terminated)
    path.unlink(missing_ok=True)  # ours: a socket of this name that nobody answers
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(str(path))
    srv.listen(16)
    srv.settimeout(POLL_S)
    inode = path.stat().st_ino
    print(
        f"quadwind serve: serving at {path} (pid {os.getpid()}); stop with Ctrl-C or "
        "`quadwind serve --stop`",
        file=out,
        flush=True,
    )
    last = next_look = time.monotonic()
    served = 0
    children: dict[int, socket.socket] = {}
    reason = "stopped"
    try:
        while True:
            _reap(children)
            _wake(children)
            if time.monotonic() - last > idle_minutes * 60:
                reason = f"idle for {idle_minutes:g} min"
                break
            if time.monotonic() >= next_look:
                next_look = time.monotonic() + LOOK_S
                try:
                    if key() != own_key:
                        reason = "its files changed (new commands run without this server)"
                        break
                except OSError:
                    pass
                changed = imported.changed()
                if changed:
                    reason = f"{changed} changed (new commands run without this server)"
                    break
                if not _still_at(path, inode):  # nobody can reach it: it would idle for an hour
                    reason = "its socket was removed or taken by another server"
                    break
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            last = time.monotonic()
            changed = imported.changed()
            if changed:  # the command would run the code loaded before the edit
                with conn:
                    try:
                        conn.sendall(b"stale\n")  # the script runs the command itself
                    except OSError:
                        pass
                reason = f"{changed} changed (new commands run without this server)"
                break
            pid, argv = _answer(conn, srv, list(children.values()))
            if isinstance(pid, int) and pid > 0:
                children[pid] = conn  # kept, to report how the child ended (_reap)
                served += 1
                print(f"quadwind serve: [{pid}] quadwind {argv}", file=out, flush=True)
                continue
            conn.close()
            if pid == "stop":
                break
            if pid == "declined":
                print(
                    f"quadwind serve: a caller whose {argv} is not the server's runs its "
                    "command itself",
                    file=out,
                    flush=True,
                )
    except KeyboardInterrupt:
        reason = "interrupted"  # Ctrl-C, SIGTERM or SIGHUP
    finally:
        srv.close()
        try:
            if path.stat().st_ino == inode:
                path.unlink()
        except OSError:
            pass
        _reap(children, wait=True)
    print(f"quadwind serve: {reason}; {served} commands served", file=out, flush=True)
    return 0


def _still_at(path, inode: int) -> bool:
    """Whether the socket at ``path`` is still the server's (two started at once: the later
    one's replaces it; a cleaner of /tmp may remove it)."""
    try:
        return path.stat().st_ino == inode
    except OSError:
        return False


def _answer(conn: socket.socket, srv: socket.socket, others=()) -> tuple:
    """Answer one connection; what came of it.

    ``("stop", "")``, ``(child's pid, command line)``, ``("declined", what differs)`` or
    ``(0, "")``.

    A caller the kernel lets do other things than the server (another user or group, other
    capabilities, namespaces, control group, seccomp filter, root folder or label), or
    schedules or treats otherwise (:func:`conduct`), is declined: a served command would
    have the server's powers and priorities instead of the caller's.

    ``others``: the connections of the children still running, which the new child closes:
    a copy there kept a script whose child ended without a status line (its adoption
    refused) waiting for the end of connection until that other command ended.
    """
    fds: list[int] = []
    pid = -1
    try:
        if not same_user(conn):
            return 0, ""
        request, fds = receive(conn)
        if isinstance(request, dict) and request.get("stop") is True:
            conn.sendall(b"stopping\n")
            return "stop", ""
        if len(fds) != N_FDS or not _valid(request):
            return 0, ""
        own = identity()
        # not Linux: no /proc, no SO_PEERCRED, nothing to compare (the user is the guard)
        if hasattr(socket, "SO_PEERCRED"):
            kernel, theirs = {**own, **conduct(os.getpid())}, _peer(conn)
        else:
            kernel = theirs = own
        other = differs(own, request.get("identity")) or differs(kernel, theirs)
        if other:
            conn.sendall(b"declined\n")
            return "declined", other
        # the child holds Ctrl-C, SIGTERM and SIGHUP until its command can take them
        # (_child): one that came before it had reset the server's handlers made it run the
        # server's own loop and finally (which removes the socket), or an "internal error"
        held = signal.pthread_sigmask(signal.SIG_BLOCK, RELAYED)
        try:
            pid = os.fork()
            if pid == 0:
                try:
                    srv.close()
                    for other in others:
                        other.close()
                    _child(conn, fds, request)
                finally:
                    os._exit(1)  # the child never goes back to the server's code
        finally:
            if pid != 0:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
        return pid, " ".join(request["argv"])
    except (OSError, ValueError):  # a client that went away or sent garbage: the next one
        return 0, ""
    finally:
        for fd in fds:
            os.close(fd)


def _wake(children: dict) -> None:
    """Continue the command of a script that is gone, so that its watch can end it.

    A command stopped with its script (Ctrl-Z) and the script then killed (``kill -9 %1``)
    stayed stopped for good, and with it the watch that would have ended it (and a
    ``quadwind serve --stop``, which waits for it).
    """
    import select

    poll = select.poll()
    pids = {}
    for pid, conn in children.items():
        poll.register(conn, select.POLLRDHUP if hasattr(select, "POLLRDHUP") else 0)
        pids[conn.fileno()] = pid
    for fd, events in poll.poll(0):
        if events & (select.POLLHUP | getattr(select, "POLLRDHUP", 0)):
            try:
                os.killpg(pids[fd], signal.SIGCONT)
            except OSError:
                pass


def _reap(children: dict, wait: bool = False) -> None:
    """Collect finished children; tell the script of one that a signal killed.

    A command that ends reports its own status; one killed by a signal (a crash, the OOM
    killer, ``kill -9``) cannot, and the script then dies of the same signal, as the
    command's own process would have.
    """
    while True:
        try:
            pid, status = os.waitpid(-1, 0 if wait else os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        conn = children.pop(pid, None)
        if conn is None:
            continue
        with conn:
            if os.WIFSIGNALED(status):
                try:
                    conn.sendall(f"signal {os.WTERMSIG(status)}\n".encode())
                except OSError:  # the script is gone too
                    pass
