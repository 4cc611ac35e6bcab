"""One compiled, cached flight kernel per model combination.

The flight loop is generic over the models' jitted functions
(:func:`quadwind.kernels.loop.bind` binds them).  A jitted function passed as an argument from
Python would be recompiled in every new process, and a cached generic loop would mix plug-in
types into one shared cache index (which a process without that plug-in cannot even read).
So each combination of models gets a small generated module, written once under
:func:`quadwind.fingerprint.cache_root`, that imports the models' functions by name, binds
the loop to them and defines one ``@njit(cache=True)`` function calling it.  numba caches
that function next to the generated file, so the combination compiles once and every later
process loads it.

The generated file's name carries a hash of everything its machine code depends on: numba's
and Python's versions, the models' modules and function names, and the code
(:func:`quadwind.fingerprint.code_digest`: the syntax tree, without comments, docstrings or
layout) of the flight loop, of each model's file and of every package file they import.
Editing what a combination's code does therefore gives a new file and a fresh compile, so
nothing stale can be loaded; a comment, a docstring or a reformatting compiles nothing, and
an edit of one model recompiles only the combinations that use it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import shutil
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from . import numba_private
from .fingerprint import cache_root, dependency_digest, module_file, numba_cache_folder, write_new

FLIGHT_FAMILIES = ("controller", "trajectory", "wind", "turbulence")
SENSING_FAMILIES = ("sensors", "estimator")
_ROLES = {
    "controller": (("step", "c_step"),),
    "trajectory": (("desired", "t_desired"),),
    "wind": (("at_time", "w_time"), ("at_height", "w_height"), ("diagnostics", "w_diag")),
    "turbulence": (
        ("init", "q_init"),
        ("prepare", "q_prepare"),
        ("output", "q_output"),
        ("advance", "q_advance"),
        ("diagnostics", "q_diag"),
    ),
    "sensors": (("init", "s_init"), ("sample", "s_sample")),
    "estimator": (("init", "e_init"), ("update", "e_update"), ("diagnostics", "e_diag")),
}

_FLIGHT = """
fly = bind(
    c_step, t_desired, w_time, w_height, w_diag,
    q_init, q_prepare, q_output, q_advance, q_diag,{sensing}
)


@njit(cache=True, nogil=True)
def run_flight(veh, cveh, aero, dist, sim, lay, cp, mem0, tp, wp, qp, x0, Om0, gusts, faults,
               sense, srng, rng, nbuf, log):
    return fly(
        veh, cveh, aero, dist, sim, lay, cp, mem0, tp, wp, qp, x0, Om0, gusts, faults,
        sense, srng, rng, nbuf, log,
    )
"""


def _sensing_args(specs: dict, delayed: bool) -> str:
    """The sensing loop's arguments of ``bind`` in the generated module ("" when off)."""
    parts = []
    if "sensors" in specs:
        parts += ["sens_init=s_init", "sens_sample=s_sample"]
    if "estimator" in specs:
        parts += ["est_init=e_init", "est_update=e_update", "est_diag=e_diag"]
    if delayed:
        parts.append("delayed=True")
    return "".join(f"\n    {p}," for p in parts)


_SAMPLER = """
sample = bind(w_time, w_height, w_diag, q_init, q_prepare, q_output, q_advance, q_diag)


@njit(cache=True, nogil=True)
def sample_wind(wp, qp, gusts, z, dt, n_steps, rng, nbuf, out):
    return sample(wp, qp, gusts, z, dt, n_steps, rng, nbuf, out)
"""


def _short_form(fam: str, spec) -> bool:
    """A controller given as a law: the generated module makes its step (kernels.contract)."""
    return fam == "controller" and getattr(spec, "law", None) is not None


def by_address(spec) -> bool:
    """Whether the controller ``spec`` is compiled alone and called by address.

    A short-form law is (:mod:`quadwind.kernels.address`), unless numba's JIT is off (plain
    Python calls it directly); a full-form step is compiled into the loop.
    """
    from numba.core import config

    return _short_form("controller", spec) and not config.DISABLE_JIT


