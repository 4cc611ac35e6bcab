"""``quadwind serve``: a resident process that runs ``quadwind`` commands warm (the script's side).

A warm ``quadwind run paper-s1`` spends about 0.7 s before and around its flight on what
every new process pays: importing NumPy, numba and pyarrow, numba's set-up of its compiler
target and the load of the cached kernel (docs/performance.md).  ``quadwind serve``
(:mod:`quadwind.cli.server`) pays that once.  While it runs, the ``quadwind`` script
(:func:`forward`) hands each command to it over a Unix socket: the server forks, and the
child becomes the script's process as far as the command can tell (its standard streams
with their buffering and encoding, working directory, environment, umask, resource limits,
CPU affinity, nice value and ignored signals), runs the command with
:func:`quadwind.cli.main` and reports its exit status, which the script exits with.  The
child is a copy of a process that has done the imports and loaded the kernel, so the
command starts where a warm process would be, and computes the same bits.

When a command is *not* handed over, the script runs it itself, as without a server:

- no server is running, or its socket does not answer, or is not the user's own;
- the server was started from other code, files or settings.  The socket's name is a hash
  of every file of the package (its Python sources and its scenario, vehicle and league
  files) and where it lives, the interpreter, the library folders on ``sys.path`` and the
  compiled libraries, the control group, and the ``NUMBA_*``, ``PYTHON*``, ``QUADWIND_*``
  and thread-count (``OMP_*``, ``OPENBLAS_*``, ``MKL_*``) variables, which numba and the
  BLAS read once when they are imported, and those the dynamic linker and the C library
  read when the process starts (``LD_*``: ``LD_PRELOAD``, ``LD_LIBRARY_PATH``,
  ``LD_AUDIT``; ``GLIBC_TUNABLES``, ``MALLOC_*``), which a fork would carry without their
  effect.  Editing a file of the package therefore sends the next command past the old
  server, which notices within seconds and stops;
- a file the server has loaded changed since (a dependency's module edited in place, say
  pyarrow's ``parquet/core.py``, or a compiled library replaced): the server compares every
  file of its ``sys.modules`` and every file mapped into it with what it was when loaded
  before each command (2-3 ms), declines the command and stops.  Files a module merely
  reads (numba's ``.numba_config.yaml``) are not covered;
- the caller's process may do other things than the server's: the server compares what
  the kernel says of the caller's process (its pid from ``SO_PEERCRED``, then
  ``/proc/PID``) with its own: user and group ids, groups, capability sets, no_new_privs
  and seccomp state, namespaces, control groups, root folder and security label, and how
  the kernel schedules and treats it: scheduling policy and real-time priority, I/O
  priority, ``oom_score_adj`` and personality.  A child of the server has the server's,
  so a caller under ``capsh --drop``, ``setpriv``, ``unshare`` or ``chroot`` would have
  written, owned files or reached the network as the server, and one under ``ionice
  -c3``, ``chrt -i 0``, ``choom -n 1000`` or ``setarch -R`` would have run with the
  server's priorities and address layout; it runs the command itself.  (The nice value,
  CPU affinity, resource limits and umask the child takes from the script instead.)
  Landlock leaves no trace in ``/proc``; but a process it confines may not inspect one
  outside its domain, so the script, when it cannot read the server's ``/proc/PID/ns``,
  runs the command itself.  That check is the script's: a program of the user's own that
  talks to the socket from inside a Landlock domain is not held by it (connecting to a
  named socket is none of the rights Landlock handles, ABI 7 of Linux 6.18, so the domain
  cannot forbid it either).  (Linux; elsewhere the folder's mode and the user are the
  guards);
- a terminal stream is set to stop background writers (``stty tostop``), or a standard
  stream is closed;
- ``QUADWIND_SERVER=off`` is set, or the command is ``serve`` itself.

A served command does not read the terminal: when the script's standard input is one, the
child's is ``/dev/null`` (the child is not in the terminal's foreground group, and a read
would stop it; no quadwind command reads its input).  Signals the script receives (Ctrl-C,
SIGTERM, SIGHUP, Ctrl-Z and the continue after it) are passed on to the child's process
group, unless the script ignores them; if the script is killed outright, the child sees its
connection close and ends its command.

The socket lives in ``$QUADWIND_SERVE_DIR``, else ``$XDG_RUNTIME_DIR/quadwind``, else
``/tmp/quadwind-<uid>``: a real folder (not a symlink) only its owner may enter, which the
server creates (mode 0700); both sides check that the other end of the socket runs as the
same user.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import signal
import socket
import stat
import struct
import sys
import time
from pathlib import Path

from ..fingerprint import PACKAGE, digest
from ..schema import printable

# settings numba, the BLAS, Python, the dynamic linker and the C library read once, when
# they start (a library LD_PRELOAD names is mapped by the exec, not by a fork that has the
# variable): a server started under others must not run the command
_ENV_PREFIXES = (
    "NUMBA_",
    "PYTHON",
    "QUADWIND_",
    "OMP_",
    "OPENBLAS_",
    "MKL_",
    "LD_",
    "GLIBC_TUNABLES",
    "MALLOC_",
)
_ENV_IGNORED = ("QUADWIND_SERVE_DIR", "QUADWIND_SERVER", "QUADWIND_TRACEBACK")
_LIBRARIES = ("numpy", "numba", "llvmlite", "pyarrow")
RELAYED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
MAX_REQUEST = 1 << 20
POSIX = hasattr(os, "fork") and hasattr(socket, "send_fds") and hasattr(socket, "AF_UNIX")


def _package_digest() -> str:
    files = [p for p in PACKAGE.rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    return f"{PACKAGE.resolve()}\0{digest(files, PACKAGE)}"


def _cgroup() -> str:
    try:
        return Path("/proc/self/cgroup").read_text()
    except OSError:
        return ""


def key(environ=None) -> str:
    """The name of the socket that serves this code in this environment (a 20-digit hash)."""
    environ = os.environ if environ is None else environ
    h = hashlib.sha256()
    h.update(_package_digest().encode())
    # the interpreter (`python` and the script's `python3` are one) and its environment
    h.update(f"{os.path.realpath(sys.executable)}\0{sys.prefix}\0{sys.version}\0".encode())
    # a folder's time changes when a package is installed into it or removed from it
    for entry in sys.path[1:]:
        try:
            h.update(f"{entry}\0{os.stat(entry).st_mtime_ns}\0".encode())
        except OSError:
            h.update(f"{entry}\0-\0".encode())
    for lib in _LIBRARIES:
        spec = importlib.util.find_spec(lib)  # finds, does not import
        origin = getattr(spec, "origin", None)
        if origin:
            st = os.stat(origin)
            h.update(f"{lib}\0{origin}\0{st.st_mtime_ns}\0{st.st_size}\0".encode())
    h.update(_cgroup().encode())  # a job's memory and CPU allocation (SLURM, systemd-run)
    for k in sorted(environ):
        if k.startswith(_ENV_PREFIXES) and k not in _ENV_IGNORED:
            h.update(f"{k}={environ[k]}\0".encode())
    return h.hexdigest()[:20]


def serve_dir() -> Path:
    """The folder of the servers' sockets (see the module's docstring)."""
    if os.environ.get("QUADWIND_SERVE_DIR"):
        return Path(os.environ["QUADWIND_SERVE_DIR"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "quadwind"
    import tempfile  # 10 ms of imports: only where neither variable is set

    return Path(tempfile.gettempdir()) / f"quadwind-{os.getuid()}"


def private(d: Path) -> bool:
    """Whether ``d`` is a real folder (no symlink) of this user that nobody else may open."""
    try:
        st = os.lstat(d)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o077


def socket_path(environ=None) -> Path:
    return serve_dir() / f"{key(environ)}.sock"


def same_user(s: socket.socket) -> bool:
    """Whether the process at the other end of Unix socket ``s`` runs as this user."""
    if not hasattr(socket, "SO_PEERCRED"):  # not Linux: the folder's mode is the guard
        return True
    _, uid, _ = struct.unpack("3i", s.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12))
    return uid == os.getuid()


def reaches(s: socket.socket) -> bool:
    """Whether this process may look into the process at the other end of ``s``.

    A process that Landlock confines (``landlock_restrict_self``) leaves no trace of it in
    ``/proc``, but the kernel forbids it to inspect a process outside its domain: the
    server's namespaces are then unreadable to it, and the server would run its command
    without the confinement.  Also False where the server's pid is not known here (another
    pid namespace); True without ``SO_PEERCRED`` or ``/proc`` (nothing to ask).
    """
    if not hasattr(socket, "SO_PEERCRED"):
        return True
    pid = struct.unpack("3i", s.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12))[0]
    if pid <= 0:
        return False
    try:
        os.readlink(f"/proc/{pid}/ns/mnt")  # a ptrace read check, as Landlock's
    except OSError:
        try:  # no /proc here (a container without it): nothing known either way
            os.readlink("/proc/self/ns/mnt")
        except OSError:
            return True
        return False
    return True


# the lines of /proc/PID/status that say what a process may do
_POWERS = (
    "Uid",
    "Gid",
    "Groups",
    "CapInh",
    "CapPrm",
    "CapEff",
    "CapBnd",
    "CapAmb",
    "NoNewPrivs",
    "Seccomp",
    "Seccomp_filters",
)


def _proc(read, path: str) -> str:
    try:
        return read(path)
    except OSError as exc:  # on both sides alike, or the two differ (another's is not ours)
        return f"unreadable: {exc.strerror}"


def _text(path: str) -> str:
    with open(path) as f:
        return f.read()


def identity(pid: int | str = "self") -> dict[str, str]:
    """What the kernel lets process ``pid`` do, as ``/proc/PID`` says.

    Its user and group ids and groups, capability sets, no_new_privs and seccomp state,
    namespaces, control groups, root folder and security label: what a served command
    would have of the server's instead of its caller's.  A caller whose identity differs
    from the server's runs the command itself.
    """
    proc = f"/proc/{pid}"
    found = {}
    for line in _proc(_text, f"{proc}/status").splitlines():
        name, _, value = line.partition(":")
        if name in _POWERS:
            found[name] = " ".join(value.split())
    for name in _POWERS:
        found.setdefault(name, "")  # an unreadable status: no field matches the server's
    try:
        spaces = sorted(os.listdir(f"{proc}/ns"))
    except OSError as exc:
        spaces, found["ns"] = [], f"unreadable: {exc.strerror}"
    for ns in spaces:
        found[f"ns/{ns}"] = _proc(os.readlink, f"{proc}/ns/{ns}")
    found["cgroup"] = _proc(_text, f"{proc}/cgroup")
    found["root"] = _proc(os.readlink, f"{proc}/root")  # chroot
    found["label"] = _proc(_text, f"{proc}/attr/current")  # AppArmor, SELinux
    return found


def differs(mine: dict, theirs) -> str | None:
    """The first item of identity ``theirs`` that is not as in ``mine``, or None."""
    if not isinstance(theirs, dict):
        return "identity"
    for name in sorted(set(mine) | set(theirs)):
        if mine.get(name) != theirs.get(name):
            return name
    return None


def connect(path: Path) -> socket.socket | None:
    """A connection to the server at ``path``, or None if none of this user's answers."""
    if not (len(str(path)) < 100 and private(path.parent) and path.is_socket()):
        return None
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(path))
        if same_user(s):
            return s
    except OSError:  # left by a server that was killed: nobody answers
        pass
    s.close()
    return None


