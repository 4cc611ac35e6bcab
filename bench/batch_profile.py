"""Where a batch flight's time goes besides the flight: the Python around the kernel.

Usage::

    python bench/batch_profile.py [SCENARIO] [--set KEY=VALUE ...] [--runs N]

Runs ``quadwind.simulate_batch(SCENARIO, N, threads=1)`` once to load the kernel, then once
more under cProfile on the CPU-time clock, and prints per flight the time in the kernel, in
building and validating each run's config, in the kernel's argument bundles, in the metrics,
and the rest.  Nothing here asserts.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path

# (label, (file suffix, function name)) of the profile entries whose cumulative time is shown
_PARTS = (
    ("the flight kernel", ("quadwind/sim.py", "run_kernel")),
    ("  of which the bundles (sim.kernel_args)", ("quadwind/sim.py", "kernel_args")),
    ("the run's config (seed, dispersions, validation)", ("runs/batch.py", "run_config")),
    ("  range checks, all configs of the run", ("config/ranges.py", "check_ranges")),
    ("the metrics (metrics.of_result)", ("quadwind/metrics.py", "of_result")),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--runs", type=int, default=20, help="flights profiled")
    a = ap.parse_args(argv)
    if not _scenario.counts_ok("batch_profile", runs=a.runs):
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
