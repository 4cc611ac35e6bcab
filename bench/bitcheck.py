"""Are this checkout's default outputs the bits of a baseline revision's?  One command.

Usage::

    python bench/bitcheck.py --baseline REV [--case NAME ...]

The cases are :data:`compare.CASES` (the flights whose speed ``bench/compare.py`` times) and
two wind records (``quadwind wind`` with Dryden and with von Karman turbulence).  ``REV`` is
checked out into a temporary git worktree; each side flies every case in a child process
and hashes every logged column as its float64 bit pattern (so a NaN, a -0.0 or a last-bit
change is a difference), and the table names each case's columns that differ, with the
largest absolute difference.  A case the baseline cannot fly shows only the new side.

The exit status is 0 when every case both sides fly is equal, 1 otherwise; nothing else
is judged.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import CASES, REPO, _worktree  # noqa: E402

WIND_CASES = {
    "wind record, Dryden (paper-s1, 10 m)": ("paper-s1", []),
    "wind record, von Karman (paper-s1, 10 m)": ("paper-s1", ["turbulence.model=von-karman"]),
}

CHILD = r"""
import json, sys
import numpy as np
import quadwind
flights, winds, out_dir = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
out = {}

for name, (scen, sets) in flights.items():
    try:
        res = quadwind.simulate(quadwind.load(scen, sets))
        data = {c: np.asarray(res[c], dtype=np.float64) for c in res.columns}
    except Exception as exc:
        out[name] = {"error": f"{type(exc).__name__}: {exc}"[:200]}
        continue
    np.savez(f"{out_dir}/{len(out)}.npz", **data)
    out[name] = {"file": f"{out_dir}/{len(out)}.npz", "status": res.status.state}
for name, (scen, sets) in winds.items():
    try:
        from quadwind.runs.wind import wind_columns, wind_record
        cfg = quadwind.load(scen, sets + ["wind.enabled=true"])
        rec = wind_record(cfg, 10.0)
        names = [c[0] for c in wind_columns(cfg)]
        data = {n: np.asarray(rec[:, i], dtype=np.float64) for i, n in enumerate(names)}
    except Exception as exc:
        out[name] = {"error": f"{type(exc).__name__}: {exc}"[:200]}
        continue
    np.savez(f"{out_dir}/{len(out)}.npz", **data)
    out[name] = {"file": f"{out_dir}/{len(out)}.npz"}
print("RESULT " + json.dumps(out))
"""


def _fly(src: Path, flights: dict, winds: dict, where: Path) -> dict:
    where.mkdir(parents=True, exist_ok=True)
    p = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(flights), json.dumps(winds), str(where)],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "PYTHONPATH": str(src)},
    )
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"child failed ({p.returncode}): {p.stderr[-1500:]}")


def _differences(new_file: str, old_file: str) -> list[str]:
    import numpy as np

    new, old = np.load(new_file), np.load(old_file)
    out = []
    for c in sorted(set(new.files) | set(old.files)):
        if c not in old.files or c not in new.files:
            out.append(f"{c} (only {'new' if c in new.files else 'baseline'})")
            continue
        a, b = new[c], old[c]
        if a.shape != b.shape:
            out.append(f"{c} (rows {len(a)} vs {len(b)})")
        elif not np.array_equal(a.view(np.int64), b.view(np.int64)):
            d = np.nanmax(np.abs(a - b)) if np.isfinite(a - b).any() else float("nan")
            out.append(f"{c} (max |diff| {d:.3g})")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    names = [*CASES, *WIND_CASES]
    ap.add_argument("--case", action="append", choices=names, help="cases (default all)")
    a = ap.parse_args(argv)
    chosen = a.case or names
    flights = {n: CASES[n] for n in chosen if n in CASES}
    winds = {n: WIND_CASES[n] for n in chosen if n in WIND_CASES}
    tree = _worktree(a.baseline)
    tmp = Path(tempfile.mkdtemp(prefix="quadwind-bitcheck-"))
    try:
        new = _fly(REPO / "src", flights, winds, tmp / "new")
        old = _fly(tree / "src", flights, winds, tmp / "baseline")
        rev = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", a.baseline],
            capture_output=True,
            text=True,
        ).stdout.strip()
        print(f"baseline {a.baseline} ({rev}): every logged column as float64 bit patterns\n")
        print("| case | verdict |")
        print("|---|---|")
        bad = 0
        for name in chosen:
            n, o = new[name], old[name]
            if "error" in n:
                print(f"| {name} | new side failed: {n['error']} |")
                bad += 1
            elif "error" in o:
                print(f"| {name} | baseline cannot fly it ({o['error']}) |")
            else:
                diff = _differences(n["file"], o["file"])
                if diff:
                    bad += 1
                    more = f" and {len(diff) - 6} more" if len(diff) > 6 else ""
                    print(f"| {name} | differs: {', '.join(diff[:6])}{more} |")
                else:
                    print(f"| {name} | equal |")
        print(f"\n{len(chosen) - bad} of {len(chosen)} cases equal")
        return 1 if bad else 0
    finally:
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
            capture_output=True,
        )
        shutil.rmtree(tree.parent, ignore_errors=True)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