def lines(s: socket.socket):
    """The newline-ended lines that arrive on ``s``, until it closes."""
    buf = b""
    while True:
        while b"\n" not in buf:
            chunk = s.recv(4096)
            if not chunk:
                return
            buf += chunk
        line, buf = buf.split(b"\n", 1)
        yield line.decode(errors="replace")


def send(s: socket.socket, request: dict, fds=()) -> None:
    body = json.dumps(request).encode()
    socket.send_fds(s, [len(body).to_bytes(8, "big") + body], list(fds))


def receive(conn: socket.socket, timeout: float = 10.0) -> tuple[object, list[int]]:
    """A request and its descriptors; within ``timeout`` seconds in all, or ValueError."""
    deadline = time.monotonic() + timeout
    conn.settimeout(timeout)
    msg, fds, _, _ = socket.recv_fds(conn, 1 << 16, 8)
    try:
        n = int.from_bytes(msg[:8], "big")
        if n > MAX_REQUEST:
            raise ValueError(f"a request of {n} bytes")
        while len(msg) < 8 + n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ValueError("a request that takes too long")
            conn.settimeout(left)
            chunk = conn.recv(8 + n - len(msg))
            if not chunk:
                raise ValueError("a short request")
            msg += chunk
        return json.loads(msg[8:].decode()), fds
    except BaseException:
        for fd in fds:
            os.close(fd)
        raise


