"""``quadwind serve``: a resident process that runs ``quadwind`` commands warm.

A warm ``quadwind run paper-s1`` spends about 0.7 s before and around its flight on what
every new process pays: importing NumPy, numba and pyarrow, numba's set-up of its compiler
target and the load of the cached kernel (docs/performance.md).  ``quadwind serve`` pays
that once.  While it runs, the ``quadwind`` script (:func:`forward`) hands each command to
it over a Unix socket: the server forks, the child takes over the script's standard
streams, working directory, environment and umask, runs the command with
:func:`quadwind.cli.main` and reports its exit status, which the script exits with.  The
child is a copy of a process that has done the imports and loaded the kernel, so the command
starts where a warm process would be, and computes the same bits (the same machine code on
the same inputs).

When a command is *not* handed over, the script runs it itself, as without a server:

- no server is running, or its socket does not answer;
- the server was started from other code or another environment.  The socket's name is a
  hash of the package's Python sources, the interpreter, the versions of the compiled
  libraries and the ``NUMBA_*``, ``PYTHON*``, ``QUADWIND_*`` and thread-count (``OMP_*``,
  ``OPENBLAS_*``, ``MKL_*``) variables: numba and the BLAS read theirs when they are
  imported, so a server must not run a command under another environment's settings.
  Editing a source file (a kernel, a model) therefore sends the next command past the old
  server, which notices within seconds and stops;
- ``QUADWIND_SERVER=off`` is set, or the command is ``serve`` itself.

The socket lives in ``$QUADWIND_SERVE_DIR``, else ``$XDG_RUNTIME_DIR/quadwind``, else
``/tmp/quadwind-<uid>``: a folder only its owner may enter, which the server creates (mode
0700) and refuses to use if anyone else can.  Signals the script receives (Ctrl-C, SIGTERM,
SIGHUP) are passed on to the child, so an interrupted batch ends as it would in a shell.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

from ..fingerprint import PACKAGE
from .exit import exit_status, run_exit_handlers

# settings numba and Python read once, when they start: a server started under others
# must not run the command
_ENV_PREFIXES = ("NUMBA_", "PYTHON", "QUADWIND_", "OMP_", "OPENBLAS_", "MKL_")
_ENV_IGNORED = ("QUADWIND_SERVE_DIR", "QUADWIND_SERVER", "QUADWIND_TRACEBACK")
_LIBRARIES = ("numpy", "numba", "llvmlite", "pyarrow")
_FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_MAX_REQUEST = 1 << 20
POSIX = hasattr(os, "fork") and hasattr(socket, "send_fds") and hasattr(socket, "AF_UNIX")
POLL_S = 1.0  # how often the server reaps its finished children
LOOK_S = 5.0  # how often it hashes its sources, to stop when they change


def _sources_digest() -> str:
    h = hashlib.sha256()
    for p in sorted(PACKAGE.rglob("*.py")):
        h.update(str(p.relative_to(PACKAGE)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def key(environ=None) -> str:
    """The name of the socket that serves this code in this environment (a 20-digit hash)."""
    environ = os.environ if environ is None else environ
    h = hashlib.sha256()
    h.update(_sources_digest().encode())
    # the interpreter (`python` and the script's `python3` are one) and its environment
    h.update(f"{os.path.realpath(sys.executable)}\0{sys.prefix}\0{sys.version}\0".encode())
    for lib in _LIBRARIES:
        spec = importlib.util.find_spec(lib)  # finds, does not import
        origin = getattr(spec, "origin", None)
        if origin:
            st = os.stat(origin)
            h.update(f"{lib}\0{origin}\0{st.st_mtime_ns}\0{st.st_size}\0".encode())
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


def _private(d: Path) -> bool:
    try:
        st = d.stat()
    except OSError:
        return False
    return st.st_uid == os.getuid() and not st.st_mode & 0o077


def socket_path(environ=None) -> Path:
    return serve_dir() / f"{key(environ)}.sock"


def _connect(path: Path) -> socket.socket | None:
    if not (len(str(path)) < 100 and _private(path.parent) and path.is_socket()):
        return None
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(path))
    except OSError:  # left by a server that was killed: nobody answers
        s.close()
        return None
    return s


def _lines(s: socket.socket):
    buf = b""
    while True:
        while b"\n" not in buf:
            chunk = s.recv(4096)
            if not chunk:
                return
            buf += chunk
        line, buf = buf.split(b"\n", 1)
        yield line.decode()


def _send(s: socket.socket, request: dict, fds=()) -> None:
    body = json.dumps(request).encode()
    socket.send_fds(s, [len(body).to_bytes(8, "big") + body], list(fds))


def _receive(conn: socket.socket) -> tuple[dict, list[int]]:
    msg, fds, _, _ = socket.recv_fds(conn, 1 << 16, 3)
    try:
        n = int.from_bytes(msg[:8], "big")
        if n > _MAX_REQUEST:
            raise ValueError(f"a request of {n} bytes")
        while len(msg) < 8 + n:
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
# the script's side


def forward(argv: list[str]) -> int | None:
    """Run ``quadwind argv`` in a running server; its exit status, or None if none took it.

    None means the command did not start: the caller runs it itself.  The server's child
    starts the command only once this side has said "go", after it is ready to pass on
    signals; a script interrupted before that leaves nothing running.
    """
    if os.environ.get("QUADWIND_SERVER") == "off" or (argv and argv[0] == "serve"):
        return None
    if not POSIX:
        return None
    try:
        s = _connect(socket_path())
    except OSError:
        return None
    if s is None:
        return None
    request = {"argv": argv, "cwd": os.getcwd(), "env": dict(os.environ), "umask": _umask()}
    relayed: list[int] = []
    child = 0

    def relay(signum, frame):
        relayed.append(signum)
        try:
            os.kill(child, signum)
        except OSError:
            pass

    with s:
        try:
            _send(s, request, (0, 1, 2))
            lines = _lines(s)
            first = next(lines, "")
            if not first.startswith("pid "):
                return None  # the server stopped, or could not start the command
            child = int(first[4:])
            for sig in _FORWARDED:
                signal.signal(sig, relay)
            s.sendall(b"go\n")
        except OSError:
            return None
        except KeyboardInterrupt:  # before "go": the child ends without running anything
            print("quadwind: interrupted", file=sys.stderr)
            return 130
        for line in lines:
            if line.startswith("exit "):
                return int(line[5:])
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


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# --------------------------------------------------------------------------------------
# the server's side


def _warm() -> None:
    """Do once what every command's process would: imports, numba's set-up, the kernel load."""
    import pyarrow.parquet  # noqa: F401  (the writers of every run folder)

    from .. import metrics, output, sim  # noqa: F401

    cfg = sim.load("paper-s1", ["simulation.duration=0.01"])
    sim.simulate(cfg)


def _child(conn: socket.socket, fds: list[int], request: dict) -> None:
    """In the forked child: become the script's process, run its command, never return."""
    code = 1
    try:
        os.setpgid(0, 0)  # a Ctrl-C in the server's terminal is not meant for the command
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
        for fd in fds:
            if fd > 2:
                os.close(fd)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the process's own streams
        # as Python sets them up: stdout line-buffered on a terminal, stderr always
        sys.stdout = open(1, "w", buffering=1 if os.isatty(1) else -1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, errors="backslashreplace", closefd=False)  # noqa: SIM115
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        os.umask(int(request["umask"]))
        for sig in _FORWARDED:
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.argv = ["quadwind", *request["argv"]]
        conn.sendall(f"pid {os.getpid()}\n".encode())
        if next(_lines(conn), None) != "go":
            os._exit(1)  # the script went away: run nothing
        from . import main

        try:
            code = main(request["argv"])
        except SystemExit as exc:  # argparse's --help and its usage errors
            code = exc.code
        code = exit_status(code)
        main_thread = threading.main_thread()
        for t in threading.enumerate():  # as the interpreter's exit: wait for them
            if t is not main_thread and not t.daemon:
                t.join()
        run_exit_handlers()
        conn.sendall(f"exit {code}\n".encode())
    except BaseException as exc:  # noqa: BLE001 - the child must end here, whatever happened
        try:
            print(f"quadwind: internal error in the served command: {exc!r}", file=sys.stderr)
            if request.get("env", {}).get("QUADWIND_TRACEBACK"):
                import traceback

                traceback.print_exc()
            sys.stderr.flush()
        except BaseException:  # noqa: BLE001, S110
            pass
    finally:
        os._exit(code if isinstance(code, int) else 1)


