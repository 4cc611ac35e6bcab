"""Ending the ``quadwind`` process without the interpreter's teardown.

A command that has loaded numba's compiled kernels leaves many objects (numba's type
system, llvmlite's handles on LLVM modules) that Python's finalisation frees one by one
before the process ends: about 0.35 s of a warm ``quadwind run`` on the machine of
docs/performance.md, a fifth of it (``python bench/startup_profile.py`` times both
exits).  The operating system reclaims the memory anyway.  :func:`fast_exit` does what the
interpreter's exit does that has an effect outside the process (the ``atexit`` handlers:
logging, multiprocessing, ``weakref.finalize``, then the flush of the standard streams)
and skips the rest with :func:`os._exit`.  Every file the commands write is closed before
they return; when a thread that is not a daemon is still running, the exit is the
interpreter's own, which waits for it.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading

from ..schema import printable


def _busy_threads() -> bool:
    main = threading.main_thread()
    return any(t is not main and not t.daemon and t.is_alive() for t in threading.enumerate())


def exit_status(code) -> int:
    """``code`` as the process's status: an int, None = 0, or a message (printed) = 1."""
    if code is None:
        return 0
    if not isinstance(code, int):
        print(printable(code), file=sys.stderr)
        return 1
    return code


def run_exit_handlers() -> None:
    """What the interpreter's exit does with an effect outside the process."""
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        if stream is None:  # started closed (quadwind ... >&-): Python made no stream
            continue
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (quadwind ... | head): nothing to flush to
            pass


def fast_exit(code) -> None:
    """End the process with ``code`` (an int, None = 0, or a message = 1, as SystemExit)."""
    code = exit_status(code)
    if _busy_threads():
        raise SystemExit(code)
    run_exit_handlers()
    os._exit(code)
