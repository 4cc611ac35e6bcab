"""Where a new model combination's compile goes: numba's passes, and its IR inlining.

Usage::

    python bench/compile_profile.py [SCENARIO] [--set KEY=VALUE ...]

Compiles ``SCENARIO``'s flight kernel (paper-s1 by default) into an empty quadwind cache
(the package's own cached pieces stay warm) and prints the whole compile and the time numba's
untyped inliner spent per inlined callee (``InlineWorker.inline_ir`` wrapped for the run), in
thread CPU seconds, and the slowest passes of the generated kernel and of the flight loop it
calls (numba's ``pipeline_times`` metadata, numba's wall clock; the kernel's type inference
holds the loop's whole compile, which numba starts while typing the call).  Nothing here
asserts.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time

import _scenario  # bench/_scenario.py: scripts here run with bench/ on sys.path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _scenario.add_arguments(ap)
    ap.add_argument("--passes", type=int, default=8, help="passes shown per function")
    a = ap.parse_args(argv)
    os.environ["QUADWIND_CACHE_DIR"] = tempfile.mkdtemp(prefix="quadwind-compile-")

    from numba.core import inline_closurecall as ic

    spent = collections.defaultdict(lambda: [0, 0.0])
    inline_ir = ic.InlineWorker.inline_ir

    def timed_inline_ir(self, caller_ir, block, i, callee_ir, *args, **kw):
        t0 = time.thread_time()
        try:
            return inline_ir(self, caller_ir, block, i, callee_ir, *args, **kw)
        finally:
            s = spent[callee_ir.func_id.func_qualname]
            s[0] += 1
            s[1] += time.thread_time() - t0

    ic.InlineWorker.inline_ir = timed_inline_ir

    import numpy as np

    from quadwind import sim

    cfg = _scenario.load("compile_profile", a.scenario, a.set)
    if cfg is None:
        return 2
    args = sim.kernel_args(cfg)
    buf = np.empty((sim.n_log_rows(cfg), args.lay.ncol))
    t0 = time.thread_time()
    kernel, args = sim.flight(cfg, args)  # a short-form law compiles alone here
    kernel(*args, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), buf)
    print(f"compile and one flight: {time.thread_time() - t0:.1f} s (thread CPU)")
    # nested inlining counts a callee inside its caller's time too
    print("\nnumba's untyped inlining, per callee (nested calls counted in their callers):")
    for name, (n, s) in sorted(spent.items(), key=lambda kv: -kv[1][1])[:10]:
        print(f"  {s:7.2f} s  {n:3d} x  {name}")
    mod = sys.modules[kernel.py_func.__module__]
    for name, disp in (("generated kernel", kernel), ("flight loop", getattr(mod, "fly", None))):
        for sig in getattr(disp, "signatures", []):
            for pipe, passes in disp.get_metadata(sig).get("pipeline_times", {}).items():
                total = sum(v.init + v.run + v.finalize for v in passes.values())
                print(f"\n{name} ({pipe} pipeline): {total:.2f} s, slowest passes:")
                for pn, v in sorted(passes.items(), key=lambda kv: -kv[1].run)[: a.passes]:
                    print(f"  {v.run:7.2f} s  {pn}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
