"""The plug-in author's edit-fly loop, timed: fly, edit, fly again, in new processes.

    python bench/edit_loop.py [--duration S] [--rounds R]

A copy of ``examples/plugins/rsmc_user.py`` flies ``paper-s1`` (``quadwind run``, a new
process each time, ``QUADWIND_SERVER=off``) into a private, empty quadwind cache (the
package's own cached pieces as they are).  Each round makes two edits and flies after each:

- ``comment``: a comment line added (the code is the same);
- ``arithmetic``: one line of the law changed (``0.5 * p.lambda_a`` -> a new factor each
  round), which must compile.

Printed per flight: the wall time of the whole command and the CPU time of its process
(what a compile costs on a busy machine is better told by the CPU).  The first flight (a
new combination for the cache) is shown apart.  Nothing is judged.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _fly(plugin: Path, out: Path, env: dict, duration: float) -> tuple[float, float]:
    argv = [sys.executable, "-m", "quadwind", "run", "paper-s1", "--plugin", str(plugin)]
    argv += ["--set", "controller.kind=rsmc-user", "--set", f"simulation.duration={duration}"]
    argv += ["--quiet", "--force", "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(argv, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"quadwind run failed ({p.returncode}): {p.stderr[-800:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="flight duration, s (5)")
    ap.add_argument("--rounds", type=int, default=3, help="edit rounds (3)")
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="quadwind-edit-loop-"))
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(work / "cache"), QUADWIND_SERVER="off")
    env["PYTHONPATH"] = str(REPO / "src")
    plugin = work / "rsmc_user.py"
    text = (REPO / "examples" / "plugins" / "rsmc_user.py").read_text()
    assert "0.5 * p.lambda_a" in text
    plugin.write_text(text)
    try:
        wall, cpu = _fly(plugin, work / "out", env, a.duration)
        print(f"first flight (new combination): {wall:6.1f} s wall, {cpu:6.1f} s CPU")
        res = {"comment": [], "arithmetic": []}
        factor = "0.5"
        for r in range(a.rounds):
            text = text + f"\n# a note of round {r}\n"  # the code flown last, and a comment
            plugin.write_text(text)
            res["comment"].append(_fly(plugin, work / "out", env, a.duration))
            new = f"{0.5 + 0.001 * (r + 1):.3f}"  # one line of arithmetic, never flown before
            text = text.replace(f"{factor} * p.lambda_a", f"{new} * p.lambda_a")
            factor = new
            plugin.write_text(text)
            res["arithmetic"].append(_fly(plugin, work / "out", env, a.duration))
        for kind, runs in res.items():
            walls = [w for w, _ in runs]
            cpus = [c for _, c in runs]
            print(
                f"after a {kind:10s} edit: median {statistics.median(walls):6.1f} s wall, "
                f"{statistics.median(cpus):6.1f} s CPU (walls "
                + ", ".join(f"{w:.1f}" for w in walls)
                + f"; load average {os.getloadavg()[0]:.1f})"
            )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
