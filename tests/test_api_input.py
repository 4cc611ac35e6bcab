"""The Python API's first hour: what a notebook passes in is taken, or refused naming it.

Each refusal is one :class:`quadwind.ConfigError` naming the argument or key, the value and
what is allowed, raised before any flight (never a TypeError or ValueError from inside).
"""

from __future__ import annotations

import numpy as np
import pytest

import quadwind
from quadwind import ConfigError

SHORT = ["simulation.duration=0.5"]


@pytest.fixture(scope="module")
def cfg():
    return quadwind.load("paper-s1", SHORT)


def test_numpy_scalars_are_numbers(cfg):
    # a seed from np.arange, a mass from an array: "must be a whole number" was wrong
    c = cfg.replace(
        **{
            "simulation.seed": np.int64(3),
            "vehicle.mass": np.float32(140.0),
            "aero.scale": np.int32(1),
            "rsmc.eta_p": [np.float32(1.0), 1.0, 1.0],
            "dispersions.vehicle.mass": {"normal": [np.float32(135.0), np.int64(5)]},
        }
    )
    assert c.simulation.seed == 3 and type(c.simulation.seed) is int
    assert c.vehicle.mass == 140.0 and type(c.vehicle.mass) is float
    assert c.dispersions["vehicle.mass"] == {"normal": [135.0, 5.0]}
    with pytest.raises(ConfigError, match=r"simulation.seed = .*1\.5.*: must be a whole number"):
        cfg.replace(**{"simulation.seed": np.float64(1.5)})


@pytest.mark.parametrize(
    "source, sets, words",
    [
        (5, None, ["source=5", "built-in scenario id", "paper-s1"]),
        ({"vehicle": {}}, None, ["source={'vehicle': {}}", "TOML file"]),
        (None, None, ["source=None"]),
        ("paper-s1", "simulation.duration=0.5", ["sets='simulation.duration=0.5'", "a list"]),
        ("paper-s1", [5], ["sets=[5]", "'section.key=value' strings"]),
        ("paper-s1", {"simulation.duration": 0.5}, ["sets={'simulation.duration': 0.5}"]),
    ],
)
def test_load_refuses_a_source_or_sets_of_the_wrong_type(source, sets, words):
    with pytest.raises(ConfigError) as info:
        quadwind.load(source, sets)
    for w in words:
        assert w in str(info.value)


def test_load_takes_a_path(tmp_path):
    from pathlib import Path

    f = tmp_path / "mine.toml"
    f.write_text('base = "paper-s1"\n[simulation]\nduration = 0.5\n')
    assert quadwind.load(f).simulation.duration == 0.5
    with pytest.raises(ConfigError, match=r"nope.toml: no such file"):
        quadwind.load(tmp_path / "nope.toml")
    assert quadwind.load(Path("paper-s1"), ("simulation.duration=0.5",)).scenario.name


@pytest.mark.parametrize("seed", [1.5, True, "3", float("nan"), [1]])
def test_simulate_refuses_a_seed_that_is_not_a_whole_number(cfg, seed):
    # int(seed) flew seed 1 for 1.5 and True, and raised ValueError / TypeError for the rest
    with pytest.raises(ConfigError, match=r"^seed = .*: must be a whole number$"):
        quadwind.simulate(cfg, seed=seed)