def _imports(specs: dict, address: bool = False) -> list[str]:
    lines = []
    for fam, spec in specs.items():
        if address and fam == "controller":  # the law's address is an argument of the loop
            lines.append("from quadwind.kernels.address import address_step as c_step")
            continue
        roles = (("law", "c_law"),) if _short_form(fam, spec) else _ROLES[fam]
        for role, alias in roles:
            fn = getattr(spec, role)
            py = getattr(fn, "py_func", fn)
            lines.append(f"from {py.__module__} import {py.__name__} as {alias}")
        if _short_form(fam, spec):  # made at import, like bind's loop: cached with the kernel
            lines.append("from quadwind.kernels.contract import short_form")
            lines.append("c_step = short_form(c_law)")
    return lines


def _key(kind: str, specs: dict, delayed: bool = False, address: bool = False) -> str:
    """The hash of a generated module's code; ``address``: its controller by address (the
    controller's own code is then not in it: one module for every such law)."""
    import numba

    h = hashlib.sha256()
    parts = [kind, numba.__version__, platform.python_version()]
    if delayed:  # a key of the exact-state loop as it was before the delay existed
        parts.append("delayed")
    files = ["kernels/loop.py" if kind == "flight" else "kernels/sampler.py"]
    if address:
        files.append("kernels/address.py")
    elif any(_short_form(fam, spec) for fam, spec in specs.items()):
        files.append("kernels/contract.py")
    for fam, spec in specs.items():
        if address and fam == "controller":
            parts += [fam, "by address"]
            continue
        module = spec.source.get("module", "")
        parts += [fam, spec.name, module]
        own = module_file(module)
        if own is not None:  # a built-in model: its file and what it imports
            files.append(own)
        else:  # a plug-in: its code, and the package files it imports
            parts.append(spec.source.get("code", ""))
            files.extend(spec.source.get("imports", ()))
    parts.append(dependency_digest(files))
    h.update("\0".join(parts).encode())
    h.update("\n".join(_imports(specs, address)).encode())
    return h.hexdigest()[:20]


def _write_once(path: Path, text: str) -> None:
    """Create ``path`` with ``text`` unless it exists; never replace it (its mtime keys numba's
    cache), and never let a reader see a half-written file."""
    if path.is_file():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = write_new(path, text.encode())
    try:
        os.link(tmp, path)
    except FileExistsError:
        pass  # another process wrote the same text first
    except OSError:
        os.replace(tmp, path)  # a file system without hard links: same text either way
    finally:
        tmp.unlink(missing_ok=True)


_MODULES: dict[str, object] = {}
PRUNE_AFTER_DAYS = 7


def _kernel_dir() -> Path:
    """``kernels/combinations/`` under the cache root, where the generated modules live.

    A generated module's name carries its code's hash, so one that an edit made obsolete is
    never loaded again; each import touches a ``.used`` stamp beside it, and a module not
    used for :data:`PRUNE_AFTER_DAYS` days goes with its machine code when a new one is
    written, so the cache does not grow without bound.  Folders of the earlier layout (one
    per fingerprint of all the package's code) go after the same time.
    """
    root = cache_root() / "kernels"
    d = root / "combinations"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _prune(d: Path) -> None:
    now = time.time()
    old = now - PRUNE_AFTER_DAYS * 86400
    try:
        for used in d.glob(".*.used"):
            if used.stat().st_mtime < old:
                stem = used.name[1:-5]
                (d / f"{stem}.py").unlink(missing_ok=True)
                # numba's machine code: beside the module, or in NUMBA_CACHE_DIR (which
                # a read-only install sets: fingerprint.point_numba_cache)
                for machine in {d / "__pycache__", numba_cache_folder(d)}:
                    for f in machine.glob(f"{stem}.*"):
                        f.unlink(missing_ok=True)
                used.unlink(missing_ok=True)
        for legacy in d.parent.iterdir():
            if legacy.is_dir() and legacy != d and legacy.stat().st_mtime < old:
                shutil.rmtree(legacy, ignore_errors=True)
    except OSError:  # another process pruning the same files: theirs to finish
        pass


_MODULE_LOCK = threading.RLock()


def _module(kind: str, specs: dict, delayed: bool = False, address: bool = False):
    key = _key(kind, specs, delayed, address)
    if key in _MODULES:
        return _MODULES[key]
    # batch threads ask for the same kernel at once: without the lock each imported its own
    # copy of the generated module and compiled it again (twice the first batch's wait)
    with _MODULE_LOCK:
        if key not in _MODULES:
            _MODULES[key] = _import_module(kind, key, specs, delayed, address)
    return _MODULES[key]


