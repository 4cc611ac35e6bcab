"""How long a user waits for a new model combination's flight kernel: the figure the docs give.

Usage::

    python bench/compile_wait.py [SCENARIO] [--set KEY=VALUE ...] [--rounds R] [--cold]

Each round starts a fresh process that flies ``SCENARIO`` (paper-s1 by default) for one
simulated second into an empty ``QUADWIND_CACHE_DIR``, so its flight kernel compiles while
the package's own cached pieces (numba's cache of the models and the loop's helpers) stay
warm: the wait of a first run of a new combination, or of a plug-in's first run.  ``--cold``
also empties ``NUMBA_CACHE_DIR``, so every jitted piece of the package compiles too: the wait
of a first-ever run after an install.  Each round prints the first call's thread CPU seconds
(the compile, with a one-second flight) and its wall seconds; CPU time is the figure to
compare on a shared machine, where the wall clock also counts the time other processes held
the core.  Without ``--cold`` an uncounted first round fills the package's own cache (a
checkout that never ran has none).  Nothing here asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

CHILD = r"""
import json, sys, time
import numpy as np
import quadwind
from quadwind import sim
from quadwind.dispatch import flight_kernel
cfg = quadwind.load(sys.argv[1], json.loads(sys.argv[2]) + ["simulation.duration=1.0"])
a = sim.kernel_args(cfg)
buf = np.empty((sim.n_log_rows(cfg), a.lay.ncol))
c0, w0 = time.thread_time(), time.perf_counter()
k, a = sim.flight(cfg, a)  # a short-form law compiles alone here
k(*a, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), buf)
print("RESULT " + json.dumps({"cpu_s": time.thread_time() - c0,
                              "wall_s": time.perf_counter() - w0,
                              "misses": sum(k.stats.cache_misses.values())}))
"""


def _round(scenario: str, sets: list[str], cold: bool) -> dict:
    cache = tempfile.mkdtemp(prefix="quadwind-compile-wait-")
    env = dict(os.environ, QUADWIND_CACHE_DIR=os.path.join(cache, "quadwind"))
    if cold:
        env["NUMBA_CACHE_DIR"] = os.path.join(cache, "numba")
    try:
        p = subprocess.run(
            [sys.executable, "-c", CHILD, scenario, json.dumps(sets)],
            capture_output=True,
            text=True,
            env=env,
        )
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"child failed ({p.returncode}): {p.stderr[-1500:]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--rounds", type=int, default=3, help="fresh processes (default 3)")
    ap.add_argument("--cold", action="store_true", help="also an empty NUMBA_CACHE_DIR")
    a = ap.parse_args(argv)
    if not _scenario.counts_ok(ap.prog, rounds=a.rounds):
        return 2
    if _scenario.load(ap.prog, a.scenario, a.set) is None:
        return 2
    what = "everything empty" if a.cold else "empty quadwind cache, package pieces warm"
    print(f"{a.scenario} {' '.join(a.set)}: first flight's compile ({what})")
    if not a.cold:  # this checkout's package pieces may never have compiled: not counted
        _round(a.scenario, a.set, cold=False)
    cpu = []
    for i in range(a.rounds):
        r = _round(a.scenario, a.set, a.cold)
        cpu.append(r["cpu_s"])
        print(
            f"  round {i + 1}: {r['cpu_s']:.1f} s thread CPU, {r['wall_s']:.1f} s wall "
            f"({r['misses']} compile; load average {os.getloadavg()[0]:.2f})",
            flush=True,
        )
    lo, hi = min(cpu), max(cpu)
    print(f"  median {statistics.median(cpu):.1f} s thread CPU, range {lo:.1f}-{hi:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
