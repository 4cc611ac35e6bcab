"""The Dask cluster of a sweep: an external scheduler checked and joined, or a local one.

The local cluster's workers are processes of one thread each, preloaded with this module
(:func:`dask_setup`), which makes them leave Ctrl-C to the client.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import signal
import socket
import threading

from ...config import ConfigError

_SCHEDULER = re.compile(r"^(tcp|tls|ws|wss|ucx)://(\[[0-9a-fA-F:]+\]|[^:/\s]+):(\d{1,5})/?$")
#: Seconds a ``--scheduler`` has to answer Dask's handshake (``QUADWIND_SCHEDULER_TIMEOUT``).
TIMEOUT = 20.0
TIMEOUT_ENV = "QUADWIND_SCHEDULER_TIMEOUT"


def scheduler_timeout() -> float:
    """The seconds of :data:`TIMEOUT`, or of ``QUADWIND_SCHEDULER_TIMEOUT`` when it is set."""
    text = os.environ.get(TIMEOUT_ENV, "").strip()
    if not text:
        return TIMEOUT
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not 0 < v <= 3600:
        raise ConfigError(f"{TIMEOUT_ENV}={text}: allowed: seconds, more than 0 and at most 3600")
    return v


def check_scheduler(scheduler: str, timeout: float | None = None) -> None:
    """Refuse a ``--scheduler`` that is not ``PROTO://HOST:PORT`` or not a Dask scheduler.

    A TCP connect is tried first: a refused port fails in milliseconds, not after the Dask
    client's connect timeout.  Then Dask's handshake, within ``timeout`` seconds (default
    :func:`scheduler_timeout`): the client's own waits forever for a listener that never
    answers, and read an HTTP server's reply as a message of 3 EiB.
    """
    timeout = scheduler_timeout() if timeout is None else timeout
    m = _SCHEDULER.match(scheduler)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ConfigError(
            f"--scheduler {scheduler}: must be PROTOCOL://HOST:PORT, e.g. tcp://10.0.0.5:8786"
        )
    if m.group(1) == "ucx":
        return  # not a TCP port to probe: the Dask client's connect decides
    host = m.group(2).strip("[]")
    try:
        with socket.create_connection((host, int(m.group(3))), timeout=min(timeout, 5.0)):
            pass
    except OSError as exc:
        raise ConfigError(
            f"--scheduler {scheduler}: cannot connect ({exc.strerror or exc}); is the "
            "scheduler running?"
        ) from None
    if m.group(1) == "tcp":  # the others need their TLS or WebSocket setup first
        _handshake(scheduler, timeout)


def _handshake(scheduler: str, timeout: float) -> None:
    """Refuse a TCP listener that does not answer Dask's handshake within ``timeout`` s."""
    import asyncio

    from distributed.comm import connect as dask_connect

    async def probe():
        comm = await asyncio.wait_for(dask_connect(scheduler, timeout=timeout), timeout)
        await comm.close()

    failed: list[BaseException] = []

    def run():
        try:
            asyncio.run(probe())
        except BaseException as exc:  # noqa: BLE001 (each kind is said below)
            failed.append(exc)

    # a thread of its own: asyncio.run cannot run inside a caller's event loop (a notebook)
    worker = threading.Thread(target=run, name="quadwind-scheduler-probe", daemon=True)
    worker.start()
    worker.join(timeout + 5.0)
    if not worker.is_alive() and not failed:
        return
    why = (
        f"no answer to Dask's handshake in {timeout:g} s"
        if worker.is_alive() or isinstance(failed[0], TimeoutError)
        # an HTTP server's 'HTTP/1.1 400' read as a length is 3 EiB: a MemoryError
        else "its answer is not Dask's handshake"
    )
    raise ConfigError(
        f"--scheduler {scheduler}: not a Dask scheduler ({why}); give the address 'dask "
        f"scheduler' prints (its port, 8786 by default, not the dashboard's); {TIMEOUT_ENV} "
        "sets the wait"
    )


