"""Controller laws compiled alone: the generated ``cfunc`` a flight calls by its address.

A short-form controller law (``law(p, veh, t, x, rd, psi, mem)``) is not compiled into the
flight loop: :func:`law_bundle` writes a small module that rebuilds the law's arguments from
flat buffers, calls the law and writes its results back (the buffers'
layout is :mod:`quadwind.kernels.address`'s), compiles it as a ``cfunc`` and caches it next to
the file.  The loop, compiled once for every such law, gets the ``cfunc``'s address at run
time.  An edit of a law, or a law flown for the first time, then compiles that law alone;
the loop's machine code is loaded from the cache.

The module's name carries a hash of the law's code (:func:`quadwind.fingerprint.code_digest`
of its file and of the package files it imports, or a plug-in's code), numba's and Python's
versions and the module's own text, which spells out the *structure* of the parameter
bundle, of the vehicle model (its rotor count) and of the memory and diagnostics.  A
comment or docstring edit compiles nothing; any other edit, or another structure, is a new
module.

The parameter bundle may hold floats, ints, bools and ``None`` in tuples and named tuples
(top-level classes, importable by name); :func:`flatten` refuses anything else, and such a
law is compiled into the loop instead (:func:`quadwind.dispatch.flight_kernel`'s
``inline``).
"""

from __future__ import annotations

import hashlib
import platform
import sys
import threading
import time

import numpy as np

from . import plugins
from .dispatch import _kernel_dir, load_generated
from .fingerprint import dependency_digest, module_file, numba_cache_folder
from .kernels.address import (
    IB_MEM,
    IB_PSI,
    IB_RD,
    IB_T,
    NONFINITE,
    OB_MEM,
    OB_QD,
    OB_U1,
    OB_U2,
    RAISED,
    LawByAddress,
)
from .state import NX


class Unsupported(TypeError):
    """A parameter bundle :func:`flatten` cannot pass through a buffer."""


def _is_named(value) -> bool:
    return isinstance(value, tuple) and hasattr(type(value), "_fields")


def _walk(value, out: list):
    """Append the numbers of ``value`` to ``out``; return its structure, what the generated
    module's code depends on (named-tuple classes, and a kind per leaf: a float, an int, a
    bool, ``None``)."""
    if isinstance(value, tuple):
        cls = type(value)
        if _is_named(value) and "." in cls.__qualname__:
            raise Unsupported(f"{cls.__qualname__}: not a top-level class")
        name = (cls.__module__, cls.__qualname__) if _is_named(value) else None
        return name, tuple(_walk(v, out) for v in value)
    if value is None:
        return "n"
    if isinstance(value, bool | np.bool_):
        out.append(1.0 if value else 0.0)
        return "b"
    if isinstance(value, int | np.integer):
        out.append(float(value))
        return "i"
    if isinstance(value, float | np.floating):
        out.append(float(value))
        return "f"
    raise Unsupported(f"a {type(value).__name__} (floats, ints, bools in tuples only)")


def flatten(value, out: list | None = None) -> list:
    """The numbers of ``value`` (nested tuples of floats, ints, bools, ``None``) in order.

    ``None`` takes no place; a bool is 1.0 or 0.0.
    """
    out = [] if out is None else out
    _walk(value, out)
    return out


def _rebuild(value, buf: str, pos: int, imports: dict) -> tuple[str, int]:
    """Source of an expression that rebuilds ``value``'s structure from ``buf[pos:]``."""
    if isinstance(value, tuple):
        parts = []
        for v in value:
            expr, pos = _rebuild(v, buf, pos, imports)
            parts.append(expr)
        if _is_named(value):
            cls = type(value)
            alias = imports.setdefault((cls.__module__, cls.__qualname__), f"_T{len(imports)}")
            return f"{alias}({', '.join(parts)})", pos
        return "(" + "".join(f"{p}, " for p in parts) + ")", pos
    if value is None:
        return "None", pos
    if isinstance(value, bool | np.bool_):
        return f"{buf}[{pos}] != 0.0", pos + 1
    if isinstance(value, int | np.integer):
        return f"int({buf}[{pos}])", pos + 1
    return f"{buf}[{pos}]", pos + 1


