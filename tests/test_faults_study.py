"""The shipped ``motor-faults`` study: a grid axis whose values are whole ``[[faults]]``
lists, flown and replayed exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

import quadwind
from quadwind.runs import sweep
from quadwind.runs.sweep.study import replay_sets
from quadwind.schema import ConfigError


def test_the_fault_axis_reaches_each_points_config():
    study = sweep.load_study("motor-faults")
    assert study.n_runs == 2 * 4 * 3 * 10
    cases = set()
    for p in study.points:
        f = p.config.faults
        cases.add(tuple((e.rotor, e.time, e.effectiveness) for e in f))
        assert p.config.vehicle.preset in ("hummingbird", "hexarotor")
    assert cases == {(), ((1, 30.0, 0.5),), ((1, 30.0, 0.0),)}
    quick = sweep.load_study("motor-faults", quick=True)
    assert {p.values["faults"] for p in quick.points} == set(study.grid["faults"])


def test_a_fault_axis_value_must_be_a_list_of_tables(tmp_path):
    src = tmp_path / "bad.toml"
    src.write_text('[study]\nbase = "motor-failure"\n[grid]\nfaults = [1, 2]\n')
    with pytest.raises(ConfigError, match=r"\[grid\] faults: each value must be a list"):
        sweep.load_study(str(src))
    src.write_text('[study]\nbase = "motor-failure"\n[grid]\nfaults = [[{rotor = 9}]]\n')
    with pytest.raises(ConfigError, match="faults"):
        sweep.load_study(str(src))


# the paper's quadrotor and RSMC in Scenario 1: the same machinery as the shipped study's
# hexarotor, on kernels the rest of the suite compiles anyway (a hexarotor with INDI, with
# and without faults, cost the suite two kernels of its own: a minute from an empty cache)
SMALL = """
[study]
name = "faults-small"
base = "paper-s1"
seeds = 1
seed = 1
tolerance = 2.0
success_metric = "max_pos_after20"
metrics = ["diverged_at", "max_pos_after20", "final_pos_err", "peak_rotor"]

[study.set]
"simulation.duration" = 40.0

[grid]
faults = [[], [{rotor = 1, time = 30.0, kind = "loss", effectiveness = 0.0}]]
"""


def test_a_fault_axis_sweep_replays_exactly(tmp_path):
    """The shipped study's machinery on two points (its full quick form flies 36 runs):
    the paper's quadrotor with the RSMC, without and with a total loss of rotor 1."""
    src = tmp_path / "small.toml"
    src.write_text(SMALL)
    res = sweep.run_sweep(str(src), tmp_path / "out", workers=1, progress=False, log=lambda s: 0)
    assert res.complete
    t = sweep.read_results(tmp_path / "out")
    cols = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    study = res.study
    i = next(k for k in range(len(cols["point"])) if "effectiveness = 0.0" in cols["faults"][k])
    j = next(k for k in range(len(cols["point"])) if cols["faults"][k] == "[]")
    row = {c: cols[c][i] for c in cols}
    cfg = quadwind.load(study.base, replay_sets(study, row))
    assert cfg.faults and cfg.faults[0].effectiveness == 0.0
    m = quadwind.simulate(cfg).metrics()
    for k in ("max_pos_after20", "final_pos_err", "peak_rotor"):
        a, b = float(row[k]), float(m[k])
        assert (math.isnan(a) and math.isnan(b)) or a == b, k
    # the fault changes the flight: the twin without it stays within metres of the path
    # (S1's wind; 5.2 m here), the quadrotor that loses rotor 1 at 30 s is lost (365 m)
    assert cols["max_pos_after20"][j] < 10.0
    assert cols["max_pos_after20"][i] > 10.0 * cols["max_pos_after20"][j]
    assert "## Per grid point" in (tmp_path / "out" / "SUMMARY.md").read_text()
    assert np.all(np.isfinite(cols["peak_rotor"]))
