"""What a fast-math build of the flight kernel would change and buy, without building one.

Usage::

    python bench/fastmath_probe.py [SCENARIO] [--set KEY=VALUE ...] [--flags F,F,...] [--pairs N]

Runs ``SCENARIO``'s kernel (paper-s1 by default) in child processes, alternately as it is
and with every ``numba.njit`` of the package (and of the generated kernel) given
``fastmath=FLAGS``: numba's decorator is replaced before quadwind is imported, in a child
with its own numba and quadwind caches (a temporary folder), so no fast-math code reaches the
real caches.  ``--flags`` are LLVM fast-math flags (default: ``contract,afn,reassoc,nsz,arcp``,
those that keep NaN and infinity, which the divergence guards test for; ``all`` is numba's
``fastmath=True``).  Prints the flight's status, the largest difference of each log column
group against the exact flight, and the median ratio of the flight's thread CPU time over
``N`` alternating process pairs.  Nothing here asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

_CHILD = r"""
import json, os, sys, time
import numba
flags = os.environ.get("QW_FASTMATH")
if flags:
    value = True if flags == "all" else set(flags.split(","))
    plain = numba.njit

    def njit(*a, **k):
        k["fastmath"] = value
        if a and callable(a[0]):
            return plain(**k)(a[0])
        return plain(*a, **k)

    numba.njit = njit
import numpy as np
import quadwind

from quadwind import sim
from quadwind.dispatch import flight_kernel

cfg = quadwind.load(sys.argv[1], sys.argv[4:])
args = sim.kernel_args(cfg)
log = np.zeros((sim.n_log_rows(cfg), args.lay.ncol))
kernel = flight_kernel(cfg)
out = kernel(*args, *sim.turbulence_rng(cfg), log)
times = []
for _ in range(int(sys.argv[3])):
    t0 = time.thread_time()
    kernel(*args, *sim.turbulence_rng(cfg), log)
    times.append(time.thread_time() - t0)
np.save(sys.argv[2], log)
print(json.dumps({"status": int(out[0]), "rows": int(out[1]), "fail_time": float(out[2]),
                  "time": sorted(times)[len(times) // 2]}))
"""


def _child(tmp: str, scenario: str, sets: list, flags: str | None, reps: int) -> dict:
    env = dict(os.environ)
    if flags:
        env["QW_FASTMATH"] = flags
        env["NUMBA_CACHE_DIR"] = os.path.join(tmp, "numba")
        env["QUADWIND_CACHE_DIR"] = os.path.join(tmp, "quadwind")
    else:
        env.pop("QW_FASTMATH", None)
    path = os.path.join(tmp, "fast.npy" if flags else "exact.npy")
    run = subprocess.run(
        [sys.executable, "-c", _CHILD, scenario, path, str(reps), *sets],
        env=env,
        capture_output=True,
        text=True,
    )
    if run.returncode != 0:
        sys.stderr.write(run.stderr[-3000:])
        raise SystemExit(run.returncode)
    return json.loads(run.stdout.strip().splitlines()[-1]) | {"log": path}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--flags", default="contract,afn,reassoc,nsz,arcp")
    ap.add_argument("--pairs", type=int, default=8, help="alternating process pairs")
    ap.add_argument("--reps", type=int, default=5, help="timed calls per process")
    a = ap.parse_args(argv)
    known = {"contract", "afn", "reassoc", "nsz", "arcp", "nnan", "ninf", "fast"}
    bad = [f for f in a.flags.split(",") if f not in known] if a.flags != "all" else []
    if bad:
        print(
            f"fastmath_probe: error: --flags {a.flags}: {bad[0]!r} is not one of "
            f"{sorted(known)} or 'all'",
            file=sys.stderr,
        )
        return 2
    if not _scenario.counts_ok("fastmath_probe", pairs=a.pairs, reps=a.reps):
        return 2
    import numpy as np

    from quadwind import sim

    cfg = _scenario.load("fastmath_probe", a.scenario, a.set)
    if cfg is None:
        return 2
    names = [c[0] for c in sim.columns(cfg)]
    with tempfile.TemporaryDirectory(prefix="quadwind-fastmath-") as tmp:
        ratios = []
        for i in range(a.pairs):
            order = [None, a.flags] if i % 2 == 0 else [a.flags, None]
            got = {f: _child(tmp, a.scenario, a.set, f, a.reps) for f in order}
            ratios.append(got[a.flags]["time"] / got[None]["time"])
        exact, fast = np.load(got[None]["log"]), np.load(got[a.flags]["log"])
    for label, r in (("exact", got[None]), (f"fastmath={a.flags}", got[a.flags])):
        print(f"{label}: status {r['status']}, {r['rows']} rows, fail_time {r['fail_time']}")
    n = min(got[None]["rows"], got[a.flags]["rows"])
    diff = np.abs(exact[:n] - fast[:n]).max(axis=0)
    pos = diff[1:4].max()
    worst = int(diff.argmax())
    label = names[worst] if worst < len(names) else f"column {worst}"
    print(
        f"largest difference over the first {n} rows: position {pos:.3g} m, any column "
        f"{diff.max():.3g} ({label})"
    )
    print(
        f"time fastmath/exact: median {statistics.median(ratios):.3f} "
        f"[{min(ratios):.3f}, {max(ratios):.3f}] over {a.pairs} process pairs"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
