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
