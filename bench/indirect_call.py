"""What a model called through a machine-code address costs the loop, against an inlined call.

    python bench/indirect_call.py [--calls N] [--rounds R]

The design question behind a compile of seconds: if the flight loop called each model
through an address (a ``cfunc`` compiled and cached per model, parameters read through a
pointer) instead of inlining every model into one kernel per combination, the loop would
compile once per shape and a new model would compile alone.  This measures the price at
run time on a law of the size of a small controller term: the same arithmetic called
directly (inlined) and through its ``cfunc``'s address, alternating, with the results
compared bit for bit, and whether both loops load from numba's cache in a new process
(run it twice: the second run's load times are the cached ones).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from llvmlite import ir
from numba import cfunc, njit, types
from numba.core.extending import intrinsic


@njit(cache=True, inline="always")
def law(kx, kv, x, out):
    out[0] = -kx * x[0] - kv * x[1] + math.sin(x[2])
    out[1] = -kx * x[1] - kv * x[2] + math.cos(x[0])


_P = types.CPointer(types.float64)


@cfunc(types.void(_P, _P, _P), cache=True)
def law_by_address(p, x, out):
    law(p[0], p[1], x, out)


@intrinsic
def _call(typingctx, addr, a, b, c):
    """Call the function at ``addr`` (an int64) as ``void f(double*, double*, double*)``."""

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [ir.PointerType(ir.DoubleType())] * 3)
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), args[1:])
        return context.get_dummy_value()

    return types.void(addr, a, b, c), codegen


@intrinsic
def _data(typingctx, arr):
    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return _P(arr), codegen


@njit(cache=True)
def loop_by_address(addr, p, x, out, n):
    s = 0.0
    pp, xp, op = _data(p), _data(x), _data(out)
    for i in range(n):
        x[2] = i * 1e-6
        _call(addr, pp, xp, op)
        s += out[0] + out[1]
    return s


@njit(cache=True)
def loop_inlined(p, x, out, n):
    s = 0.0
    for i in range(n):
        x[2] = i * 1e-6
        law(p[0], p[1], x, out)
        s += out[0] + out[1]
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2_000_000)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args()
    p, x, out = np.array([2.0, 3.0]), np.array([0.1, 0.2, 0.3]), np.zeros(2)
    t = time.perf_counter()
    loop_by_address(law_by_address.address, p, x, out, 1)
    t_addr = time.perf_counter() - t
    t = time.perf_counter()
    loop_inlined(p, x, out, 1)
    t_inl = time.perf_counter() - t
    print(f"compile or load: by address {t_addr:.3f} s, inlined {t_inl:.3f} s")
    ratios = []
    for _ in range(a.rounds):
        t = time.perf_counter()
        r_addr = loop_by_address(law_by_address.address, p, x, out, a.calls)
        d_addr = time.perf_counter() - t
        t = time.perf_counter()
        r_inl = loop_inlined(p, x, out, a.calls)
        d_inl = time.perf_counter() - t
        assert r_addr == r_inl, "the two loops differ in their bits"
        ratios.append(d_addr / d_inl)
        extra = (d_addr - d_inl) / a.calls * 1e9
        print(
            f"by address {d_addr / a.calls * 1e9:.1f} ns a call, inlined "
            f"{d_inl / a.calls * 1e9:.1f} ns ({extra:+.1f} ns)"
        )
    print(
        f"ratio by address / inlined: median {statistics.median(ratios):.3f} "
        f"[{min(ratios):.3f}, {max(ratios):.3f}] over {a.rounds} alternating pairs; "
        "results equal bit for bit"
    )


if __name__ == "__main__":
    main()
