"""A run in a notebook: the Result's repr, DataFrames with units, figures, quadwind.read."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import quadwind
from quadwind import metrics as metrics_mod
from quadwind.output import write_timeseries
from quadwind.report import metrics_doc

pd = pytest.importorskip("pandas")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def res():
    # a short flight that diverges: the headline must say when and why, not "ok"
    cfg = quadwind.load("paper-s1", ["simulation.duration=3", "controller.kind=pd"])
    return quadwind.simulate(cfg)


@pytest.fixture(scope="module")
def ok_res():
    return quadwind.simulate(quadwind.load("paper-s1", ["simulation.duration=22"]))


def test_repr_names_status_time_and_headline(res, ok_res):
    assert not res.status.ok
    text = repr(res)
    assert f"diverged at t = {res.status.time:.4f} s" in text
    assert f"simulated: {res.simulated_time:.2f} s" in text
    assert res.simulated_time < 3.0  # the time flown, not the time asked for
    assert res.simulated_time == res.status.time  # where the guard stopped it
    m = ok_res.metrics()
    assert f"rms_pos_after20: {m['rms_pos_after20']:.4g} m" in repr(ok_res)
    assert f"peak_rotor: {m['peak_rotor']:.4g} rad/s" in repr(ok_res)
    html = ok_res._repr_html_()
    assert html.count("<tr>") == len(ok_res.headline())
    assert "&lt;" not in html.split("<table>")[0]  # the label is escaped, not broken


def test_metrics_match_the_module_and_are_recomputed_per_tol(ok_res):
    m1 = ok_res.metrics()
    assert m1 == metrics_mod.of_result(ok_res)
    m5 = ok_res.metrics(tol=5.0)
    assert m5["t_enter"] <= m1["t_enter"] or math.isnan(m1["t_enter"])
    m1["peak_rotor"] = -1.0  # a copy: the cached metrics are not changed by the caller
    assert ok_res.metrics()["peak_rotor"] > 0


def test_to_pandas_carries_units_and_every_value(ok_res):
    df = ok_res.to_pandas()
    assert list(df.columns) == list(ok_res.columns)
    assert df.attrs["units"] == ok_res.units
    assert df.attrs["units"]["rotor_1"] == "rad/s"
    np.testing.assert_array_equal(df.to_numpy(), ok_res.data)


def test_read_gives_back_the_written_series_with_units(ok_res, tmp_path):
    write_timeseries(tmp_path / "timeseries.parquet", ok_res)
    df = quadwind.read(tmp_path)  # a run folder
    np.testing.assert_array_equal(df.to_numpy(), ok_res.data)
    assert df.attrs["units"] == ok_res.units
    assert df.attrs["seed"] == ok_res.config.simulation.seed
    assert df.attrs["status"] == "ok" == ok_res.to_pandas().attrs["status"]
    assert quadwind.units(tmp_path / "timeseries.parquet") == ok_res.units
    # a run that stopped early says so, as Result.to_pandas does (the table alone, no meta.json)
    from quadwind.sim import Result, Status

    why = "plug-in x.py: trajectory model 'x': its code raised ZeroDivisionError"
    stopped = Result(ok_res.data[:5], ok_res.config, Status("error", ok_res.data[4, 0], why))
    (tmp_path / "stopped").mkdir()
    write_timeseries(tmp_path / "stopped" / "timeseries.parquet", stopped)
    attrs = quadwind.read(tmp_path / "stopped").attrs
    assert attrs["status"] == str(stopped.status) == stopped.to_pandas().attrs["status"]
    assert attrs["status"].startswith("stopped by an error after t = ")
    (tmp_path / "csv").mkdir()
    write_timeseries(tmp_path / "csv" / "timeseries.parquet", ok_res, fmt="csv")
    dfc = quadwind.read(tmp_path / "csv")
    assert dfc.attrs["units"] == ok_res.units
    np.testing.assert_allclose(dfc.to_numpy(), ok_res.data, rtol=0, atol=0)


def test_read_refuses_what_it_cannot_read(tmp_path):
    with pytest.raises(quadwind.ConfigError, match="no table here"):
        quadwind.read(tmp_path)
    (tmp_path / "x.txt").write_text("a\n")
    with pytest.raises(quadwind.ConfigError, match="allowed: a .parquet or .csv"):
        quadwind.read(tmp_path / "x.txt")
    with pytest.raises(quadwind.ConfigError, match="backend 'arrow'"):
        quadwind.read(tmp_path, backend="arrow")


def test_a_missing_optional_package_names_the_pip_command(ok_res, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    with pytest.raises(quadwind.ConfigError, match=r"pip install 'quadwind\[analysis\]'"):
        ok_res.to_pandas()


def test_plot_draws_every_standard_figure_with_data(ok_res, tmp_path):
    pytest.importorskip("matplotlib")
    figs = ok_res.plot()
    assert set(figs) == {"path", "states", "errors", "rotors", "wind", "disturbance"}
    for name, fig in figs.items():
        lines = [ln for ax in fig.axes for ln in ax.get_lines() if len(ln.get_xdata()) > 1]
        assert lines, f"figure {name} has no drawn data"
    paths = ok_res.plot(out=tmp_path)
    assert {p.suffix for p in paths} == {".png", ".svg"}
    assert all(p.stat().st_size > 5000 for p in paths)


def test_plot_into_a_folder_never_writes_over_a_users_file(ok_res, tmp_path):
    pytest.importorskip("matplotlib")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "path.png").write_text("my figure")
    with pytest.raises(quadwind.ConfigError, match="Result.plot.*not written by quadwind"):
        ok_res.plot(out=mine)
    assert (mine / "path.png").read_text() == "my figure"
    assert sorted(f.name for f in mine.iterdir()) == ["path.png"]
    # a folder it wrote, it writes again; a user's file added there later is kept
    figs = tmp_path / "figs"
    ok_res.plot(out=figs)
    (figs / "notes.txt").write_text("mine")
    assert len(ok_res.plot(out=figs)) == 12 and (figs / "notes.txt").read_text() == "mine"


def test_save_writes_the_run_folder_that_read_gives_back_bit_for_bit(res, tmp_path):
    pytest.importorskip("pyarrow")
    out = res.save(tmp_path / "run")
    assert sorted(f.name for f in out.iterdir() if not f.name.startswith(".")) == [
        "config.toml",
        "meta.json",
        "metrics.json",
        "timeseries.parquet",
    ]
    df = quadwind.read(out)
    assert list(df.columns) == list(res.columns)
    assert np.array_equal(df.to_numpy().view(np.int64), res.data.view(np.int64))
    assert df.attrs["units"]["x"] == "m"
    # the diverged status is what the folder says, as quadwind run writes it
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "diverged" and meta["diverged_at"] == res.status.time
    # the config it holds loads and flies the same run
    again = quadwind.simulate(quadwind.load(str(out / "config.toml")))
    assert np.array_equal(again.data.view(np.int64), res.data.view(np.int64))


def test_save_never_writes_over_what_it_did_not_write(res, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(quadwind.ConfigError, match="mine"):
            res.save(mine, force=force)
    assert sorted(f.name for f in mine.iterdir()) == ["notes.txt"]
    ours = res.save(tmp_path / "ours", format="csv")
    with pytest.raises(quadwind.ConfigError, match="--force|force"):
        res.save(ours)
    again = res.save(ours, force=True)  # replaced: the CSV of the first save is gone
    assert (again / "timeseries.parquet").is_file() and not (again / "timeseries.csv").exists()


def test_save_refusals_name_its_arguments_not_the_command_lines(res, tmp_path):
    # they said "--out ...: directory exists and is not empty; use --force to replace"
    ours = res.save(tmp_path / "ours")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    theirs = res.save(tmp_path / "theirs")
    (theirs / "notes.txt").write_text("mine")
    said = []
    for out, force in ((ours, False), (mine, True), (theirs, True), ("", False)):
        with pytest.raises(quadwind.ConfigError) as err:
            res.save(out, force=force)
        said.append(str(err.value))
    assert all(s.startswith("Result.save(out) ") and "--" not in s for s in said), said
    assert said[0].endswith("use force=True to replace") and "an empty path" in said[3]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"out": None}, "out=None"),
        ({"out": "x", "format": "xlsx"}, "format='xlsx'.*allowed: 'parquet', 'csv'"),
        ({"out": "x", "force": "yes"}, "force='yes'"),
    ],
)
def test_save_refuses_bad_arguments_in_one_line_and_writes_nothing(res, tmp_path, kwargs, match):
    kwargs = {**kwargs, "out": tmp_path / kwargs["out"] if kwargs["out"] else None}
    with pytest.raises(quadwind.ConfigError, match=match) as err:
        res.save(**kwargs)
    assert "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_a_calm_run_has_no_wind_figure():
    pytest.importorskip("matplotlib")
    cfg = quadwind.load("paper-s1", ["simulation.duration=1", "wind.enabled=false"])
    figs = quadwind.simulate(cfg).plot()
    assert "wind" not in figs and "path" in figs


def test_docs_metrics_page_is_generated_from_the_code():
    page = (ROOT / "docs" / "metrics.md").read_text()
    assert page == metrics_doc.render(), (
        "docs/metrics.md is stale: python -m quadwind.report.metrics_doc > docs/metrics.md"
    )
    for name, unit, _ in metrics_mod.METRICS:
        assert f"| `{name}` | {unit or '-'} |" in page


def test_plot_leaves_the_users_backend_figures_and_style_as_they_were(ok_res):
    matplotlib = pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    backend = matplotlib.get_backend()
    plt.switch_backend("pdf")  # the user's: any other than the commands' Agg
    try:
        mine = plt.figure()
        # the user's style; a salt of their own, since a command run earlier in the process
        # (test_look's, before this file) set the house style for the whole process
        with matplotlib.rc_context({"font.size": 17.0, "svg.hashsalt": "mine"}):
            figs = ok_res.plot()
            # switching the backend of a loaded pyplot closed every figure of the user
            assert matplotlib.get_backend() == "pdf" and plt.fignum_exists(mine.number)
            assert plt.rcParams["font.size"] == 17.0 and plt.rcParams["svg.hashsalt"] == "mine"
        title = figs["path"].axes[1].title  # drawn in the house style all the same
        assert title.get_fontsize() == 11
    finally:
        plt.close("all")
        plt.switch_backend(backend)


def test_the_time_flown_is_the_duration_when_the_last_row_comes_before_the_end():
    # rows every 300 steps of a 2.5-s flight end at 2.4 s: the headline said 2.40 s flown
    res = quadwind.simulate(
        quadwind.load("paper-s1", ["simulation.duration=2.5", "simulation.log_every=300"])
    )
    assert res.status.ok and res["t"][-1] == pytest.approx(2.4)
    assert res.simulated_time == 2.5 and "simulated: 2.50 s" in repr(res)