def _tuple(buf: str, start: int, n: int) -> str:
    return "(" + "".join(f"{buf}[{start + i}], " for i in range(n)) + ")"


def shim_source(spec, cp, cveh, nmem: int, ndiag: int) -> str:
    """The generated module of ``spec``'s law for these argument structures."""
    law = getattr(spec.law, "py_func", spec.law)
    imports: dict = {}
    p_expr, _ = _rebuild(cp, "pb", 0, imports)
    v_expr, _ = _rebuild(cveh, "vb", 0, imports)
    rd = "(" + "".join(_tuple("ib", IB_RD + 3 * j, 3) + ", " for j in range(5)) + ")"
    writes = [f"ob[{OB_U1}] = U1"]
    writes += [f"ob[{OB_U2 + i}] = u2[{i}]" for i in range(3)]
    writes += [f"ob[{OB_QD + i}] = qd[{i}]" for i in range(4)]
    writes += [f"ob[{OB_MEM + i}] = mem[{i}]" for i in range(nmem)]
    writes += [f"ob[{OB_MEM + nmem + i}] = diag[{i}]" for i in range(ndiag)]
    if not spec.source.get("builtin", True):  # a plug-in's NaN is named as its own
        outs = ["U1", *(f"u2[{i}]" for i in range(3)), *(f"qd[{i}]" for i in range(4))]
        finite = " and ".join(f"math.isfinite({o})" for o in outs)
        writes = [f"if not ({finite}):", f"    return {NONFINITE}", *writes]
    body = "\n".join(f"    {w}" for w in writes)
    lines = [
        "# Generated by quadwind: a controller law compiled alone, called by the flight loop",
        "# through its address (quadwind.address).  Do not edit; a new name is written",
        "# whenever the law's code or the structure of its arguments changes.",
        f"# controller: {spec.name} ({spec.source.get('module')})",
        "import math",
        "",
        "from numba import carray, cfunc, njit, types",
        "",
        f"from {law.__module__} import {law.__name__} as _law",
        *(f"from {m} import {q} as {a}" for (m, q), a in imports.items()),
        "",
        "# the law's own cached function, called (inlined at numba's level, its whole code",
        "# was typed again inside the shim: twice the law's compile)",
        "c_law = _law",
        "_P = types.CPointer(types.float64)",
        "",
        "",
        "# the law's arithmetic, raising as in any numba function; a function of its own, as",
        "# numba's try in the cfunc does not catch what an inlined function raises in a branch",
        "@njit",
        "def run_law(pb, vb, xb, ib, ob):",
        f"    p = {p_expr}",
        f"    veh = {v_expr}",
        f"    x = carray(xb, ({NX},))",
        f"    rd = {rd}",
        f"    psi = {_tuple('ib', IB_PSI, 3)}",
        f"    mem = {_tuple('ib', IB_MEM, nmem)}",
        f"    U1, u2, qd, mem, diag = c_law(p, veh, ib[{IB_T}], x, rd, psi, mem)",
        body,
        "    return 0",
        "",
        "",
        "@cfunc(types.int64(_P, _P, _P, _P, _P), cache=True)",
        "def law_shim(pb, vb, xb, ib, ob):",
        "    try:",
        "        return run_law(pb, vb, xb, ib, ob)",
        "    except Exception:  # the law raised: the loop stops the flight and says so",
        f"        return {RAISED}",
        "",
    ]
    return "\n".join(lines)


def _key(spec, text: str) -> str:
    import numba

    module = spec.source.get("module", "")
    parts = ["law", numba.__version__, platform.python_version(), spec.name, module, text]
    own = module_file(module)
    if own is not None:
        files = [own]
    else:  # a plug-in: its code, and the package files it imports
        parts.append(spec.source.get("code", ""))
        files = list(spec.source.get("imports", ()))
    parts.append(dependency_digest(files))
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:20]


def _law_dir():
    d = _kernel_dir().parent / "laws"
    d.mkdir(parents=True, exist_ok=True)
    return d


_SHIMS: dict = {}
_LOCK = threading.Lock()


