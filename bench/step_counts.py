"""Instructions and libm calls per RK4 step, counted exactly (valgrind's callgrind).

    python bench/step_counts.py [SCENARIO] [--set KEY=VALUE] [--steps N] [--against DIR]

A timer on this project's VM drifts by tens of percent between processes, so a change of a
few percent in the step cannot be timed here.  Counts can: a child flies the scenario's
kernel twice, 1 s and ``1 s + N steps`` long, under callgrind with its instrumentation on
only during those two flights, and the difference of the two is ``N`` steps of the loop
without the flight's set-up.  The table gives the instructions per step of each function
(the JIT code of the flight, libm's functions, numba's wrappers around them, the random
numbers) and how many times per step each is called.  Instructions are not time (a division
or a cache miss costs more than an add), but the same instructions in the same order take
the same time, so a ratio of counts shows what a change removed.

``--against DIR`` counts a second source tree too (``DIR/src`` or ``DIR`` put first on
``PYTHONPATH``, e.g. a ``git worktree`` of another commit), each tree with its own
temporary numba and quadwind cache, and prints both and their ratio.  Each tree's kernels
are compiled (or loaded) in a plain run first; the counted run under valgrind then loads
them from the cache (about 15 s).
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
from pathlib import Path

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

_CHILD = r"""
import os, subprocess, sys
import numpy as np
import quadwind
from quadwind import sim
from quadwind.dispatch import flight_kernel

mode, scenario, steps, *sets = sys.argv[1:]
flights = []
for seconds in (1.0, None):
    cfg = quadwind.load(scenario, sets + ["simulation.duration=1"])
    if seconds is None:  # 1 s + steps
        dur = 1.0 + int(steps) * cfg.simulation.dt
        cfg = quadwind.load(scenario, sets + [f"simulation.duration={dur!r}"])
    kernel, args = sim.flight(cfg, sim.kernel_args(cfg))
    flights.append((cfg, args, np.empty((sim.n_log_rows(cfg), args.lay.ncol))))
for cfg, args, log in flights:  # first calls and first touches of the logs, not counted
    kernel(*args, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), log)
if mode == "warm":  # the run outside valgrind that fills the cache
    sys.exit(0)
pid = str(os.getpid())


def control(*a):
    subprocess.run(["callgrind_control", *a, pid], check=True, capture_output=True)


for i, (cfg, args, log) in enumerate(flights):
    rng = sim.turbulence_rng(cfg)
    control("-z")
    control("-i", "on")
    kernel(*args, *rng, log)
    control("-i", "off")
    control("-d", f"flight{i}")
