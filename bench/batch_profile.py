"""Where a batch flight's time goes besides the flight: the Python around the kernel.

Usage::

    python bench/batch_profile.py [SCENARIO] [--set KEY=VALUE ...] [--runs N] [--angles-pairs M]

Runs ``quadwind.simulate_batch(SCENARIO, N, threads=1)`` once to load the kernel, then once
more under cProfile on the CPU-time clock, and prints per flight the time in the kernel, in
building and validating each run's config, in the kernel's argument bundles, in the metrics,
and the rest.  Then it alternates ``M`` pairs of the scenario's flight with and without the
Euler-angle columns (``sim.run_kernel(angles=...)``; a batch that keeps no series skips them)
in this process and prints the median ratio of their thread CPU times.  Nothing here asserts.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import time

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

# (label, (file suffix, function name)) of the profile entries whose cumulative time is shown
_PARTS = (
    ("the flight kernel", ("quadwind/sim.py", "run_kernel")),
    ("  of which the bundles (sim.kernel_args)", ("quadwind/bundles.py", "kernel_args")),
    ("the run's config (seed, dispersions, validation)", ("runs/batch.py", "run_config")),
    ("  range checks, all configs of the run", ("config/ranges.py", "check_ranges")),
    ("the metrics (metrics.of_result)", ("quadwind/metrics.py", "of_result")),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--runs", type=int, default=20, help="flights profiled")
    ap.add_argument("--angles-pairs", type=int, default=20, help="pairs with/without angles")
    a = ap.parse_args(argv)
    if not _scenario.counts_ok("batch_profile", runs=a.runs, angles_pairs=a.angles_pairs):
        return 2
    cfg = _scenario.load("batch_profile", a.scenario, a.set)
    if cfg is None:
        return 2
    import quadwind

    quadwind.simulate_batch(cfg, 2, threads=1)  # the kernel compiled or loaded
    prof = cProfile.Profile(time.process_time)
    prof.enable()
    quadwind.simulate_batch(cfg, a.runs, threads=1)
    prof.disable()
    stats = pstats.Stats(prof).stats
    cum = {}
    for (path, _line, name), (_cc, _nc, _tt, ct, _callers) in stats.items():
        cum[(path.replace("\\", "/"), name)] = cum.get((path, name), 0.0) + ct
    total = next(ct for (p, n), ct in cum.items() if n == "simulate_batch")
    kernel_fn = sum(ct for (p, n), ct in cum.items() if n == "run_flight")
    print(f"{' '.join([a.scenario, *a.set])}: {a.runs} flights, CPU ms per flight")
    print("| part | ms per flight |\n| --- | ---: |")
    print(f"| the whole run | {1e3 * total / a.runs:.1f} |")
    print(f"| the compiled flight alone (run_flight) | {1e3 * kernel_fn / a.runs:.1f} |")
    for label, (suffix, name) in _PARTS:
        ct = sum(c for (p, n), c in cum.items() if n == name and p.endswith(suffix))
        print(f"| {label} | {1e3 * ct / a.runs:.1f} |")
    print(f"| **all but the compiled flight** | **{1e3 * (total - kernel_fn) / a.runs:.1f}** |")

    from quadwind.sim import run_kernel

    times = {True: [], False: []}
    for i in range(a.angles_pairs):
        for angles in (True, False) if i % 2 == 0 else (False, True):
            t0 = time.thread_time()
            run_kernel(cfg, angles=angles)
            times[angles].append(time.thread_time() - t0)
    ratios = sorted(b / c for b, c in zip(times[False], times[True], strict=True))
    print(
        f"flight without / with the angle columns: median {statistics.median(ratios):.3f} "
        f"[{ratios[0]:.3f}, {ratios[-1]:.3f}] over {a.angles_pairs} pairs "
        f"({1e3 * statistics.median(times[False]):.1f} against "
        f"{1e3 * statistics.median(times[True]):.1f} ms of thread CPU time)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