def connect(scheduler: str | None, workers: int, log):
    """A Dask client on ``scheduler``, or on a local cluster of ``workers`` processes.

    Returns ``(client, cluster)``; ``cluster`` is None for an external scheduler.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError(
            "quadwind sweep needs Dask distributed: pip install 'quadwind[dask]'"
        ) from None
    if scheduler:
        check_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=f"{scheduler_timeout():g}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            client.wait_for_workers(1, timeout=60)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise ConfigError(f"--scheduler {scheduler}: no worker joined in 60 s") from exc
        log(f"Dask scheduler {scheduler}: dashboard {client.dashboard_link}")
        return client, None
    n = workers or os.cpu_count() or 1
    try:
        import bokeh  # noqa: F401

        dash = True
    except ImportError:
        dash = False
    # The cluster's start (1-4 s) ignores Ctrl-C.  A terminal's Ctrl-C reaches its whole
    # process group, the worker processes too, and one that comes while they import and
    # register ends each with a traceback, and leaves a half-built cluster to Dask's exit
    # hook (another).  An ignored SIGINT is inherited through fork and exec, so the workers
    # are born ignoring it, and the preload below keeps it so (a Python handler is reset by
    # exec, and a blocked SIGINT did not reach them: /proc/PID/status showed it unblocked in
    # a worker).  The price: a Ctrl-C in those seconds is lost; the next one stops the sweep.
    with ctrl_c_ignored():
        # processes with one thread each: a crash in a flight takes down one worker, not the
        # client, and the Python metric code runs without contention for one GIL
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            # the scheduler serves HTTP even without the dashboard, by default on 8787: a
            # free port instead, so a second sweep (or a Jupyter server) earns no warning
            dashboard_address="127.0.0.1:0",
            host="127.0.0.1",
            preload=[__name__],
        )
        client = Client(cluster)
        # the local scheduler's GC diagnosis runs Python inside this process's gc callbacks:
        # a Ctrl-C landing in one was "Exception ignored in: <bound method
        # GCDiagnosis._gc_callback ...> Traceback ... KeyboardInterrupt", and was lost
        from distributed.gc import disable_gc_diagnosis

        disable_gc_diagnosis(force=True)
        # the workers register with the scheduler after their processes start: a cluster
        # closed before they have (a Ctrl-C just after) cancels that, with a traceback each
        with contextlib.suppress(TimeoutError):
            client.wait_for_workers(n, timeout=60)
    if dash:
        log(f"local Dask cluster, {n} workers: dashboard {client.dashboard_link}")
    return client, cluster


def close(client, cluster) -> None:
    """Close the client and the local ``cluster`` (None: an external one stays up).

    Ctrl-C is ignored meanwhile: a second one (a user pressing again) would leave a
    half-closed cluster to Dask's exit hook, which fails with a traceback.  A worker that
    does not stop in time is killed without the nanny's warning.
    """
    nanny = logging.getLogger("distributed.nanny")
    nanny.addFilter(_not_killed_on_close)
    try:
        with ctrl_c_ignored():
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        nanny.removeFilter(_not_killed_on_close)


def _not_killed_on_close(record: logging.LogRecord) -> bool:
    # a worker busy in compiled code (numba compiling its first flight) cannot stop within
    # the nanny's 4 s, and is killed: what the close asked for, and no news to the user
    # (the kernel's compile lock is an flock, released with the process)
    return not record.getMessage().startswith("Worker process still alive after")


@contextlib.contextmanager
def ctrl_c_ignored():
    """SIGINT ignored inside (in the main thread, the only one that may set a handler)."""
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, old)


def dask_setup(worker) -> None:
    """Prepare a worker of the local cluster (the Dask preload hook of this module).

    The workers are in the terminal's process group, so Ctrl-C reaches them as well as the
    client; they ignore it and let the client cancel the tasks and close the cluster, which
    otherwise races each worker's own KeyboardInterrupt traceback.

    Parameters
    ----------
    worker : distributed.Worker
        The worker being started (unused).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # closing a worker mid-chunk (Ctrl-C, a stopped sweep) cancels its running task, which
    # Dask reports as a warning; the client has said what happened
    logging.getLogger("distributed.worker.state_machine").addFilter(_not_cancelled)
    # the local scheduler lives in the client's process, so it goes away only when the
    # client closes the cluster or dies, and the client says which; a heartbeat that was in
    # flight as it closed logs a traceback (seen after a sweep's Ctrl-C in a fresh-clone suite)
    logging.getLogger("distributed.worker").addFilter(_not_scheduler_gone)


def _not_cancelled(record: logging.LogRecord) -> bool:
    return not record.getMessage().endswith("ended with CancelledError")


# what a worker logs when its scheduler closed under it (distributed.worker.Worker.heartbeat)
_SCHEDULER_GONE = (
    "Failed to communicate with scheduler during heartbeat.",
    "Scheduler was unaware of this worker; shutting down.",
)


def _not_scheduler_gone(record: logging.LogRecord) -> bool:
    return record.getMessage() not in _SCHEDULER_GONE
