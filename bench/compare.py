"""This checkout's flight kernel against a baseline git revision, pair by pair, in one command.

Usage::

    python bench/compare.py --baseline REV [--repeat K] [--rounds R] [--case NAME ...]

``REV`` is checked out into a temporary git worktree (nothing in this checkout changes).
Each round runs one child process per side, new and baseline in alternating order, and each
child times every case ``K`` times after a warm-up call (numba caches warm); the table gives
each side's median kernel time per 100-s flight, the RK4 steps per second it implies, and
the median over rounds of the per-round ratio new / baseline, so a comparison holds when the
machine's speed drifts.  A case the baseline cannot fly (a model it does not have) shows only
the new side.  ``--compile`` also times a fresh compile of the paper-s1 model combination on
both sides, in the same alternating rounds (an empty ``QUADWIND_CACHE_DIR`` each time, the
package's own cached pieces warm).

Nothing here asserts: ratios are reported, never judged.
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

REPO = Path(__file__).resolve().parent.parent

#: name -> (scenario, overrides)
CASES = {
    "paper-s1 rsmc": ("paper-s1", ["controller.kind=rsmc"]),
    "paper-s2 rsmc": ("paper-s2", ["controller.kind=rsmc"]),
    "paper-s1 rsmc, log_every=100": ("paper-s1", ["simulation.log_every=100"]),
    "paper-s1 rsmc, turbulence off": ("paper-s1", ["turbulence.enabled=false"]),
    "calm rsmc (no wind)": ("calm", []),
    # the models of issues 11-12 (a baseline before them shows only this checkout's side)
    "paper-s1 se3": ("paper-s1", ["controller.kind=se3"]),
    "paper-s1 pd-ff": ("paper-s1", ["controller.kind=pd-ff"]),
    "paper-s1 indi": ("paper-s1", ["controller.kind=indi"]),
    "paper-s1 rsmc, von Karman": ("paper-s1", ["turbulence.model=von-karman"]),
    "paper-s1 rsmc, 2 gusts": (
        "paper-s1",
        [
            "gusts=[{start = 20.0, duration = 3.0, amplitude = 5.0, direction = [0.0, 1.0, 0.0]}, "
            '{start = 60.0, duration = 4.0, amplitude = 3.0, shape = "full"}]'
        ],
    ),
    "crazyflie-figure8 indi (rotor drag)": ("crazyflie-figure8", ["controller.kind=indi"]),
    "motor-failure rsmc (6 rotors, fault)": ("motor-failure", []),
}
#: the sensing loop (a baseline before it shows only this checkout's side): its cost by
#: estimator and by the rate it predicts at (the IMU at 1 kHz in both profiles)
SENSING_CASES = {
    "paper-s1 rsmc, sensors logged (truth)": ("paper-s1", ["sensors.log=true"]),
    "paper-s1 rsmc, gnss + ekf at 250 Hz": (
        "paper-s1",
        ["sensors.profile=gnss", "estimator.kind=ekf", "estimator.rate=250"],
    ),
    "paper-s1 rsmc, gnss + ekf at 100 Hz": (
        "paper-s1",
        ["sensors.profile=gnss", "estimator.kind=ekf", "estimator.rate=100"],
    ),
    "paper-s1 rsmc, gnss + ekf at 1 kHz": (
        "paper-s1",
        ["sensors.profile=gnss", "estimator.kind=ekf", "estimator.rate=1000"],
    ),
    "paper-s1 rsmc, mocap + ekf at 250 Hz": (
        "paper-s1",
        ["sensors.profile=mocap", "estimator.kind=ekf", "estimator.rate=250"],
    ),
    "paper-s1 rsmc, gnss + complementary": (
        "paper-s1",
        ["sensors.profile=gnss", "estimator.kind=complementary"],
    ),
    "paper-s1 rsmc, controller.delay = 5 ms": ("paper-s1", ["controller.delay=0.005"]),
}

CHILD = r"""
import json, statistics, sys, time
import numpy as np
import quadwind
from quadwind import sim
cases, reps = json.loads(sys.argv[1]), int(sys.argv[2])
clock = time.thread_time if sys.argv[3:] == ["cpu"] else time.perf_counter
try:
    from quadwind.dispatch import flight_kernel
    def prepare(cfg):
        a = sim.kernel_args(cfg)
        buf = np.empty((sim.n_log_rows(cfg), a.lay.ncol))
        k = flight_kernel(cfg)
        if hasattr(sim, "flight"):  # a short-form law called by its address
            k, a = sim.flight(cfg, a)
        if hasattr(sim, "sensor_rng"):  # the sensors' own stream (None without sensors)
            return lambda: k(*a, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), buf), len(buf)
        if hasattr(sim, "turbulence_rng"):  # the normals drawn in the kernel
            return lambda: k(*a, *sim.turbulence_rng(cfg), buf), len(buf)
        return lambda: k(*a, sim.turbulence_noise(cfg), buf), len(buf)
except ImportError:  # the single-kernel layout of quadwind 0.1
    from quadwind.kernels import loop
    def prepare(cfg):
        args = sim.kernel_args(cfg)
        buf = np.empty((sim.n_log_rows(cfg), loop.NCOL))
        return lambda: loop.run_flight(*args, sim.turbulence_noise(cfg), buf), len(buf)
out = {}
for name, (scen, sets) in cases.items():
    try:
        cfg = quadwind.load(scen, sets)
        run, _ = prepare(cfg)
    except Exception as exc:
        out[name] = {"error": f"{type(exc).__name__}: {exc}"[:200]}
        continue
    run()
    ts = []
    for _ in range(reps):
        t0 = clock()
        run()
        ts.append(clock() - t0)
    out[name] = {"median": statistics.median(ts), "steps": cfg.simulation.n_steps}