def _import_module(kind: str, key: str, specs: dict, delayed: bool = False, address: bool = False):
    header = [
        "# Generated by quadwind: the "
        + ("flight kernel" if kind == "flight" else "wind sampler")
        + " of one model combination. Do not edit;",
        "# it is rewritten under a new name whenever any code it depends on changes.",
        *(
            f"# {fam}: by address (kernels/address.py)"
            if address and fam == "controller"
            else f"# {fam}: {spec.name} ({spec.source.get('module')})"
            for fam, spec in specs.items()
        ),
        "from numba import njit",
        "",
        "from quadwind.kernels.loop import bind"
        if kind == "flight"
        else "from quadwind.kernels.sampler import bind",
        *_imports(specs, address),
        "",
    ]
    body = _FLIGHT.format(sensing=_sensing_args(specs, delayed)) if kind == "flight" else _SAMPLER
    return load_generated(_kernel_dir(), f"{kind}_{key}", "\n".join(header) + body)


def load_generated(d: Path, stem: str, text: str):
    """Write the generated module ``stem`` into ``d`` once, and import it.

    Its name carries the hash of its code (the caller's key), so it is never rewritten;
    importing it compiles or loads what it defines (numba caches next to the file).
    """
    path = d / f"{stem}.py"
    if not path.is_file():
        _prune(d)
        _write_once(path, text)
    used = d / f".{path.stem}.used"
    try:  # the time of last use, for _prune (the module's own mtime keys numba's cache)
        used.touch()
    except OSError:
        pass
    name = f"quadwind_kernels.{stem}"
    ispec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(ispec)
    sys.modules[name] = mod
    ispec.loader.exec_module(mod)
    return mod


def _specs(cfg, families) -> dict:
    return {fam: cfg.selected(fam) for fam in families}


def sensing_on(cfg) -> bool:
    """Whether ``cfg``'s flight has sensors in its loop: an estimator between them and the
    controller, or their readings logged (``sensors.log``).  Off, the loop is the exact-state
    loop, bit for bit."""
    return not cfg.selected("estimator").exact or bool(cfg.sensors.log)


def flight_specs(cfg) -> dict:
    """The models of ``cfg``'s flight kernel, by family (the sensing ones when on)."""
    specs = _specs(cfg, FLIGHT_FAMILIES)
    if sensing_on(cfg):
        specs["sensors"] = cfg.selected("sensors")
        est = cfg.selected("estimator")
        if not est.exact:
            specs["estimator"] = est
    return specs


def flight_kernel(cfg, inline: bool = False):
    """The compiled (or cached) ``run_flight`` of ``cfg``'s model combination.

    A short-form controller is called by address (:func:`by_address`), so the kernel is the
    same for every such law; ``inline``: compiled into the kernel all the same (a law whose
    parameters :func:`quadwind.address.flatten` cannot pass).
    """
    specs = flight_specs(cfg)
    address = not inline and by_address(specs["controller"])
    return _module("flight", specs, cfg.controller.delay > 0, address).run_flight


def wind_sampler(cfg):
    """The compiled (or cached) ``sample_wind`` of ``cfg``'s wind and turbulence models."""
    return _module("sampler", _specs(cfg, ("wind", "turbulence"))).sample_wind


def is_compiled(fn, args=None) -> bool:
    """Whether ``fn`` (a generated kernel) has machine code, in memory or in numba's cache.

    With ``args`` (the call's arguments): machine code for their types.  A kernel is
    compiled once per argument type signature (a hexarotor's 6-tuples, the ``[[gusts]]`` or
    ``[[faults]]`` of a flight, each switch that removes code when off), so a cache that
    holds one signature may still compile another for half a minute.  Without ``args``:
    machine code for any signature.
    """
    if not numba_private.is_jitted(fn):
        return True  # NUMBA_DISABLE_JIT=1: a plain Python function, nothing compiles
    if args is None:
        return numba_private.has_any_machine_code(fn)
    # numba's types of the arguments take ~2.5 ms to compute (every float of every tuple),
    # a few per cent of a batch flight: once per process and signature, found by the
    # fingerprints numba's dispatcher computes in C (~30 us)
    known = (id(fn), _fingerprints(args))
    if known in _known:
        return True
    found = numba_private.has_machine_code(fn, _signature(fn, args))
    if found:
        _known.add(known)
    return found


_known: set = set()
_fingerprints = numba_private.type_fingerprints
_signature = numba_private.argument_types


_ready: set = set()