# --------------------------------------------------------------------------------------
# what the child must copy of the script's process


def _stream(f) -> dict:
    return {
        "encoding": getattr(f, "encoding", None) or "utf-8",
        "errors": getattr(f, "errors", None) or "strict",
        "line_buffering": bool(getattr(f, "line_buffering", False)),
        "write_through": bool(getattr(f, "write_through", False)),
    }


def _process() -> dict:
    import resource

    limits = {}
    for name in dir(resource):
        if name.startswith("RLIMIT_"):
            try:
                limits[name] = resource.getrlimit(getattr(resource, name))
            except (OSError, ValueError):
                pass
    return {
        "umask": _umask(),
        "rlimits": limits,
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "nice": os.getpriority(os.PRIO_PROCESS, 0),
        "ignored": [int(s) for s in (*RELAYED, signal.SIGTSTP) if _ignored(s)],
    }


def _ignored(sig) -> bool:
    return signal.getsignal(sig) == signal.SIG_IGN


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _any_socket() -> bool:
    """Whether any server's socket is there: without one, nothing is hashed at start-up."""
    try:
        return any(e.name.endswith(".sock") for e in os.scandir(serve_dir()))
    except OSError:
        return False


def _std_open() -> bool:
    """Whether the script started with its standard streams open (``quadwind ... >&-``).

    A closed one has no stream (Python's is None, and the command's output goes nowhere);
    its number is the next descriptor opened, the connection to the server, which the
    child would have taken for that stream: its output written into the connection, and
    its own copy of the script's end, which hid a killed script from its watch.
    """
    if None in (sys.stdin, sys.stdout, sys.stderr):
        return False
    try:
        for fd in (0, 1, 2):
            os.fstat(fd)
    except OSError:
        return False
    return True


