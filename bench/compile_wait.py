"""How long a user waits for a new model combination's flight kernel: the figure the docs give.

Usage::

    python bench/compile_wait.py [SCENARIO] [--set KEY=VALUE ...] [--rounds R] [--cold]
                                 [--first KEY=VALUE ...] [--baseline REV]

Each round starts a fresh process that flies ``SCENARIO`` (paper-s1 by default) for one
simulated second into an empty ``QUADWIND_CACHE_DIR``, so its flight kernel compiles while
the package's own cached pieces (numba's cache of the models and the loop's helpers) stay
warm: the wait of a first run of a new combination, or of a plug-in's first run.  ``--cold``
also empties ``NUMBA_CACHE_DIR``, so every jitted piece of the package compiles too: the wait
of a first-ever run after an install.  ``--first KEY=VALUE`` (repeatable) flies that config
first, untimed, into the same empty cache: the wait of a new combination next to a cached
one (``--first controller.kind=rsmc --set controller.kind=se3``: a new controller law on a
path, wind and turbulence flown before).  ``--baseline REV`` runs every round on this
checkout and on ``REV`` (a temporary git worktree), alternating, and prints the ratios.
Each round prints the first flight's thread CPU seconds (its compile, with a one-second
flight) and its wall seconds; CPU time is the figure to compare on a shared machine, where
the wall clock also counts the time other processes held the core.  Without ``--cold`` an
uncounted first round fills the package's own cache (a checkout that never ran has none).
Nothing here asserts.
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
from pathlib import Path

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

CHILD = r"""
import json, sys, time
import quadwind
first = json.loads(sys.argv[3])
if first is not None:  # a flight before, untimed: its combination is then cached
    quadwind.simulate(quadwind.load(sys.argv[1], first + ["simulation.duration=0.1"]))
cfg = quadwind.load(sys.argv[1], json.loads(sys.argv[2]) + ["simulation.duration=1.0"])
c0, w0 = time.thread_time(), time.perf_counter()
quadwind.simulate(cfg)
print("RESULT " + json.dumps({"cpu_s": time.thread_time() - c0,
                              "wall_s": time.perf_counter() - w0}))
"""
REPO = Path(__file__).resolve().parent.parent


def _round(scenario: str, sets: list[str], cold: bool, first=None, src: Path | None = None):
    cache = tempfile.mkdtemp(prefix="quadwind-compile-wait-")
    env = dict(os.environ, QUADWIND_CACHE_DIR=os.path.join(cache, "quadwind"))
    env["PYTHONPATH"] = str(src or REPO / "src")
    env["QUADWIND_SERVER"] = "off"
    if cold:
        env["NUMBA_CACHE_DIR"] = os.path.join(cache, "numba")
    try:
        p = subprocess.run(
            [sys.executable, "-c", CHILD, scenario, json.dumps(sets), json.dumps(first)],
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
    ap.add_argument(
        "--first",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="fly this override of SCENARIO first, untimed, into the same cache",
    )
    ap.add_argument("--baseline", help="git revision to compare with, round by round")
    a = ap.parse_args(argv)
    if not _scenario.counts_ok(ap.prog, rounds=a.rounds):
        return 2
    if _scenario.load(ap.prog, a.scenario, a.set) is None:
        return 2
    what = "everything empty" if a.cold else "empty quadwind cache, package pieces warm"
    if a.first is not None:
        what += f", after an untimed flight of {' '.join(a.first)}"
    print(f"{a.scenario} {' '.join(a.set)}: first flight's compile ({what})")
    sides = {"new": REPO / "src"}
    tree = None
    if a.baseline:
        from compare import _worktree

        tree = _worktree(a.baseline)
        sides["baseline"] = tree / "src"
    try:
        if not a.cold:  # a checkout's package pieces may never have compiled: not counted
            for src in sides.values():
                _round(a.scenario, a.set, False, a.first, src)
        cpu = {s: [] for s in sides}
        for i in range(a.rounds):
            order = list(sides) if i % 2 == 0 else list(reversed(sides))
            for side in order:
                r = _round(a.scenario, a.set, a.cold, a.first, sides[side])
                cpu[side].append(r["cpu_s"])
                print(
                    f"  round {i + 1} {side}: {r['cpu_s']:.1f} s thread CPU, {r['wall_s']:.1f} s "
                    f"wall (load average {os.getloadavg()[0]:.2f})",
                    flush=True,
                )
        for side, xs in cpu.items():
            print(
                f"  {side}: median {statistics.median(xs):.1f} s thread CPU, range "
                f"{min(xs):.1f}-{max(xs):.1f}"
            )
        if tree is not None:
            ratios = [n / b for n, b in zip(cpu["new"], cpu["baseline"], strict=True)]
            print(
                f"  ratio new / baseline: median {statistics.median(ratios):.3f} "
                f"[{min(ratios):.3f}, {max(ratios):.3f}]"
            )
    finally:
        if tree is not None:
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                capture_output=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