def _prepare_dir(d: Path) -> None:
    from ..schema import ConfigError

    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not _private(d):
        raise ConfigError(
            f"serve: {d}: must be a folder of yours that nobody else may open "
            "(mode 0700); set QUADWIND_SERVE_DIR to another"
        )


def serve(idle_minutes: float = 60.0, stream=None) -> int:
    """Serve commands until stopped, idle for ``idle_minutes``, or the sources change."""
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
    busy = _connect(path)
    if busy is not None:
        busy.close()
        raise ConfigError(
            f"a server already serves this code at {path} (`quadwind serve --stop` stops it)"
        )
    print("quadwind serve: loading (numba, the kernels) ...", file=out, flush=True)
    _warm()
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
    reason = "stopped"
    try:
        while True:
            _reap()
            if time.monotonic() - last > idle_minutes * 60:
                reason = f"idle for {idle_minutes:g} min"
                break
            if time.monotonic() >= next_look:
                next_look = time.monotonic() + LOOK_S
                try:
                    if key() != own_key:
                        reason = "the sources changed (new commands run without this server)"
                        break
                except OSError:
                    pass
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            last = time.monotonic()
            with conn:
                conn.settimeout(10.0)
                try:
                    request, fds = _receive(conn)
                except (OSError, ValueError):
                    continue
                if request.get("stop"):
                    conn.sendall(b"stopping\n")
                    break
                if len(fds) != 3 or not isinstance(request.get("argv"), list):
                    for fd in fds:
                        os.close(fd)
                    continue
                pid = os.fork()
                if pid == 0:
                    srv.close()
                    _child(conn, fds, request)
                for fd in fds:
                    os.close(fd)
                served += 1
                print(
                    f"quadwind serve: [{pid}] quadwind {' '.join(request['argv'])}",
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
        _reap(wait=True)
    print(f"quadwind serve: {reason}; {served} commands served", file=out, flush=True)
    return 0


def _reap(wait: bool = False) -> None:
    while True:
        try:
            pid, _ = os.waitpid(-1, 0 if wait else os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def stop() -> int:
    """Ask the server of this code and environment to stop; 0 if one did, 1 if none runs."""
    s = _connect(socket_path())
    if s is None:
        print(f"quadwind serve: no server at {socket_path()}", file=sys.stderr)
        return 1
    with s:
        _send(s, {"stop": True})
        next(_lines(s), None)
    print("quadwind serve: stopped", file=sys.stderr)
    return 0