"""


def parse(path: Path) -> tuple[collections.Counter, collections.Counter]:
    """Self instructions and calls received, by function name, of one callgrind dump."""
    names: dict[str, str] = {}

    def name(text: str) -> str:
        m = re.match(r"\((\d+)\)(?: (.*))?", text.strip())
        if not m:
            return text.strip()
        if m.group(2):
            names[m.group(1)] = m.group(2)
        return names.get(m.group(1), "?")

    own, calls = collections.Counter(), collections.Counter()
    fn = callee = None
    cost_of_call = False
    for line in path.read_text().splitlines():
        key, _, val = line.partition("=")
        if key == "fn":
            fn = name(val)
        elif key == "cfn":
            callee = name(val)
        elif key == "calls":
            calls[callee] += int(val.split()[0])
            cost_of_call = True
        elif key in ("fl", "fi", "fe", "cfi", "cfl", "ob", "cob"):
            pass
        elif line[:1].isdigit() or line[:1] in "+-*":
            parts = line.split()
            if len(parts) >= 2:
                if cost_of_call:  # the inclusive cost of the call just named
                    cost_of_call = False
                else:
                    own[fn] += int(parts[1])
    return own, calls


def count(src: Path | None, a, steps: int) -> tuple[dict, dict, float]:
    """Per-step instructions and calls by function, and the total, of one source tree."""
    with tempfile.TemporaryDirectory(prefix="qw-counts-") as tmp:
        env = dict(os.environ)
        if src is not None:
            tree = src / "src" if (src / "src" / "quadwind").is_dir() else src
            env["PYTHONPATH"] = str(tree) + os.pathsep + env.get("PYTHONPATH", "")
            env["QUADWIND_CACHE_DIR"] = str(Path(tmp) / "qw")
            env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba")
        out = Path(tmp) / "cg.out"
        # the kernels compiled (or loaded) outside valgrind first, which compiles slowly
        warm = [sys.executable, "-c", _CHILD, "warm", a.scenario, str(steps), *a.set]
        w = subprocess.run(warm, env=env, capture_output=True, text=True)
        if w.returncode != 0:
            tail = " ".join(w.stderr.split()[-40:])
            sys.exit(f"step_counts.py: error: the flight failed: {tail}")
        cmd = [
            "valgrind",
            "--tool=callgrind",
            "--instr-atstart=no",
            f"--callgrind-out-file={out}",
            sys.executable,
            "-c",
            _CHILD,
            "count",
            a.scenario,
            str(steps),
            *a.set,
        ]
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        dumps = sorted(Path(tmp).glob("cg.out.*"), key=lambda q: int(q.suffix[1:]))
        if p.returncode != 0 or len(dumps) < 2:
            tail = " ".join(p.stderr.split()[-40:])
            sys.exit(f"step_counts.py: error: the child under valgrind failed: {tail}")
        (o1, c1), (o2, c2) = parse(dumps[-2]), parse(dumps[-1])
    own = {f: (o2[f] - o1[f]) / steps for f in o2}
    calls = {f: (c2[f] - c1[f]) / steps for f in set(c2) | set(c1)}
    return own, calls, sum(own.values())


def label(fn: str) -> str:
    if re.fullmatch(r"0x[0-9a-f]+", fn):
        return f"JIT code at {fn}"
    return fn


def grouped(own: dict) -> dict:
    """Per-step instructions with every JIT function in one row (their addresses differ
    between processes, so they cannot be matched one by one)."""
    out: dict = collections.Counter()
    for f, v in own.items():
        out["JIT code, all functions" if label(f).startswith("JIT code") else f] += v
    return out


def table(own: dict, calls: dict, top: int) -> list[tuple[str, float, float]]:
    rows = sorted(((label(f), v, calls.get(f, 0.0)) for f, v in own.items()), key=lambda r: -r[1])
    return [r for r in rows if r[1] >= 0.5][:top]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--steps", type=int, default=2000, help="steps counted (the difference)")
    ap.add_argument("--top", type=int, default=25, help="functions listed")
    ap.add_argument("--against", type=Path, help="a second source tree to count")
    a = ap.parse_args()
    prog = "step_counts.py"
    if not _scenario.counts_ok(prog, steps=a.steps, top=a.top):
        return 2
    if a.against is not None and not (a.against / "src" / "quadwind").is_dir():
        if not (a.against / "quadwind").is_dir():
            print(
                f"{prog}: error: --against {a.against}: no quadwind package in it", file=sys.stderr
            )
            return 2
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        print(
            f"{prog}: error: valgrind is not installed (it counts the instructions)",
            file=sys.stderr,
        )
        return 2
    if _scenario.load(prog, a.scenario, a.set) is None:
        return 2
    own, calls, total = count(None, a, a.steps)
    print(f"{a.scenario}: {total:.0f} instructions per RK4 step (callgrind, {a.steps} steps)")
    print("| function | instructions per step | calls per step |")
    print("| --- | ---: | ---: |")
    for f, v, c in table(own, calls, a.top):
        print(f"| {f} | {v:.0f} | {c:.2f} |")
    if a.against is not None:
        o2, c2, t2 = count(a.against, a, a.steps)
        print(
            f"{a.against}: {t2:.0f} instructions per step; this tree / that one = {total / t2:.4f}"
        )
        print("| function | this tree | that tree |")
        print("| --- | ---: | ---: |")
        mine, theirs = grouped(own), grouped(o2)
        for f in sorted(
            set(mine) | set(theirs), key=lambda f: -max(mine.get(f, 0), theirs.get(f, 0))
        )[: a.top]:
            print(f"| {f} | {mine.get(f, 0):.0f} | {theirs.get(f, 0):.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
