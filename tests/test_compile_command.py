"""The flight kernel's compile, said apart from the flight.

The commands run in fresh processes over an empty ``QUADWIND_CACHE_DIR`` (what a first run of
a combination meets) with short flights; the compiles are of combinations the rest of the
suite flies too.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

NOTICE = "quadwind: compiling flight kernels"
SHORT = ["--set", "simulation.duration=1.0"]


def _quadwind(cache, *argv, **env):
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(cache), QUADWIND_SERVER="off", **env)
    return subprocess.run(
        [sys.executable, "-m", "quadwind", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )


def _kernel_files(cache):
    d = cache / "kernels" / "combinations"
    return sorted(p.name for p in d.rglob("*") if p.is_file()) if d.is_dir() else []


def test_a_first_run_reports_its_compile_apart_from_its_flight(tmp_path):
    cache = tmp_path / "cache"
    first = _quadwind(cache, "run", "paper-s1", "--set", "controller.kind=pd", *SHORT,
                      "--out", str(tmp_path / "first"))  # fmt: skip
    assert first.returncode in (0, 3), first.stderr[-2000:]  # PD diverges in paper-s1
    assert NOTICE in first.stderr
    lines = first.stdout.splitlines()
    said = [ln for ln in lines if "compiled the flight kernel in" in ln]
    assert len(said) == 1 and "(once for this combination of models)" in said[0], lines
    meta = json.loads((tmp_path / "first" / "meta.json").read_text())
    assert meta["compile_s"] > 1.0  # a compile takes seconds, a one-second flight far less
    assert 0 < meta["flight_s"] < meta["compile_s"]
    assert meta["compile_s"] + meta["flight_s"] == pytest.approx(meta["wall_time_s"], abs=1e-5)
    # the headline's time is the flight's own, not the compile's
    rows_in = float(lines[0].split(" rows in ")[1].split(" s ")[0])
    assert rows_in == pytest.approx(meta["flight_s"], abs=1e-3)

    again = _quadwind(cache, "run", "paper-s1", "--set", "controller.kind=pd", *SHORT,
                      "--out", str(tmp_path / "again"))  # fmt: skip
    assert again.returncode == first.returncode, again.stderr[-2000:]
    assert NOTICE not in again.stderr
    assert "compiled the flight kernel" not in again.stdout
    meta2 = json.loads((tmp_path / "again" / "meta.json").read_text())
    assert meta2["compile_s"] < meta["compile_s"] / 4  # a load from numba's cache
    for name in ("timeseries.parquet", "metrics.json"):  # timing alone: the same flight
        assert (tmp_path / "first" / name).read_bytes() == (tmp_path / "again" / name).read_bytes()


def test_a_batch_reports_its_compile_apart_from_its_flights(tmp_path):
    from quadwind.cli import main

    out = tmp_path / "batch"
    code = main(
        ["batch", "paper-s1", *SHORT, "--runs", "3", "--threads", "2", "--out", str(out),
         "--no-progress"]
    )  # fmt: skip
    assert code == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["compile_s"] >= 0 and meta["flight_s"] > 0
    assert meta["compile_s"] + meta["flight_s"] == pytest.approx(meta["wall_time_s"], abs=1e-5)


def test_the_compile_wait_has_one_figure_in_the_notice_and_every_page_that_gives_it():
    from quadwind.dispatch import COMPILE_WAIT, COMPILING

    figure = re.match(r"\d+-\d+ s", COMPILE_WAIT).group(0)
    assert figure in COMPILING
    root = Path(__file__).resolve().parents[1]
    for page in ("README.md", "docs/extending.md", "docs/performance.md"):
        text = " ".join((root / page).read_text().split())
        assert f"{figure} of CPU" in text, page
        assert "bench/compile_wait.py" in text, page  # the command that measures it
        # no other figure for a new combination's compile
        assert not re.search(r"compile of about \d+-\d+ s|\b30-60 s\b", text), page
