"""The batched runner: same numbers as single runs, independent of N/chunking/threads,
divergence isolated per run, the CLI's runs.parquet, and the no-JIT debug path."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import quadwind
from quadwind import metrics as metrics_mod
from quadwind.cli import main
from quadwind.runs.batch import run_seeds, simulate_batch
from quadwind.sim import freeze_model


def _cfg(duration=3.0, **disp):
    cfg = quadwind.load("paper-s1", [f"simulation.duration={duration}"])
    if disp:
        cfg = cfg.replace(**{f"dispersions.{k}": v for k, v in disp.items()})
    return cfg


def test_batch_of_8_equals_8_single_runs_bitwise():
    cfg = _cfg(**{"vehicle.mass": {"normal": [135.0, 5.0]}})
    b = simulate_batch(cfg, 8, seed=11, keep_timeseries=True, keep_every=1, threads=2)
    _, seeds = run_seeds(11, 8)
    assert list(b.metrics["seed"]) == seeds
    assert len(set(seeds)) == 8
    # a dispersion moves the plant; the controller keeps the nominal model (135 kg)
    nominal = freeze_model(cfg)
    assert nominal.controller.model.mass == 135.0
    for i in range(8):
        mass = b.metrics["vehicle.mass"][i]
        single = quadwind.simulate(
            nominal.replace(**{"simulation.seed": seeds[i], "vehicle.mass": mass})
        )
        assert np.array_equal(single.data, b.timeseries[i].data), i
        m = metrics_mod.of_result(single)
        for k in metrics_mod.NUMERIC_METRICS:
            assert np.array_equal(m[k], b.metrics[k][i], equal_nan=True), (i, k)
    # the dispersion really varies
    assert np.std(b.metrics["vehicle.mass"]) > 1.0
    # without kept series the batch skips the Euler-angle columns: same metrics, bit for bit
    lean = simulate_batch(cfg, 8, seed=11, threads=2)
    for k in metrics_mod.NUMERIC_METRICS:
        assert np.array_equal(lean.metrics[k], b.metrics[k], equal_nan=True), k


def test_a_batch_without_dispersions_builds_its_bundles_once_and_flies_the_single_runs(
    monkeypatch,
):
    from quadwind import sim
    from quadwind.runs import batch

    built = []

    def counted(cfg, angles=True):
        built.append(angles)
        return sim.kernel_args(cfg, angles)

    monkeypatch.setattr(batch, "kernel_args", counted)
    cfg = _cfg(2.0)
    b = simulate_batch(cfg, 4, seed=5, keep_timeseries=True, keep_every=1, threads=2)
    assert built == [True]  # once for the batch, not once a run
    _, seeds = run_seeds(5, 4)
    for i in range(4):  # the seed still reaches the noise of each run
        single = quadwind.simulate(cfg.replace(**{"simulation.seed": seeds[i]}))
        assert np.array_equal(single.data, b.timeseries[i].data), i
    final = b.metrics["final_pos_err"]
    assert np.isfinite(final).all() and len(set(final.tolist())) == 4


def test_a_run_without_angles_differs_only_in_the_angle_columns():
    from quadwind.sim import columns, run_kernel

    cfg = _cfg()
    full, _ = run_kernel(cfg)
    lean, _ = run_kernel(cfg, angles=False)
    names = [c[0] for c in columns(cfg)]
    angles = {"roll", "pitch", "yaw", "roll_d", "pitch_d", "yaw_d"}
    assert angles <= set(names)
    for j, name in enumerate(names):
        if name in angles:
            assert np.isnan(lean[:, j]).all() and np.isfinite(full[:, j]).all(), name
        else:
            assert np.array_equal(lean[:, j], full[:, j], equal_nan=True), name


def test_run_i_is_the_same_whatever_n_chunking_or_threads():
    cfg = _cfg(2.0, **{"aero.scale": {"uniform": [0.1, 1.0]}})
    full = simulate_batch(cfg, 6, seed=3, threads=2)
    chunk = simulate_batch(cfg, 2, seed=3, start=4, threads=1)
    other_n = simulate_batch(cfg, 5, seed=3, threads=1)
    for k in ("seed", "aero.scale", "rms_pos_after20", "peak_rotor", "max_D_x", "final_pos_err"):
        assert np.array_equal(full.metrics[k][4:6], chunk.metrics[k], equal_nan=True), k
        assert np.array_equal(full.metrics[k][:5], other_n.metrics[k], equal_nan=True), k
    assert list(chunk.metrics["run"]) == [4, 5]


def test_a_diverging_run_does_not_stop_or_corrupt_the_others():
    # zeta' = -K_sigma zeta + ...: RK4 is stable for K_sigma dt < 2.785, so at dt = 1 ms a
    # K_sigma above ~2785 1/s makes the attitude loop blow up (a numerical, not physical, limit)
    cfg = _cfg(2.0, **{"rsmc.sigma_a": {"uniform": [1.0, 5000.0]}})
    b = simulate_batch(cfg, 10, seed=5, keep_timeseries=True, keep_every=1)
    status = b.metrics["status"]
    sig = b.metrics["rsmc.sigma_a"]
    assert "diverged" in set(status) and "ok" in set(status)
    assert all(s == "diverged" for s, g in zip(status, sig, strict=True) if g > 3500)
    assert all(s == "ok" for s, g in zip(status, sig, strict=True) if g < 2000)
    _, seeds = run_seeds(5, 10)
    for i in np.nonzero(status == "ok")[0][:2]:
        single = quadwind.simulate(
            cfg.replace(**{"simulation.seed": seeds[i], "rsmc.sigma_a": float(sig[i])})
        )
        assert single.status.ok
        assert np.array_equal(single.data, b.timeseries[i].data)
    for i in np.nonzero(status == "diverged")[0]:
        assert np.isfinite(b.metrics["diverged_at"][i])
        assert b.metrics["reason"][i]


def test_an_invalid_draw_is_marked_and_the_rest_run():
    # a normal mass with a huge spread draws negative masses for some runs
    cfg = _cfg(1.0, **{"vehicle.mass": {"normal": [135.0, 400.0]}})
    b = simulate_batch(cfg, 12, seed=2)
    st = b.metrics["status"]
    bad = st == "invalid"
    assert bad.any() and (~bad).any()
    assert all(m <= 0 for m in b.metrics["vehicle.mass"][bad])
    assert all("vehicle.mass" in r for r in b.metrics["reason"][bad])


def test_batch_cli_writes_runs_parquet(tmp_path, capsys):
    out = tmp_path / "b"
    args = ["batch", "paper-s1", "--runs", "6", "--out", str(out), "--no-progress"]
    args += ["--set", "simulation.duration=2", "--keep-timeseries", "--keep-every", "50"]
    assert main(args) == 0
    t = pq.read_table(out / "runs.parquet")
    assert t.num_rows == 6
    for c in ("run", "seed", "status", *metrics_mod.NUMERIC_METRICS):
        assert c in t.column_names
    assert sorted(p.name for p in (out / "timeseries").iterdir())[0] == "run_000000"
    ts = pq.read_table(out / "timeseries" / "run_000000" / "timeseries.parquet")
    assert ts.num_rows == 2001 // 50 + 1
    # bad input: no output left behind
    bad = tmp_path / "bad"
    assert main(["batch", "paper-s1", "--runs", "0", "--out", str(bad)]) == 2
    assert not bad.exists()
    # a flight of fewer than 100 logged rows kept every 100th (t = 0 alone), and its kept
    # config (log_every 100) was refused after the flights; an explicit --keep-every
    # above the rows is refused before them
    short = ["--set", "simulation.duration=0.05", "--keep-timeseries", "--no-progress"]
    assert main(["batch", "paper-s1", "--runs", "2", *short, "--out", str(bad)]) == 0
    kept = pq.read_table(bad / "timeseries" / "run_000001" / "timeseries.parquet")
    t = kept.column("t").to_numpy()
    assert t.tolist() == [0.0, 0.05]  # keep_every 50: the first row and the last
    over = tmp_path / "over"
    assert (
        main(["batch", "paper-s1", "--runs", "2", *short, "--keep-every", "51", "--out", str(over)])
        == 2
    )
    assert not over.exists() and "allowed: 1 to 50" in capsys.readouterr().err
    shutil.rmtree(bad)
    # --keep-every without --keep-timeseries was accepted, and kept nothing
    assert main(["batch", "paper-s1", "--runs", "2", "--keep-every", "5", "--out", str(bad)]) == 2
    assert not bad.exists()


@pytest.mark.parametrize("kind", ["rsmc"])
def test_numba_disable_jit_still_runs(kind, tmp_path):
    code = (
        "import json, quadwind;"
        f"c = quadwind.load('paper-s1', ['simulation.duration=0.02', 'controller.kind={kind}']);"
        "r = quadwind.simulate(c);"
        "print(json.dumps([r.status.state, r.data[-1].tolist()]))"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    p = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert p.returncode == 0, p.stderr[-2000:]
    state, last = json.loads(p.stdout.strip().splitlines()[-1])
    jit = quadwind.simulate(
        quadwind.load("paper-s1", ["simulation.duration=0.02", f"controller.kind={kind}"])
    )
    assert state == "ok"
    np.testing.assert_allclose(last, jit.data[-1], rtol=1e-12, atol=1e-12)


def test_batch_output_carries_its_provenance_and_reruns_from_it(tmp_path):
    import json

    import quadwind

    scen = tmp_path / "dispersed.toml"
    scen.write_text(
        'base = "paper-s1"\n[simulation]\nduration = 22.0\n'
        '[dispersions]\n"vehicle.mass" = { normal = [135, 5] }\n'
    )
    out = tmp_path / "b"
    args = ["batch", str(scen), "--runs", "3", "--seed", "7", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 7 and meta["n_runs"] == 3 and meta["models"]["controller"] == "rsmc"
    assert meta["dispersions"] == {"vehicle.mass": {"normal": [135, 5]}}
    assert len(meta["code_fingerprint"]) >= 12 and meta["command"].startswith("quadwind batch")
    # units travel in the Parquet schema
    units = quadwind.units(out / "runs.parquet")
    assert units["rms_pos_after20"] == "m" and units["peak_rotor"] == "rad/s"
    # the written config flies the same runs
    again = tmp_path / "again"
    assert (
        main(
            ["batch", str(out / "config.toml"), "--runs", "3", "--out", str(again), "--no-progress"]
        )
        == 0
    )
    a, b = pq.read_table(out / "runs.parquet"), pq.read_table(again / "runs.parquet")
    for c in ("seed", "vehicle.mass", "rms_pos_after20", "peak_rotor", "final_pos_err"):
        assert np.array_equal(a.column(c).to_numpy(), b.column(c).to_numpy())


def test_the_not_ok_line_counts_runs_that_differ_only_in_their_values_as_one_kind():
    # a dispersed mass below zero: each run's reason names its own value, and 151 "kinds"
    # of one run each made one 14-kB line for 300 runs
    from quadwind.cli.commands import not_ok_summary

    reasons = [f"vehicle.mass = {-v:.6g}: must be finite and > 0" for v in (64.03, 223.5, 1.0)]
    reasons += ["position error above 1000 m", "position error above 1000 m"]
    reasons += [f"kind {k} = 1e{k}" for k in "abcdef"]  # 6 more kinds: one line still
    n = len(reasons)
    m = {
        "status": ["invalid"] * 3 + ["diverged"] * 2 + ["error"] * 6,
        "reason": reasons,
        "run": list(range(10, 10 + n)),
        "diverged_at": [float("nan")] * 3 + [2.5, 1.5] + [float("nan")] * 6,
    }
    line = not_ok_summary(m, range(n))
    assert line.startswith(
        "3 invalid (vehicle.mass = -64.03: must be finite and > 0; the first in run 10); "
        "2 diverged (position error above 1000 m; the earliest at t = 1.5000 s, in run 14); "
    ), line
    assert line.count("error (") == 3 and line.endswith(
        "3 more of 3 other kinds (runs.parquet's status and reason)"
    ), line


def test_a_batch_whose_every_run_diverges_exits_3_and_says_when_and_why(tmp_path, capsys):
    from quadwind.cli import main

    out = tmp_path / "mc"
    sets = ["--set", "simulation.duration=1", "--set", "rsmc.lambda_a=1e6"]
    assert (
        main(["batch", "paper-s1", "--runs", "3", *sets, "--out", str(out), "--no-progress"]) == 3
    )
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("quadwind: 3 diverged (body rate exceeded")
    assert "the earliest at t = " in err[0] and "in run " in err[0]
    assert (out / "runs.parquet").is_file()  # the data is kept
    ok = tmp_path / "ok"
    argv = ["batch", "paper-s1", "--runs", "2", "--set", "simulation.duration=1", "--out", str(ok)]
    assert main([*argv, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