def _stops_background_writers() -> bool:
    """Whether a terminal among stdout and stderr stops writers outside its foreground."""
    import termios

    for fd in (1, 2):
        try:
            if os.isatty(fd) and termios.tcgetattr(fd)[3] & termios.TOSTOP:
                return True
        except (OSError, termios.error):
            pass
    return False


# --------------------------------------------------------------------------------------
# the script's side


def forward(argv: list[str]) -> int | None:
    """Run ``quadwind argv`` in a running server; its exit status, or None if none took it.

    None means the command did not start: the caller runs it itself.  The server's child
    starts the command only once this side has said "go", after it is ready to pass on
    signals; a script interrupted before that leaves nothing running.
    """
    if os.environ.get("QUADWIND_SERVER") == "off" or (argv and argv[0] == "serve"):
        return None
    if not POSIX or not _any_socket() or _stops_background_writers() or not _std_open():
        return None
    try:
        s = connect(socket_path())
    except OSError:
        return None
    if s is None:
        return None
    try:
        confined = not reaches(s)
    except OSError:
        confined = True
    if confined:  # the server's child would not be
        s.close()
        return None
    try:
        cwd = os.open(".", os.O_RDONLY)  # by descriptor: a deleted or unreachable one too
    except OSError:
        s.close()
        return None
    stdin = os.open(os.devnull, os.O_RDONLY) if os.isatty(0) else 0
    request = {
        "argv": argv,
        "identity": identity(),
        "env": dict(os.environ),
        "streams": [_stream(sys.stdin), _stream(sys.stdout), _stream(sys.stderr)],
        **_process(),
    }
    try:
        with s:
            return _talk(s, request, [stdin, 1, 2, cwd])
    finally:
        os.close(cwd)
        if stdin != 0:
            os.close(stdin)


def _talk(s: socket.socket, request: dict, fds: list[int]) -> int | None:
    relayed: list[int] = []
    child = 0

    def relay(signum, frame):
        relayed.append(signum)
        try:
            os.killpg(child, signum)
        except OSError:
            pass

    def suspend(signum, frame):  # Ctrl-Z: stop the command, then this script
        try:
            os.killpg(child, signal.SIGSTOP)  # TSTP is discarded by an orphaned group
        except OSError:
            pass
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTSTP)
        # continued (fg, bg): the command too
        signal.signal(signal.SIGTSTP, suspend)
        try:
            os.killpg(child, signal.SIGCONT)
        except OSError:
            pass

    try:
        send(s, request, fds)
        reply = lines(s)
        first = next(reply, "")
        if not first.startswith("pid "):
            return None  # the server stopped, or could not start the command
        child = int(first[4:])
        for sig in RELAYED:
            if int(sig) not in request["ignored"]:
                signal.signal(sig, relay)
        if signal.SIGTSTP not in request["ignored"]:
            signal.signal(signal.SIGTSTP, suspend)
        s.sendall(b"go\n")
    except OSError:
        return None
    except KeyboardInterrupt:  # before "go": the child ends without running anything
        print("quadwind: interrupted", file=sys.stderr)
        return 130
    try:
        for line in reply:
            if line.startswith("exit "):
                return int(line[5:])
            if line.startswith("signal "):  # the command's process was killed: so is this one
                sig = int(line[7:])
                try:
                    signal.signal(sig, signal.SIG_DFL)
                except (OSError, ValueError):  # SIGKILL, SIGSTOP: no handler to reset
                    pass
                os.kill(os.getpid(), sig)
                return 128 + sig  # a signal that does not end a process (SIGCHLD...): say so
    except OSError:  # reset: the child ended with "go" unread (it waited more than 10 s)
        pass

    if relayed:  # the child died of the signal it was passed on: so does the script
        signal.signal(relayed[-1], signal.SIG_DFL)
        os.kill(os.getpid(), relayed[-1])
        return 128 + relayed[-1]
    print(
        f"quadwind: error: the server's process {child} ended without an exit status "
        "(killed?); run the command again, or with QUADWIND_SERVER=off",
        file=sys.stderr,
    )
    return 1


def stop() -> int:
    """Ask the server of this code and environment to stop; 0 if one did, 1 if none runs."""
    s = connect(socket_path())
    if s is None:
        print(printable(f"quadwind serve: no server at {socket_path()}"), file=sys.stderr)
        return 1
    with s:
        send(s, {"stop": True})
        next(lines(s), None)
    print("quadwind serve: stopped", file=sys.stderr)
    return 0