def test_simulate_takes_a_numpy_seed(cfg):
    a = quadwind.simulate(cfg, seed=np.int64(4))
    b = quadwind.simulate(cfg, seed=4.0)
    assert a.config.simulation.seed == b.config.simulation.seed == 4
    assert a.data.tobytes() == b.data.tobytes()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"n_runs": 2.5}, "n_runs = 2.5: must be a whole number"),
        ({"n_runs": "2"}, "n_runs = '2': must be a whole number"),
        ({"n_runs": None}, "n_runs = None: must be a whole number"),
        ({"n_runs": True}, "n_runs = True: must be a whole number"),
        ({"threads": -1}, "threads = -1: must be >= 0 (0 = all cores)"),
        ({"threads": "2"}, "threads = '2': must be a whole number"),
        ({"threads": 1.5}, "threads = 1.5: must be a whole number"),
        ({"keep_timeseries": True, "keep_every": 1.5}, "keep_every = 1.5: must be a whole"),
        ({"keep_every": "2"}, "keep_every = '2': must be a whole number"),
        ({"seed": 1.5}, "seed = 1.5: must be a whole number"),
        ({"seed": "a"}, "seed = 'a': must be a whole number"),
        ({"start": -1}, "start = -1: must be >= 0"),
        ({"start": 1.5}, "start = 1.5: must be a whole number"),
        ({"max_memory": "1G"}, "max_memory = '1G': must be a whole number of bytes"),
        ({"max_memory": 0}, "max_memory = 0: must be a whole number of bytes >= 1"),
        ({"progress": 5}, "progress = 5: must be a callable"),
    ],
)
def test_simulate_batch_refuses_bad_arguments_naming_them(cfg, kwargs, words):
    kwargs = {"n_runs": 2, "threads": 1, **kwargs}
    with pytest.raises(ConfigError) as info:
        quadwind.simulate_batch(cfg, **kwargs)
    assert words in str(info.value)


def test_load_refuses_a_max_memory_that_is_not_bytes():
    with pytest.raises(ConfigError, match=r"max_memory = '1GB': must be a whole number of bytes"):
        quadwind.load("paper-s1", SHORT, max_memory="1GB")


def test_a_bool_is_not_a_whole_number(cfg):
    with pytest.raises(ConfigError, match=r"simulation.seed = True: must be a whole number"):
        cfg.replace(**{"simulation.seed": True})


@pytest.fixture(scope="module")
def res(cfg):
    return quadwind.simulate(cfg)


def test_a_result_is_a_mapping_of_its_columns(res):
    assert "pos_err" in res and "nope" not in res and 0 not in res
    assert list(res) == list(res.columns)
    with pytest.raises(KeyError, match=r"no column 'nope'; columns: t, x, y"):
        res["nope"]
    for key in (slice(0, 3), ["x", "y"], 0):
        with pytest.raises(TypeError, match=r"indexed by a column name .* Result.data\[rows\]"):
            res[key]


@pytest.mark.parametrize("tol", [0, -1.0, float("nan"), float("inf"), "a", None, True])
def test_metrics_refuses_a_tolerance_that_is_no_distance(res, tol):
    with pytest.raises(ConfigError, match=r"^metrics\(tol=.*\): tol is a position error \(m\)"):
        res.metrics(tol=tol)
    assert res.metrics(tol=np.float32(2.0))["status"] == "ok"


def test_plot_without_matplotlib_names_the_pip_command(res, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(ConfigError, match=r"pip install 'quadwind\[plot\]'"):
        res.plot()


def test_a_batch_reads_well(cfg):
    b = quadwind.simulate_batch(cfg, 2, seed=1, threads=1)
    text = repr(b)
    assert text.startswith("<quadwind.BatchResult 2 runs, seed 1: 2 ok; ") and "array" not in text
    fields = {f.name: f.metadata for f in b.table().schema}
    assert fields["wall_time"][b"unit"] == b"s"
    assert fields["seed"][b"description"].startswith(b"the run's seed, simulation.seed")
    assert fields["rms_pos_after20"][b"unit"] == b"m"


@pytest.mark.parametrize(
    "key, words",
    [
        ("simulation.durration", "replace(): simulation.durration: unknown key"),
        ("simulation", "replace(): simulation: must be section.key"),
        ("plugins.files", "replace(): plugins.files: plug-ins are loaded with --plugin"),
    ],
)
def test_replace_names_itself_not_the_command_line(cfg, key, words):
    with pytest.raises(ConfigError) as info:
        cfg.replace(**{key: 1.0})
    assert str(info.value).startswith(words)
