"""Compile the flight kernels of many configs ahead of their flights, over several processes.

A new model combination's flight kernel compiles in 5-20 s of CPU (docs/performance.md), a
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
import sys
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
    data : dict, optional
        Instead of ``source``: a resolved config as plain data (``Config.to_dict()``);
        ``source`` then only names it.
    sources : tuple
        With ``data``: the sources of the plug-in files it needs.
    """

    source: str
    sets: tuple = ()
    plugins: tuple = ()
    allow_plugins: bool = False
    data: dict | None = None  # a resolved config as plain data (a sweep's point), not source
    sources: tuple = ()  # with data: the plug-in sources it needs (quadwind.plugins.sources)

    def config(self):
        from ..sim import load

        if self.data is not None:  # as a sweep's worker rebuilds its point
            from .. import plugins as plugin_mod
            from ..config import from_dict

            plugin_mod.install(list(self.sources))
            data = dict(self.data)
            data.pop("plugins", None)
            return from_dict(data)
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
    from ..dispatch import flight_specs

    names = [spec.name for spec in flight_specs(cfg).values()]
    extra = [f"{n_rotors} rotors"] if n_rotors != 4 else []
    extra += [f"delay {cfg.controller.delay:g} s"] if cfg.controller.delay > 0 else []
    extra += ["gusts"] if cfg.gusts else []
    extra += ["faults"] if cfg.faults else []
    return ", ".join(names + extra)


def kernels(jobs, skip_bad: bool = False) -> list[Kernel]:
    """The distinct flight kernels of ``jobs``, in their order, each with its first job.

    Every config is loaded and checked here, before anything compiles: a bad one raises
    :class:`~quadwind.config.ConfigError`, or with ``skip_bad`` is left out (its flight
    will say what is wrong, where it would have without this).
    """
    from ..dispatch import _signature, is_compiled
    from ..sim import kernel_args, kernel_call, law_of

    configs = []
    for job in jobs:  # all refusals before any kernel file
        try:
            cfg = job.config()
            configs.append((job, cfg, kernel_args(cfg)))
        except ConfigError:
            if not skip_bad:
                raise
    seen: dict = {}
    for job, cfg, args in configs:
        fn, call = kernel_call(cfg, args)
        sig = _signature(fn, call) if hasattr(fn, "overloads") else None  # JIT off: no types
        # the loop's generated module, and the law compiled alone that it calls (if any):
        # the laws of one loop compile side by side, each in its own worker
        law, law_cached = law_of(cfg, args)
        module = f"{getattr(fn, '__module__', '')} {law or ''}"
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
            cached=is_compiled(fn, call) and law_cached,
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
        one would do, or when new ones would run the main script again
        (:func:`_main_reruns`).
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
    if workers == 1 or _main_reruns():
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


def _main_reruns() -> bool:
    """Whether a worker process would run the main script's top-level code again.

    A process pool's new interpreters import the parent's ``__main__`` script (as
    ``__mp_main__``) before they take work: a user's script that calls
    ``quadwind.runs.reproduce.reproduce()`` without an ``if __name__ == "__main__":`` guard
    would run again in each of them, with whatever it writes.  The ``quadwind`` command
    (its console script or ``python -m quadwind``), ``python -c`` and a notebook are safe;
    any other script compiles in its own process, one kernel after another, as before.
    """
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__file__", None) is None:
        return False
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    if name == "__main__" or name.endswith(".__main__"):
        return False  # python -m PACKAGE: multiprocessing does not run it again
    entry = getattr(main, "entry", None)  # the console script: it only imports quadwind.cli
    return getattr(entry, "__module__", None) != "quadwind.cli"


def _done(k: Kernel, out: dict, report) -> None:
    if "error" in out:
        k.state, k.error = "error", out["error"]
    else:
        k.state = "compiled" if out["compile"] == "compiled" else "cached"
        k.seconds = out["compile_s"]
    if report is not None:
        report(k)


