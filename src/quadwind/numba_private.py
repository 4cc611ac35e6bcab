"""The parts of numba that are not its public API and that quadwind relies on, in one place.

:mod:`quadwind.dispatch` must know, before a flight, whether a generated kernel has machine
code for the call's argument types (in memory or in numba's on-disk cache), so that it can
say "compiling" and take the compile lock only when a compile is coming.  numba has no
public call for that.  What is used, and why:

- ``Dispatcher._cache._cache_file._index_path``: the cache index file of a function;
- ``Dispatcher._cache._index_key(sig, codegen)`` and ``_cache_file._load_index()``: numba's own
  key of a signature in that index, and the index (what a call looks up first);
- ``numba._dispatcher.compute_fingerprint``: the dispatcher's C fingerprint of an argument's
  type (~30 us for a flight's arguments, against ~2.5 ms for numba's full typing);
- ``numba.core.entrypoints.init_all()``, which a call runs before its own compile, and the
  dispatcher's ``stats.cache_misses``: to compile a kernel for a call's types ahead of the
  call (``Dispatcher.compile`` itself is public) and tell a compile from a cache load.

:data:`TESTED` names the numba versions these were checked against;
``tests/test_numba_private.py`` fails on any other, naming this module, so that an upgrade
of numba reviews this file before trusting it.
"""

from __future__ import annotations

import os

TESTED = ("0.68",)


def is_jitted(fn) -> bool:
    """Whether ``fn`` is a numba dispatcher (False under ``NUMBA_DISABLE_JIT=1``)."""
    return hasattr(fn, "overloads")


def index_path(fn) -> str | None:
    """The path of ``fn``'s on-disk cache index, or None if it has no cache."""
    cache = getattr(fn, "_cache", None)
    return getattr(getattr(cache, "_cache_file", None), "_index_path", None)


def has_any_machine_code(fn) -> bool:
    """Machine code for some signature of ``fn``: compiled in this process or in its cache."""
    index = index_path(fn)
    return bool(getattr(fn, "overloads", None)) or (bool(index) and os.path.isfile(index))


def has_machine_code(fn, sig) -> bool:
    """Machine code of ``fn`` for the argument types ``sig``, in memory or in its cache."""
    if sig in fn.overloads:
        return True
    index = index_path(fn)
    if not index or sig is None:
        return False
    cache = fn._cache
    key = cache._index_key(sig, fn.targetctx.codegen())
    return key in cache._cache_file._load_index()


def argument_types(fn, args):
    """numba's types of ``args`` (the key of ``fn``'s machine code); None if one has none."""
    try:
        return tuple(fn.typeof_pyval(a) for a in args)
    except ValueError:  # a plug-in's bundle numba cannot type: the call says so, in context
        return None


def type_fingerprints(args) -> tuple:
    """A cheap key of the argument types: each argument's class and numba's C fingerprint."""
    try:
        from numba._dispatcher import compute_fingerprint
    except ImportError:  # pragma: no cover - a numba without it: the classes are the key
        compute_fingerprint = None
    out = []
    for a in args:
        try:
            fp = compute_fingerprint(a) if compute_fingerprint else None
        except (TypeError, ValueError, NotImplementedError):  # a Generator: its class says it
            fp = None
        out.append((type(a), fp))
    return tuple(out)


def compile_types(fn, sig) -> bool:
    """Compile ``fn`` for the argument types ``sig``, or load it from its cache, as a call
    with arguments of those types would; whether it compiled (False: it loaded)."""
    from numba.core import entrypoints

    entrypoints.init_all()  # what a call runs before its own compile (extensions' types)
    misses = fn.stats.cache_misses.get(sig, 0)
    fn.compile(sig)
    return fn.stats.cache_misses.get(sig, 0) > misses