def _on_disk(stem: str) -> bool:
    """Whether numba's cache holds the machine code of the generated module ``stem``."""
    d = _law_dir()
    return any(
        any(m.glob(f"{stem}.law_shim-*.nbi")) for m in {d / "__pycache__", numba_cache_folder(d)}
    )


#: what a law compiled alone costs in thread CPU time (docs/performance.md "Compile time"):
#: its buffer module 0.2 s when the law itself is cached (a built-in one), a plug-in law's own
#: compile 4-5 s (``python bench/edit_loop.py``, the RSMC's law re-implemented); the figure
#: the notice, README.md, docs/extending.md and docs/performance.md give
LAW_COMPILE_WAIT = "1-6 s of CPU"


def shim(spec, cp, cveh, nmem: int, ndiag: int, timing: dict | None = None, announce: bool = True):
    """The compiled (or cached) ``cfunc`` of ``spec``'s law for these structures.

    ``timing`` gets ``law_s``, the seconds spent compiling or loading it (0 in memory), and
    ``law`` (``"compiled"``, ``"loaded"`` or ``""``).  ``announce``: say on stderr that it
    compiles.
    """
    text = shim_source(spec, cp, cveh, nmem, ndiag)
    stem = f"law_{_key(spec, text)}"
    found = _SHIMS.get(stem)
    t0 = time.perf_counter()
    how = ""
    if found is None:
        with _LOCK:  # a batch's threads reach their first flight together
            found = _SHIMS.get(stem)
            if found is None:
                cached = _on_disk(stem)
                if announce and not cached:
                    sys.stderr.write(
                        f"quadwind: compiling the controller law {spec.name!r} alone (once per "
                        f"edit of its code, {LAW_COMPILE_WAIT})\n"
                    )
                    sys.stderr.flush()
                with plugins.compiling([spec]):
                    found = load_generated(_law_dir(), stem, text).law_shim
                _SHIMS[stem] = found
                how = "loaded" if cached else "compiled"
    if timing is not None:
        timing.update(law_s=time.perf_counter() - t0 if how else 0.0, law=how)
    return found


def addressable(cp) -> bool:
    """Whether the parameter bundle ``cp`` can be passed to a law compiled alone."""
    try:
        flatten(cp)
        return True
    except Unsupported:
        return False


# the compiled law of each law and argument structure flown in this process: a flight looks
# its law up by the structure alone (writing and hashing the module's text cost 0.1 ms a
# flight, a fifth of a short one); the numbers are flattened afresh for every flight
_BY_SHAPE: dict = {}


def law_bundle(
    spec, cp, cveh, mem0, ndiag: int, compile: bool = True, timing=None, announce: bool = True
):
    """The :class:`~quadwind.kernels.address.LawByAddress` the loop calls ``spec``'s law by,
    or ``None`` when ``cp`` cannot cross a buffer (:func:`flatten`).

    ``compile=False``: the address is 0 (the types of the loop's arguments only, for a
    compile of the loop elsewhere; such a bundle must not fly).
    """
    pb, vb = [], []
    try:
        shape = (spec.law, _walk(cp, pb), _walk(cveh, vb), len(mem0), ndiag)
    except Unsupported:
        return None
    addr = 0
    if compile:
        fn = _BY_SHAPE.get(shape)
        if fn is None:
            fn = _BY_SHAPE[shape] = shim(spec, cp, cveh, len(mem0), ndiag, timing, announce)
        elif timing is not None:  # in memory, as shim() says of one it found
            timing.update(law_s=0.0, law="")
        addr = fn.address
    return LawByAddress(
        addr, np.array(pb, dtype=np.float64), np.array(vb, dtype=np.float64), len(mem0), ndiag
    )


def shim_stem(spec, cp, cveh, nmem: int, ndiag: int) -> str:
    """The name of the law's generated module (one per law and structure)."""
    return f"law_{_key(spec, shim_source(spec, cp, cveh, nmem, ndiag))}"


def shim_cached(spec, cp, cveh, nmem: int, ndiag: int) -> bool:
    """Whether the law's ``cfunc`` for these structures is in memory or in the cache."""
    stem = shim_stem(spec, cp, cveh, nmem, ndiag)
    return stem in _SHIMS or _on_disk(stem)
