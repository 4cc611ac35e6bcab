"""Where a flight's step goes at the machine level: libm, reference counts, the rest.

Usage::

    python bench/step_profile.py [SCENARIO] [--set KEY=VALUE ...] [--reps N]

Flies ``SCENARIO``'s kernel (paper-s1 by default; compiled or loaded from the cache first)
``N`` times under ``perf record -e cpu-clock`` (a software clock: it works in a VM without
hardware counters) and sorts the samples taken during the flights: numba's reference
counting (``NRT_incref``/``NRT_decref``, found by the addresses the child prints, since JIT
code has no symbols for perf), each libm function, the random numbers, and the rest of the
JIT code.  Shares are of those flight samples, not of the process (whose start-up is
Python's).  Needs Linux ``perf``.  Nothing here asserts.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

_LINE = re.compile(r"^\s*([\d.]+)%\s+(\S+(?: tid \d+)?)\s+\[\.\]\s+(\S+)")


def child(scenario: str, sets: list[str], reps: int) -> int:
    import numpy as np
    from numba.core.runtime import nrt

    from quadwind import sim

    cfg = _scenario.load("step_profile", scenario, sets)
    if cfg is None:
        return 2
    args = sim.kernel_args(cfg)
    log = np.empty((sim.n_log_rows(cfg), args.lay.ncol))
    kernel, args = sim.flight(cfg, args)
    kernel(
        *args, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), log
    )  # compile or load before the samples count
    lib = nrt.rtsys.library
    for name in ("NRT_incref", "NRT_decref"):
        print(f"{name} {lib.get_pointer_to_function(name):#x}", flush=True)
    for _ in range(reps):
        kernel(*args, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), log)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--reps", type=int, default=20, help="flights sampled")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child(a.scenario, a.set, a.reps)
    if not _scenario.counts_ok("step_profile", reps=a.reps):
        return 2
    perf = shutil.which("perf")
    if perf is None:
        print("step_profile: error: perf: not on PATH (Linux perf is needed)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="quadwind-perf-") as tmp:
        data = os.path.join(tmp, "perf.data")
        cmd = [perf, "record", "-q", "-e", "cpu-clock", "-F", "2000", "-o", data, "--"]
        cmd += [sys.executable, __file__, a.scenario, "--child", "--reps", str(a.reps)]
        for s in a.set:
            cmd += ["--set", s]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            sys.stderr.write(run.stderr)
            return run.returncode
        nrt = {int(v, 16): k for k, v in (ln.split() for ln in run.stdout.split("\n") if ln)}
        rep = subprocess.run(
            [perf, "report", "-i", data, "--sort", "dso,sym", "--stdio"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    shares = collections.Counter()
    for ln in rep.splitlines():
        m = _LINE.match(ln)
        if not m:
            continue
        pct, dso, sym = float(m.group(1)), m.group(2), m.group(3)
        if dso.startswith("[JIT]"):
            addr = int(sym, 16)
            hit = [name for start, name in nrt.items() if start <= addr < start + 16]
            shares[hit[0] if hit else "JIT code (the step's own arithmetic)"] += pct
        elif dso.startswith("libm"):
            shares[f"libm {sym}"] += pct
        elif "pcg64" in dso or "helperlib" in dso:
            shares["random numbers (PCG64, numba's helpers)"] += pct
    total = sum(shares.values())
    where = " ".join([a.scenario, *a.set])
    print(f"{where}: {a.reps} flights, share of the flights' samples")
    print("| where | share |\n| --- | ---: |")
    for name, pct in shares.most_common():
        print(f"| {name} | {100 * pct / total:.1f} % |")
    libm = sum(p for n, p in shares.items() if n.startswith("libm"))
    refs = shares["NRT_incref"] + shares["NRT_decref"]
    print(f"| **libm, all** | **{100 * libm / total:.1f} %** |")
    print(f"| **reference counts, all** | **{100 * refs / total:.1f} %** |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
