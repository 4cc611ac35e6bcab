"""The flight loop with borrowed work arrays against the same loop with counted ones.

Usage::

    python bench/refcount_ab.py [SCENARIO] [--set KEY=VALUE ...] [--pairs N]

Builds, in one process, two versions of :func:`quadwind.kernels.loop.bind`'s loop for
``SCENARIO``'s models (paper-s1 by default): this checkout's, whose work arrays are views
without reference counts (:mod:`quadwind.kernels.borrow`), and a copy of the same source in
which ``borrow`` and ``release`` are the identity, so that numba counts references to every
array as it did before.  It checks that both write the same log, bit for bit, then times
them in ``N`` alternating pairs (thread CPU time) and prints the median ratio and its range.
One process and alternating calls: on a shared VM, whose speed drifts by tens of percent
between processes, this resolves differences that ``bench/compare.py``'s process pairs
cannot.  Both loops are compiled here (about 15-25 s each) and not cached.  Nothing here
asserts.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import types
from pathlib import Path

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

_IDENTITY = """from numba import njit as _njit


@_njit(inline="always")
def borrow(a):
    return a


@_njit(inline="always")
def release(a):
    return None
"""


def _counted_loop_module():
    from quadwind.kernels import loop

    src = Path(loop.__file__).read_text()
    line = "from .borrow import borrow, release\n"
    if line not in src:
        raise SystemExit("refcount_ab: kernels/loop.py no longer imports borrow, release")
    name = "quadwind.kernels._loop_counted"
    path = Path(tempfile.mkdtemp(prefix="quadwind-ab-")) / "_loop_counted.py"
    path.write_text(src.replace(line, _IDENTITY))
    mod = types.ModuleType(name)
    mod.__package__ = "quadwind.kernels"
    mod.__file__ = str(path)
    sys.modules[name] = mod
    exec(compile(path.read_text(), str(path), "exec"), mod.__dict__)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--pairs", type=int, default=15, help="alternating timed pairs")
    a = ap.parse_args(argv)
    if not _scenario.counts_ok("refcount_ab", pairs=a.pairs):
        return 2

    import numpy as np

    from quadwind import sim
    from quadwind.dispatch import _ROLES, FLIGHT_FAMILIES
    from quadwind.kernels import loop

    cfg = _scenario.load("refcount_ab", a.scenario, a.set)
    if cfg is None:
        return 2
    models = [
        getattr(cfg.selected(fam), role) for fam in FLIGHT_FAMILIES for role, _ in _ROLES[fam]
    ]
    loops = {"borrowed": loop.bind(*models), "counted": _counted_loop_module().bind(*models)}
    args = sim.kernel_args(cfg)
    logs = {k: np.empty((sim.n_log_rows(cfg), args.lay.ncol)) for k in loops}
    for k, fly in loops.items():  # compile, and the numbers each writes
        t0 = time.perf_counter()
        fly(*args, *sim.turbulence_rng(cfg), logs[k])
        print(f"{k}: compiled and flown in {time.perf_counter() - t0:.1f} s")
    same = np.array_equal(logs["borrowed"], logs["counted"], equal_nan=True)
    print(f"same log, bit for bit: {same}")
    times = {k: [] for k in loops}
    order = list(loops)
    for i in range(a.pairs):
        for k in order if i % 2 == 0 else order[::-1]:
            rng = sim.turbulence_rng(cfg)
            t0 = time.thread_time()
            loops[k](*args, *rng, logs[k])
            times[k].append(time.thread_time() - t0)
    ratios = [b / c for b, c in zip(times["borrowed"], times["counted"], strict=True)]
    n = args.sim.n_steps  # a diverging flight stops early: then steps/s overstates
    tb, tc = (statistics.median(times[k]) for k in order)
    where = " ".join([a.scenario, *a.set])
    print(
        f"{where}: borrowed {1e3 * tb:.1f} ms ({n / tb:.3g} steps/s), counted "
        f"{1e3 * tc:.1f} ms; ratio borrowed/counted {statistics.median(ratios):.3f} "
        f"[{min(ratios):.3f}, {max(ratios):.3f}] over {a.pairs} pairs (thread CPU time)"
    )
    # on a shared machine noise only adds time: the fastest call of each is the steadier figure
    fb, fc = (min(times[k]) for k in order)
    print(f"fastest call of each: {1e3 * fb:.1f} ms against {1e3 * fc:.1f} ms, ratio {fb / fc:.3f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