def ahead(jobs, workers: int = 0, log=None) -> float:
    """Compile the kernels of ``jobs`` that are not cached, side by side, before the flights.

    For a command whose flights run in threads of one process (``quadwind reproduce``) or
    whose points share few kernels (``quadwind sweep``): there the kernels compiled one after
    another, as the flights reached them.  With fewer than two processes to use or kernels to
    compile, or from a script that worker processes would run again (:func:`_main_reruns`),
    nothing is done here (the flights compile them as before); a kernel that fails to compile
    is left to its flight, which says why in context.

    Parameters
    ----------
    jobs : list of Job
        The configs the command will fly.
    workers : int
        Processes (0: one per core).
    log : callable, optional
        Gets a line before the compiles and one after them.

    Returns
    -------
    float
        The wall seconds spent compiling.
    """
    from numba.core import config as numba_config

    if numba_config.DISABLE_JIT:
        return 0.0
    todo = [k for k in kernels(jobs, skip_bad=True) if not k.cached]
    n = processes(todo, workers)
    if n < 2 or _main_reruns():
        return 0.0
    from ..dispatch import COMPILE_WAIT

    if log is not None:
        log(
            f"quadwind: compiling {len(todo)} flight kernels in {n} processes before the "
            f"flights (once for these combinations of models, {COMPILE_WAIT} each, longer on "
            "busy cores)"
        )
    try:
        wall = precompile(todo, n)
    except Exception as exc:  # noqa: BLE001 - a worker lost: the flights compile instead
        if log is not None:
            log(f"quadwind: the compiles ahead stopped ({exc}); the flights compile instead")
        return 0.0
    if log is not None:
        done = sum(k.state == "compiled" for k in todo)
        log(f"quadwind: compiled {done} flight kernels in {wall:.1f} s")
    return wall


def _shape(value):
    """``value`` with every number blanked: what decides a config's kernel, roughly.

    Numbers seldom change a kernel's argument types, strings, switches and list lengths
    do; points that differ in numbers alone are taken as one kernel.  A point that does
    differ compiles its kernel in its own flight, as without :func:`ahead`.
    """
    if isinstance(value, dict):
        return {k: _shape(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_shape(v) for v in value]
    if isinstance(value, int | float) and not isinstance(value, bool):
        return 0
    return value


def point_jobs(points, sources=()) -> list[Job]:
    """One :class:`Job` per kind of sweep point (``points``: index and ``Config`` each).

    A sweep of thousands of points would otherwise load each to find the one kernel they
    share (~10 ms a point).
    """
    import json

    out: dict = {}
    for index, cfg in points:
        data = cfg.to_dict()
        key = json.dumps(_shape(data), sort_keys=True, default=str)
        out.setdefault(key, Job(f"point {index}", data=data, sources=tuple(sources)))
    return list(out.values())


def builtin_jobs() -> list[Job]:
    """Every built-in scenario as it is, and every combination ``quadwind reproduce`` flies."""
    from ..config import builtin_names

    return [Job(name) for name in builtin_names()] + reproduce_jobs()


def reproduce_jobs(quick: bool = False, seed: int = 1) -> list[Job]:
    """The configs of ``quadwind reproduce``'s runs and league, one per distinct override set.

    A seed, a step or a duration changes no kernel: one run of each reading is enough.
    """
    from .reproduce.plan import plan

    out: dict = {}
    for spec in plan(seed, quick):
        sets = tuple(s for s in spec.sets() if not s.startswith("simulation."))
        out.setdefault((spec.scenario, sets), Job(spec.scenario, sets))
    for job in league_jobs(quick):
        out.setdefault((job.source, job.sets), job)
    return list(out.values())


def league_jobs(quick: bool = False) -> list[Job]:
    """The configs of the league's cells, exact state and under sensing (``quadwind league``)."""
    from .reproduce import sensing_league
    from .reproduce.league import plan_cells

    out: dict = {}
    for cell in (*plan_cells(quick), *sensing_league.plan_cells(quick)):
        sets = tuple(cell.sets())
        out.setdefault((cell.scenario, sets), Job(cell.scenario, sets))
    return list(out.values())
