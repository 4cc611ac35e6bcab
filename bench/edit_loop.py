"""The plug-in author's edit-fly loop, timed: fly, edit, fly again, in new processes.

    python bench/edit_loop.py [--duration S] [--rounds R] [--baseline REV]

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


class _Side:
    """One checkout's edit loop: its own cache, its own copy of the plug-in."""

    def __init__(self, name: str, src: Path, work: Path, duration: float):
        self.name, self.duration = name, duration
        self.dir = work / name
        self.env = dict(os.environ, QUADWIND_CACHE_DIR=str(self.dir / "cache"))
        self.env.update(QUADWIND_SERVER="off", PYTHONPATH=str(src))
        self.plugin = self.dir / "rsmc_user.py"
        self.text = (REPO / "examples" / "plugins" / "rsmc_user.py").read_text()
        assert "0.5 * p.lambda_a" in self.text
        self.factor = "0.5"
        self.dir.mkdir(parents=True)
        self.plugin.write_text(self.text)

    def fly(self) -> tuple[float, float]:
        return _fly(self.plugin, self.dir / "out", self.env, self.duration)

    def comment(self, r: int) -> tuple[float, float]:
        self.text += f"\n# a note of round {r}\n"  # the code flown last, and a comment
        self.plugin.write_text(self.text)
        return self.fly()

    def arithmetic(self, r: int) -> tuple[float, float]:
        new = f"{0.5 + 0.001 * (r + 1):.3f}"  # one line of arithmetic, never flown before
        self.text = self.text.replace(f"{self.factor} * p.lambda_a", f"{new} * p.lambda_a")
        self.factor = new
        self.plugin.write_text(self.text)
        return self.fly()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="flight duration, s (5)")
    ap.add_argument("--rounds", type=int, default=3, help="edit rounds (3)")
    ap.add_argument("--baseline", help="git revision whose edit loop runs alongside, in turns")
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="quadwind-edit-loop-"))
    tree = None
    sides = [_Side("new", REPO / "src", work, a.duration)]
    if a.baseline:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from compare import _worktree

        tree = _worktree(a.baseline)
        sides.append(_Side("baseline", tree / "src", work, a.duration))
    try:
        res = {(s.name, k): [] for s in sides for k in ("first", "comment", "arithmetic")}
        for s in sides:
            res[s.name, "first"].append(s.fly())
        for r in range(a.rounds):
            for kind in ("comment", "arithmetic"):
                order = sides if r % 2 == 0 else sides[::-1]
                for s in order:
                    res[s.name, kind].append(getattr(s, kind)(r))
        for (name, kind), runs in res.items():
            walls = [w for w, _ in runs]
            cpus = [c for _, c in runs]
            what = "first flight (a new combination)" if kind == "first" else f"{kind} edit"
            print(
                f"{name:8s} after a {what:34s}: median {statistics.median(walls):6.1f} s wall, "
                f"{statistics.median(cpus):6.1f} s CPU (walls "
                + ", ".join(f"{w:.1f}" for w in walls)
                + f"; load average {os.getloadavg()[0]:.1f})"
            )
    finally:
        shutil.rmtree(work, ignore_errors=True)
        if tree is not None:
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                capture_output=True,
            )


if __name__ == "__main__":
    main()
