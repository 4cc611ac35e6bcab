"""What the compile guard's signature check costs a flight, against numba's typing of it.

    python bench/signature_check.py [SCENARIO] [--repeat N]

Before each flight, ``quadwind.dispatch.compile_guard`` asks whether the kernel has machine
code for the call's argument types (``is_compiled(fn, args)``).  numba's types of a flight's
arguments, computed in Python, are the baseline; the check remembers a signature it found
under the fingerprints numba's dispatcher computes in C.  Both are timed in this process,
alternately, and the ratio printed with the flight's own time for scale.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _per_call(f, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-s1")
    ap.add_argument("--repeat", type=int, default=7, help="alternating pairs (7)")
    a = ap.parse_args()

    import quadwind
    from quadwind.dispatch import _signature, flight_kernel, is_compiled
    from quadwind.sim import kernel_args, run_kernel, turbulence_rng

    cfg = quadwind.load(a.scenario)
    run_kernel(cfg)  # compiled or loaded; the flight's time, for scale, is the next one
    t = time.perf_counter()
    run_kernel(cfg)
    flight = time.perf_counter() - t
    args = kernel_args(cfg, True)
    rng, nbuf = turbulence_rng(cfg, None)
    call = (*args, rng, nbuf, np.empty((1, args.lay.ncol)))
    fn = flight_kernel(cfg)
    assert is_compiled(fn, call)
    typing, check = [], []
    for _ in range(a.repeat):
        typing.append(_per_call(lambda: _signature(fn, call), 50))
        check.append(_per_call(lambda: is_compiled(fn, call), 500))
    ty, ch = statistics.median(typing), statistics.median(check)
    print(f"{a.scenario}: one flight {flight * 1e3:.1f} ms")
    print(f"numba's typing of the arguments: {ty * 1e6:8.1f} us  ({ty / flight:.2%} of a flight)")
    print(f"is_compiled(fn, args), known:    {ch * 1e6:8.1f} us  ({ch / flight:.3%} of a flight)")
    print(f"ratio check / typing: {ch / ty:.4f} (median of {a.repeat} alternating pairs)")


if __name__ == "__main__":
    main()
