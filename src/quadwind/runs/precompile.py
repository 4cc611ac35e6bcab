"""Compile the flight kernels of many configs ahead of their flights, over several processes.

A new model combination's flight kernel compiles in 10-25 s of CPU (docs/performance.md), a
process at a time: numba holds the GIL while it compiles, so a command's threads wait for
each other's compiles one after another.  :func:`precompile` sorts its configs into the
distinct kernels they fly (the generated module, :func:`quadwind.dispatch._key`, and the
argument types it compiles for: a hexarotor, ``[[gusts]]``, ``[[faults]]``...), says which
are cached already, and compiles the rest in worker processes, side by side.  Each worker
holds :func:`quadwind.dispatch.compile_guard`'s lock while it compiles, so no two processes
(nor a ``quadwind run`` started meanwhile) compile one kernel twice.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from ..config import ConfigError


@dataclass(frozen=True)
class Job:
    """A config to compile for, as a worker process rebuilds it: source, ``--set``, plug-ins.

    Parameters
    ----------
    source : str
        A built-in scenario id or a TOML file.
    sets : tuple of str
        ``SECTION.KEY=VALUE`` overrides.
    plugins : tuple of str
        Plug-in files to load first.
    allow_plugins : bool
        Load the plug-in files the config names in ``[plugins]``.
    """

    source: str
    sets: tuple = ()
    plugins: tuple = ()
    allow_plugins: bool = False

    def config(self):
        from ..sim import load

        return load(
            self.source,
            list(self.sets),
            plugins=list(self.plugins),
            allow_plugins=self.allow_plugins,
            flight_log=False,  # nothing flies: a long flight's log need not fit
        )

    def label(self) -> str:
        return " ".join([self.source, *(f"--set {s}" for s in self.sets)])


@dataclass
class Kernel:
    """One distinct flight kernel and signature, and the first job that flies it."""

    job: Job
    models: str
    cached: bool
    module: str = ""  # the generated module's key (dispatch._key)
    jobs: int = 1
    shown: str = ""  # the shortest label of the jobs that fly it
    state: str = ""  # compiled | cached | loaded | error
    seconds: float = 0.0
    error: str = ""

    def line(self) -> str:
        """What became of it, on one line."""
        what = f"{self.shown or self.job.label()} ({self.models}"
        what += f"; {self.jobs} configs fly it)" if self.jobs > 1 else ")"
        if self.state == "compiled":
            return f"compiled in {self.seconds:.1f} s: {what}"
        if self.state == "error":
            return f"not compiled: {what}: {self.error}"
        if self.state in ("cached", "loaded"):
            return f"already cached: {what}"
        return f"to compile: {what}"


def _models(cfg, n_rotors: int) -> str:
    from ..dispatch import FLIGHT_FAMILIES

    names = [cfg.selected(f).name for f in FLIGHT_FAMILIES]
    extra = [f"{n_rotors} rotors"] if n_rotors != 4 else []
    extra += ["gusts"] if cfg.gusts else []
    extra += ["faults"] if cfg.faults else []
    return ", ".join(names + extra)


def kernels(jobs) -> list[Kernel]:
    """The distinct flight kernels of ``jobs``, in their order, each with its first job.

    Every config is loaded and checked here, before anything compiles: a bad one raises
    :class:`~quadwind.config.ConfigError`.
    """
    from ..dispatch import FLIGHT_FAMILIES, _key, _signature, _specs, is_compiled
    from ..sim import kernel_args, kernel_call

    configs = []
    for job in jobs:  # all refusals before any kernel file
        cfg = job.config()
        configs.append((job, cfg, kernel_args(cfg)))
    seen: dict = {}
    for job, cfg, args in configs:
        fn, call = kernel_call(cfg, args)
        sig = _signature(fn, call) if hasattr(fn, "overloads") else None  # JIT off: no types
        module = _key("flight", _specs(cfg, FLIGHT_FAMILIES))
        what = (module, str(sig))
        if what in seen:
            k = seen[what]
            k.jobs += 1
            if len(job.label()) < len(k.shown):
                k.shown = job.label()
            continue
        seen[what] = Kernel(
            job,
            _models(cfg, len(args.Om0)),
            cached=is_compiled(fn, call),
            module=module,
            shown=job.label(),
        )
    return list(seen.values())


def _compile_one(job: Job) -> dict:
    """In a worker: compile ``job``'s flight kernel; its :func:`~quadwind.sim.compile_kernel`
    timing, or the one line of a plug-in numba refuses."""
    from ..sim import compile_kernel

    try:
        return compile_kernel(job.config(), announce=False)
    except ConfigError as exc:
        return {"error": str(exc)}


def _compile_group(jobs: list) -> list[dict]:
    """In a worker: :func:`_compile_one` of each job, one after another (one module's)."""
    return [_compile_one(job) for job in jobs]


def workers_default() -> int:
    """The number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def precompile(found: list[Kernel], workers: int = 0, report=None) -> float:
    """Compile every kernel of ``found`` that is not cached, in ``workers`` processes.

    Parameters
    ----------
    found : list of Kernel
        From :func:`kernels`; each gets its ``state`` and ``seconds``.
    workers : int
        Processes (0: one per core), at most :func:`processes`; this process alone when
        one would do.
    report : callable, optional
        Called with each :class:`Kernel` as it is done (cached ones first).

    Returns
    -------
    float
        The wall seconds of the compiles.
    """
    from numba.core import config as numba_config

    todo = [k for k in found if not k.cached]
    for k in found:
        if k.cached:
            k.state = "cached"
            if report is not None:
                report(k)
    if not todo or numba_config.DISABLE_JIT:
        for k in todo:  # NUMBA_DISABLE_JIT=1: plain Python, nothing to compile
            k.state = "cached"
        return 0.0
    # the signatures of one generated module compile one after another in one worker: numba
    # keeps one cache index per module, which compile_guard's lock guards, so two workers on
    # one module would take turns on the lock (the reproduction's 9 kernels are 5 modules)
    groups: dict = {}
    for k in todo:
        groups.setdefault(k.module, []).append(k)
    queue = sorted(groups.values(), key=len, reverse=True)  # the longest first: balanced
    workers = min(workers or workers_default(), len(queue))
    t0 = time.perf_counter()
    if workers == 1:
        for k in todo:
            _done(k, _compile_one(k.job), report)
        return time.perf_counter() - t0
    # numba and fork do not mix (its compiler's threads and locks): fresh interpreters
    ctx = multiprocessing.get_context("forkserver" if os.name == "posix" else "spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as ex:
        futures = {ex.submit(_compile_group, [k.job for k in g]): g for g in queue}
        try:
            for fut in as_completed(futures):
                for k, out in zip(futures[fut], fut.result(), strict=True):
                    _done(k, out, report)
        except BaseException:
            # a Ctrl-C (or a SIGINT to this process alone): the pool's exit waited for each
            # worker's compile to end, 10 s and more after the command said 'interrupted
            running = getattr(ex, "_processes", None) or {}
            for proc in list(running.values()):
                proc.terminate()
            ex.shutdown(wait=False, cancel_futures=True)
            raise
    return time.perf_counter() - t0


def processes(found: list[Kernel], workers: int = 0) -> int:
    """How many processes :func:`precompile` takes for ``found``: one per module to compile,
    at most ``workers`` (0: one per core)."""
    modules = {k.module for k in found if not k.cached}
    return min(workers or workers_default(), len(modules))


def _done(k: Kernel, out: dict, report) -> None:
    if "error" in out:
        k.state, k.error = "error", out["error"]
    else:
        k.state = "compiled" if out["compile"] == "compiled" else "cached"
        k.seconds = out["compile_s"]
    if report is not None:
        report(k)


def builtin_jobs() -> list[Job]:
    """Every built-in scenario as it is, and every combination ``quadwind reproduce`` flies."""
    from ..config import builtin_names

    return [Job(name) for name in builtin_names()] + reproduce_jobs()


def reproduce_jobs(quick: bool = False, seed: int = 1) -> list[Job]:
    """The configs of ``quadwind reproduce``'s runs and league, one per distinct override set.

    A seed, a step or a duration changes no kernel: one run of each reading is enough.
    """
    from .reproduce.league import plan_cells
    from .reproduce.plan import plan

    out: dict = {}
    for spec in plan(seed, quick):
        sets = tuple(s for s in spec.sets() if not s.startswith("simulation."))
        out.setdefault((spec.scenario, sets), Job(spec.scenario, sets))
    for cell in plan_cells(quick):
        sets = tuple(cell.sets())
        out.setdefault((cell.scenario, sets), Job(cell.scenario, sets))
    return list(out.values())
