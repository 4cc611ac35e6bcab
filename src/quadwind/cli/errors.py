"""The last resort of ``quadwind``: an error no check caught still prints one line.

Every bad input is refused up front with a :class:`~quadwind.schema.ConfigError` (exit 2);
what reaches here is not the user's input: the system (disk full, permission lost during a
run: exit 1, one line naming the file) or a bug (exit 1, one line, and the traceback when
``QUADWIND_TRACEBACK=1`` is set).  One system error is not an error: the reader of
standard output going away (``quadwind scenario list | head -2``) ends the command quietly,
with the status a program killed by ``SIGPIPE`` has in a shell (141), as ``ls | head`` does.
"""

from __future__ import annotations

import os
import select
import sys

from ..schema import printable

EXIT_INPUT = 2
EXIT_DIVERGED = 3  # a flight stopped early (diverged, or a plug-in raised): data kept
EXIT_FAILED = 1
EXIT_PIPE_CLOSED = 141  # 128 + SIGPIPE: what a shell reports for `ls | head`'s ls


def say(line: str) -> None:
    """Print ``line`` on stderr as one line, its control characters escaped (``\\x1b``).

    Every line ``quadwind`` prints about its input names a key, file or value the user gave:
    raw, an ESC or BEL in it would drive the terminal (retitle it, clear it).
    """
    print(printable(line), file=sys.stderr)


def stdout_reader_gone() -> bool:
    """Whether standard output is a pipe or socket whose reading end has been closed.

    Asked of the descriptor itself, so that a broken pipe elsewhere (a Dask worker's socket)
    is still reported as the error it is.
    """
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), no descriptor
        return False


def quiet_stdout() -> None:
    """Point standard output at the null device, so that no later flush fails again."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    except (AttributeError, OSError, ValueError):
        pass


def last_resort(exc: BaseException) -> int:
    """Print ``exc`` as one line on stderr and return the exit status."""
    if isinstance(exc, BrokenPipeError) and stdout_reader_gone():
        quiet_stdout()
        return EXIT_PIPE_CLOSED
    if os.environ.get("QUADWIND_TRACEBACK"):
        raise exc
    if isinstance(exc, MemoryError):
        say(
            "quadwind: error: out of memory; make the plan smaller (fewer runs, a larger "
            "simulation.log_every, a shorter flight)"
        )
        return EXIT_INPUT
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        say(f"quadwind: error: {where}{exc.strerror or exc}")
        return EXIT_FAILED
    msg = " ".join(str(exc).split())[:300]
    say(
        f"quadwind: internal error: {type(exc).__name__}: {msg} (QUADWIND_TRACEBACK=1 shows "
        "the traceback; please report it)"
    )
    return EXIT_FAILED