print("RESULT " + json.dumps(out))
"""

COMPILE_CHILD = r"""
import json, sys, time, numpy as np, quadwind
from quadwind import sim
from quadwind.dispatch import flight_kernel
cfg = quadwind.load(sys.argv[1], json.loads(sys.argv[2]))
clock = time.thread_time if sys.argv[3:] == ["cpu"] else time.perf_counter
a = sim.kernel_args(cfg)
buf = np.empty((sim.n_log_rows(cfg), a.lay.ncol))
k = flight_kernel(cfg)
t0 = clock()
if hasattr(sim, "flight"):  # a short-form law called by its address: compiled here
    k, a = sim.flight(cfg, a)
if hasattr(sim, "sensor_rng"):
    k(*a, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), buf)
else:
    k(*a, *sim.turbulence_rng(cfg), buf)
print("RESULT " + json.dumps({"compile_s": clock() - t0,
                              "misses": sum(k.stats.cache_misses.values())}))
"""


def _run(src: Path, code: str, *args: str, env: dict | None = None) -> dict:
    env = dict(os.environ if env is None else env, PYTHONPATH=str(src))
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env)
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"child failed ({p.returncode}): {p.stderr[-1500:]}")


def _compile(src: Path, clock: str) -> float:
    """Seconds to compile paper-s1's flight kernel into an empty quadwind cache."""
    cache = Path(tempfile.mkdtemp(prefix="quadwind-compile-"))
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(cache))
    try:
        res = _run(src, COMPILE_CHILD, "paper-s1", "[]", clock, env=env)
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    if res["misses"] != 1:
        raise RuntimeError(f"expected one cache miss compiling, got {res['misses']}")
    return res["compile_s"]


def _worktree(rev: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="quadwind-baseline-"))
    subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", str(d / "tree"), rev],
        check=True,
        capture_output=True,
    )
    return d / "tree"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per case and child")
    ap.add_argument("--rounds", type=int, default=3, help="child pairs (new, baseline)")
    ap.add_argument(
        "--case",
        action="append",
        choices=[*CASES, *SENSING_CASES],
        help="cases (default: every case of CASES; the sensing loop's only by name or --sensing)",
    )
    ap.add_argument("--sensing", action="store_true", help="add every case of SENSING_CASES")
    ap.add_argument("--compile", action="store_true", help="also time a fresh compile")
    ap.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall: perf_counter; cpu: the thread's CPU time (steadier on a shared machine, "
        "where a wall clock also counts the time other processes held the core)",
    )
    a = ap.parse_args(argv)
    known = {**CASES, **SENSING_CASES}
    cases = {n: known[n] for n in (a.case or CASES)}
    if a.sensing:
        cases.update(SENSING_CASES)
    tree = _worktree(a.baseline)
    try:
        sides = {"new": REPO / "src", "baseline": tree / "src"}
        # warm both sides' numba caches (a first compile is not what is compared)
        for src in sides.values():
            _run(src, CHILD, json.dumps(cases), "1")
        rounds = []
        for r in range(a.rounds):
            order = ("new", "baseline") if r % 2 == 0 else ("baseline", "new")
            rounds.append(
                {s: _run(sides[s], CHILD, json.dumps(cases), str(a.repeat), a.clock) for s in order}
            )
        rev = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", a.baseline],
            capture_output=True,
            text=True,
        ).stdout.strip()
        print(
            f"baseline {a.baseline} ({rev}); {a.rounds} rounds x {a.repeat} calls per case, "
            f"{a.clock} clock; load average {os.getloadavg()[0]:.2f}\n"
        )
        print("| case | new (ms) | baseline (ms) | new steps/s | ratio new/baseline |")
        print("|---|---|---|---|---|")
        for name in cases:
            new = [rd["new"][name].get("median") for rd in rounds]
            old = [rd["baseline"][name].get("median") for rd in rounds]
            steps = rounds[0]["new"][name].get("steps")
            if None in new:
                print(f"| {name} | error: {rounds[0]['new'][name].get('error')} | | | |")
                continue
            nm = statistics.median(new)
            if None in old:
                print(f"| {name} | {nm * 1e3:.1f} | n/a | {steps / nm:.3g} | n/a |")
                continue
            ratios = [n / o for n, o in zip(new, old, strict=True)]
            print(
                f"| {name} | {nm * 1e3:.1f} | {statistics.median(old) * 1e3:.1f} | "
                f"{steps / nm:.3g} | {statistics.median(ratios):.3f} "
                f"[{min(ratios):.3f}, {max(ratios):.3f}] |"
            )
        if a.compile:
            comp = []
            for r in range(a.rounds):
                order = ("new", "baseline") if r % 2 == 0 else ("baseline", "new")
                comp.append({s: _compile(sides[s], a.clock) for s in order})
            new = [c["new"] for c in comp]
            old = [c["baseline"] for c in comp]
            ratios = [n / o for n, o in zip(new, old, strict=True)]
            print(
                f"\nfresh compile of the paper-s1 combination (package pieces cached), "
                f"{a.clock} clock: new {statistics.median(new):.1f} s, baseline "
                f"{statistics.median(old):.1f} s, ratio {statistics.median(ratios):.3f} "
                f"[{min(ratios):.3f}, {max(ratios):.3f}]; new "
                + ", ".join(f"{x:.1f}" for x in new)
                + "; baseline "
                + ", ".join(f"{x:.1f}" for x in old)
            )
    finally:
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
            capture_output=True,
        )
        shutil.rmtree(tree.parent, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