def prepare(fn, args) -> tuple[float, str]:
    """Give ``fn`` (a generated kernel) machine code for the types of ``args``, before the call.

    A first call compiles the kernel (or loads it from numba's cache) and then flies, in one
    wall time; compiled here first, the compile is timed apart from the flight.  It is the
    compile the call would make (numba's ``compile`` of the types the call computes), so the
    machine code, and every number it gives, is the same.

    Parameters
    ----------
    fn : numba dispatcher
        A generated kernel (:func:`flight_kernel`), or a plain function under
        ``NUMBA_DISABLE_JIT=1``.
    args : tuple
        The call's arguments.

    Returns
    -------
    seconds : float
        The time spent compiling or loading; 0 if nothing had to be.
    how : str
        ``"compiled"``, ``"loaded"`` (from numba's cache) or ``""`` (in memory already, JIT
        off, or arguments numba cannot type, which the call itself reports in context).
    """
    if not numba_private.is_jitted(fn):
        return 0.0, ""
    # once per process and signature, like is_compiled: numba's types cost ~2.5 ms a call
    known = (id(fn), _fingerprints(args))
    if known in _ready:
        return 0.0, ""
    sig = _signature(fn, args)
    if sig is None:
        return 0.0, ""
    if sig in fn.overloads:
        _ready.add(known)
        return 0.0, ""
    t0 = time.perf_counter()
    compiled = numba_private.compile_types(fn, sig)
    spent = time.perf_counter() - t0
    _ready.add(known)
    return spent, "compiled" if compiled else "loaded"


@contextmanager
def compile_guard(fn, args=None):
    """Hold a lock shared between processes while ``fn`` (a generated kernel) compiles.

    Processes that start on a cache without ``fn`` (the workers of a sweep or of a test run,
    two shells) would each compile it, side by side, for half a minute.  The first to come
    takes an exclusive ``flock`` on a file beside the kernel's module and compiles; the
    others wait, then find the machine code in numba's cache and load it.  Threads of one
    process wait the same way (each opens the file).  A kernel already compiled or cached
    for the types of ``args`` (see :func:`is_compiled`) takes no lock; where ``fcntl`` is
    missing (Windows) nothing is locked.
    """
    src = getattr(getattr(fn, "py_func", None), "__code__", None)
    if src is None or is_compiled(fn, args):
        yield
        return
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        yield
        return
    path = Path(src.co_filename)
    with open(path.with_name(f".{path.stem}.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            with _cache_named(numba_cache_folder(path.parent)):
                yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@contextmanager
def _cache_named(where: Path):
    """An OS error of numba writing its cache while compiling names the cache.

    numba writes the machine code it compiled into ``where`` (``__pycache__`` beside the
    generated module, or a folder of ``NUMBA_CACHE_DIR``); a full disk or a file-size limit
    there surfaced as "File too large" or "No space left on device" with no file named.
    """
    try:
        yield
    except OSError as exc:
        if exc.filename is not None:
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), f"numba's cache {where}") from exc


#: One new flight loop's compile (path, wind, turbulence, sensing, vehicle shape, events; a
#: controller law compiles alone, :data:`quadwind.address.LAW_COMPILE_WAIT`), in thread CPU
#: time on the development VM (``python bench/compile_wait.py``, 2026-12-24): 7-8 s with the
#: package's own jitted pieces cached, 18 s for a first-ever run that compiles them too; the
#: wall time is longer while other processes share the cores.  The figure the notice,
#: README.md, docs/extending.md and docs/performance.md give.
COMPILE_WAIT = "5-20 s of CPU"
COMPILING = (
    f"compiling flight kernels (once for this combination of models, {COMPILE_WAIT}, "
    "longer on busy cores)"
)
_announced: set = set()
_announce_lock = threading.Lock()


def announce_if_compiling(fn, stream=None, args=None) -> bool:
    """Say once per kernel and signature on stderr that ``fn`` is about to compile.

    The first flight of a model combination in a fresh cache is otherwise silent for about
    half a minute, which looks like a hang (in a notebook above all).  Returns ``True`` if
    it said so.  ``args`` as for :func:`is_compiled`.
    """
    with _announce_lock:  # batch threads reach the first flight together
        if is_compiled(fn, args):
            return False
        what = (id(fn), None if args is None else _fingerprints(args))
        if what in _announced:
            return False
        _announced.add(what)
    s = stream or sys.stderr
    s.write(f"quadwind: {COMPILING}\n")
    s.flush()
    return True
