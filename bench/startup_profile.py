"""Where a warm ``quadwind run`` spends its wall time, phase by phase.

    python bench/startup_profile.py [SCENARIO] [--set KEY=VALUE] [--runs N]

Runs ``quadwind run SCENARIO --out D --quiet`` once to fill numba's cache, then N times in
fresh child processes.  Each child wraps the phases of the command in wall-clock timers
(no profiler, so the pure-Python phases are not inflated) and reports each phase's own
time: the interpreter, ``import numpy``, ``import numba``, the rest of ``import quadwind``,
numba's target set-up (its registries, and within them the ``scipy.linalg`` that numba
imports to learn whether a BLAS is there, when scipy is installed), loading the cached
kernels, loading and checking the config, the flight, and writing the outputs.  The table
gives the median and range over the runs; the end-to-end wall time is measured from
outside the child, and its median is the figure issue 15's warm-CLI target is about.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _scenario import add_arguments, counts_ok, load

# The child: timers around named functions, each phase's time exclusive of the phases
# nested in it (the registries are set up inside the config check, which builds the
# vehicle's inertia with a compiled helper).
CHILD = r"""
import json, sys, time
T0 = time.perf_counter()
own = {}
stack = []

def enter(name):
    stack.append([name, time.perf_counter(), 0.0])

def leave():
    name, t0, inner = stack.pop()
    d = time.perf_counter() - t0
    own[name] = own.get(name, 0.0) + d - inner
    if stack:
        stack[-1][2] += d

def wrap(obj, attr, name):
    f = getattr(obj, attr)
    def timed(*a, **k):
        enter(name)
        try:
            return f(*a, **k)
        finally:
            leave()
    setattr(obj, attr, timed)

enter("import numpy"); import numpy; leave()
enter("import numba"); import numba; leave()
import numba.core.base, numba.core.caching, numba.np.linalg
wrap(numba.core.base.BaseContext, "refresh", "numba target set-up (registries)")
wrap(numba.np.linalg, "ensure_blas", "numba's BLAS probe: import scipy.linalg (in the set-up)")
wrap(numba.core.caching.Cache, "load_overload", "loading cached kernels")
enter("import quadwind (the rest)"); import quadwind, quadwind.cli, quadwind.cli.commands; leave()
import quadwind.sim, quadwind.output
wrap(quadwind.cli.commands, "load_config", "config: load and check")
wrap(quadwind.sim, "run_kernel", "flight (compiled kernel)")
wrap(quadwind.output, "write_run", "writing the outputs (Parquet, JSON, TOML)")
import atexit

def report():
    own["(rest of the command)"] = time.perf_counter() - T0 - sum(own.values())
    print("STARTUP " + json.dumps(own), flush=True)

atexit.register(report)
if sys.argv[1] == "fast":
    sys.argv[1:3] = []
    quadwind.cli.entry()  # the console script's way out
sys.exit(quadwind.cli.main(sys.argv[3:]))
"""


ORDER = [
    "import numpy",
    "import numba",
    "import quadwind (the rest)",
    "config: load and check",
    "numba target set-up (registries)",
    "numba's BLAS probe: import scipy.linalg (in the set-up)",
    "loading cached kernels",
    "flight (compiled kernel)",
    "writing the outputs (Parquet, JSON, TOML)",
]


def child(argv: list[str], exit_: str = "fast") -> tuple[float, dict]:
    """One run of the child: (wall time from outside, exclusive time of each phase).

    ``exit_``: ``fast`` ends it as the ``quadwind`` console script does
    (:func:`quadwind.cli.exit.fast_exit`), ``interpreter`` with the interpreter's own exit.
    """
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", CHILD, exit_, "quadwind", *argv], capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"startup_profile.py: error: quadwind {' '.join(argv)} failed: {p.stderr}")
    line = next(x for x in p.stdout.splitlines() if x.startswith("STARTUP "))
    return wall, json.loads(line[len("STARTUP ") :])


def bare_interpreter() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


def fmt(xs: list[float]) -> str:
    return f"{statistics.median(xs):.3f} [{min(xs):.3f}, {max(xs):.3f}]"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap)
    ap.add_argument("--runs", type=int, default=7, help="warm runs measured")
    a = ap.parse_args()
    if not counts_ok("startup_profile.py", runs=a.runs):
        return 2
    if load("startup_profile.py", a.scenario, a.set) is None:
        return 2
    sets = [x for kv in a.set for x in ("--set", kv)]
    with tempfile.TemporaryDirectory(prefix="qw-startup-") as tmp:
        cmd = ["run", a.scenario, *sets, "--quiet"]
        child([*cmd, "--out", str(Path(tmp) / "warm")])  # fills the cache (maybe compiles)
        walls, slow, phases, bare = [], [], [], []
        for i in range(a.runs):  # alternating, so that a drift of the machine hits both
            bare.append(bare_interpreter())
            w, ph = child([*cmd, "--out", str(Path(tmp) / f"r{i}")])
            walls.append(w)
            phases.append(ph)
            slow.append(child([*cmd, "--out", str(Path(tmp) / f"s{i}")], "interpreter")[0])
    names = list(dict.fromkeys(n for ph in phases for n in ph))
    names.sort(key=lambda n: ORDER.index(n) if n in ORDER else len(ORDER))
    print(f"warm `quadwind run {a.scenario} --out D --quiet`, {a.runs} runs, seconds:")
    print("| phase | median [min, max] |")
    print("| --- | ---: |")
    print(f"| interpreter start and exit (`python -c pass`) | {fmt(bare)} |")
    for n in names:
        print(f"| {n} | {fmt([ph.get(n, 0.0) for ph in phases])} |")
    inside = [sum(ph.values()) for ph in phases]
    left = [w - i - b for w, i, b in zip(walls, inside, bare, strict=True)]
    print(f"| exit (end to end - the phases - a bare interpreter) | {fmt(left)} |")
    print(f"| **end to end (from outside)** | **{fmt(walls)}** |")
    print(f"| the same with the interpreter's own exit, alternating | {fmt(slow)} |")
    ratio = [w / s for w, s in zip(walls, slow, strict=True)]
    print(f"| ratio fast exit / interpreter's exit, pair by pair | {fmt(ratio)} |")
    if importlib.util.find_spec("scipy") is not None:
        print(
            "(scipy is installed here, so numba imports scipy.linalg at start-up; the "
            "README's install has no scipy: it is a test extra)"
        )
    print(f"cpu count {os.cpu_count()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
