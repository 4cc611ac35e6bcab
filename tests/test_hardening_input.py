"""Input and resources: every accepted input runs or is refused up front.

Each test reproduces an input that once broke quadwind: a value that crashed inside the
kernel, a file that is not UTF-8, a plan that exhausted memory before the first flight.
Each refusal is exit 2 with one line naming the key, before anything is written.  The
property test drives ``--set`` over every config key with random values of every type.
"""

import dataclasses
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from quadwind import load, memory
from quadwind.cli import main
from quadwind.config import CORE, SUBSECTIONS, ConfigError, model_tables
from quadwind.config import load as load_config
from quadwind.models import registry
from quadwind.runs.batch import simulate_batch
from quadwind.sim import simulate

SHORT = ["--set", "simulation.duration=0.05"]
BIG = "1" * 400


def refuse(args, tmp_path, capsys, *words):
    """Run ``quadwind args --out tmp/out``: exit 2, one line naming ``words``, nothing left."""
    out = tmp_path / "out"
    code = main([*args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("quadwind: error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    return err


# --------------------------------------------------------------------------------------
# numbers that crashed the kernel or the step count


CRASHERS = {
    "subnormal dt": ("simulation.dt=5e-324", "simulation.dt"),
    "400-digit mass": (f"vehicle.mass={BIG}", "vehicle.mass"),
    "400-digit gain": (f"rsmc.eta_p={BIG}", "rsmc.eta_p"),
    "400-digit gain list": (f"pd.Kp_p=[1, {BIG}, 1]", "pd.Kp_p"),
    "400-digit schedule": (f"wind.speed={BIG}", "wind.speed"),
    "huge duration": ("simulation.duration=1e308", "simulation.duration"),
    "subnormal controller rate": ("controller.rate=5e-324", "controller.rate"),
    "huge log_every": ("simulation.log_every=1e30", "simulation.log_every"),
    "tiny gravity": ("vehicle.g=1e-300", "vehicle.g"),
    "subnormal mass": ("vehicle.mass=1e-320", "vehicle.mass"),
    "400-digit seed": (f"simulation.seed={BIG}", "simulation.seed"),
}


@pytest.mark.parametrize("case", list(CRASHERS))
def test_values_that_crashed_are_refused_naming_the_key(case, tmp_path, capsys):
    setting, key = CRASHERS[case]
    refuse(["run", "hover", *SHORT, "--set", setting], tmp_path, capsys, key)


@pytest.mark.parametrize(
    "grid",
    [["--dt", "5e-324"], ["--duration", "1e308"], ["--duration", "20", "--max-memory", "1M"]],
)
def test_wind_grids_that_overflowed_are_refused(grid, tmp_path, capsys):
    args = ["wind", "paper-s1", *grid]
    refuse(args, tmp_path, capsys, grid[0])


def test_a_config_file_that_is_not_utf8(tmp_path, capsys):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('[scenario]\ndescription = "Übung"\n'.encode("latin-1"))
    refuse(["run", str(bad)], tmp_path, capsys, "latin1.toml", "UTF-8")


def test_a_study_file_that_is_not_utf8(tmp_path, capsys):
    bad = tmp_path / "study.toml"
    bad.write_bytes('[study]\nbase = "hover"\nname = "Übung"\n'.encode("latin-1"))
    refuse(["sweep", str(bad)], tmp_path, capsys, "study.toml", "UTF-8")


def test_a_byte_order_mark_starts_a_toml_file_as_nothing(tmp_path):
    # Notepad's UTF-8 starts with one: it was 'not valid TOML: Invalid statement (line 1)'
    from quadwind.runs.sweep import load_study

    text = 'base = "hover"\n[simulation]\nduration = 2.0\n'
    plain, bom = tmp_path / "plain.toml", tmp_path / "bom.toml"
    plain.write_text(text, encoding="utf-8")
    bom.write_text(text, encoding="utf-8-sig")
    assert load_config(str(bom)).to_dict() == load_config(str(plain)).to_dict()
    study = '[study]\nbase = "hover"\nseeds = 2\n[grid]\n"vehicle.mass" = [1.0, 1.1]\n'
    (tmp_path / "s.toml").write_text(study, encoding="utf-8-sig")
    load_study(str(tmp_path / "s.toml"))


def test_a_tune_objective_that_is_not_utf8(tmp_path, capsys):
    # Path.read_text() raised UnicodeDecodeError, which is no OSError: a traceback, exit 1
    bad = tmp_path / "objective.toml"
    bad.write_bytes("[objective]\n# Übung\n".encode("latin-1"))
    args = ["tune", "hover", "--controller", "rsmc", "--objective", str(bad)]
    refuse(args, tmp_path, capsys, "objective.toml", "UTF-8")


def test_ranges_are_checked_for_the_python_api_too():
    with pytest.raises(ConfigError, match="vehicle.g"):
        load("hover", ["vehicle.g=1e-300"])
    cfg = load("hover")
    with pytest.raises(ConfigError, match="vehicle.mass"):
        cfg.replace(**{"vehicle.mass": 1e-320})


def test_a_derived_config_checks_what_it_changes_and_not_what_it_shares(monkeypatch):
    # a batch run's config shares every section it does not change with the base config,
    # whose ranges were checked: those are not checked again (config.ranges._CHECKED)
    from quadwind.config import ranges
    from quadwind.config.core import with_values

    cfg = load("hover")
    checked = []
    real = ranges._check_fields
    monkeypatch.setattr(ranges, "_check_fields", lambda t, s: (checked.append(t), real(t, s)))
    run = with_values(cfg, {"simulation.seed": 7, "vehicle.mass": 1.1})
    assert {"simulation", "vehicle"} <= set(checked)
    assert "wind" not in checked and "controller" not in checked
    assert run.wind is cfg.wind
    # a changed section is always checked, whatever was found in range before
    with pytest.raises(ConfigError, match="vehicle.mass"):
        with_values(run, {"vehicle.mass": 1e-320})


# --------------------------------------------------------------------------------------
# the smaller input checks


def test_builtin_names_cannot_leave_their_folder(tmp_path, capsys):
    assert main(["scenario", "show", "../studies/paper-robustness"]) == 2
    assert "not a built-in name" in capsys.readouterr().err
    refuse(["sweep", "../scenarios/hover"], tmp_path, capsys, "not a built-in name")
    refuse(["run", "../studies/paper-robustness"], tmp_path, capsys, "not a built-in name")


def test_an_overlong_schedule_names_its_key(tmp_path, capsys):
    pieces = ", ".join(f"{{until = {i + 1}, value = 1}}" for i in range(10_001))
    refuse(["run", "hover", "--set", f"wind.speed=[{pieces}]"], tmp_path, capsys, "wind.speed")


def _study(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return str(p)


def test_summary_level_must_be_a_rate(tmp_path, capsys):
    s = _study(tmp_path, '[study]\nbase = "hover"\n[summary]\nlevel = 5\n')
    refuse(["sweep", s], tmp_path, capsys, "[summary] level")


def test_a_quick_duration_below_dt_blames_the_quick_table(tmp_path, capsys):
    s = _study(tmp_path, '[study]\nbase = "hover"\n[quick]\nduration = 0.0001\n')
    err = refuse(["sweep", s, "--quick"], tmp_path, capsys, "[quick] duration")
    assert "[study.set]" not in err


# --------------------------------------------------------------------------------------
# the log's memory is estimated before it is allocated


def test_a_log_larger_than_memory_is_refused_with_the_size_and_the_fix(
    tmp_path, capsys, monkeypatch
):
    # the machine: 27 GiB of log against less memory (pinned, so that a large
    # machine does not start a 50000 s flight)
    monkeypatch.setattr(memory, "available", lambda: 16 * 2**30)
    err = refuse(
        ["run", "paper-s1", "--set", "simulation.duration=50000"],
        tmp_path,
        capsys,
        "GiB",
        "simulation.log_every=",
    )
    assert "50,000,001 rows" in err


def test_max_memory_limits_the_log(tmp_path, capsys):
    args = ["run", "hover", "--set", "simulation.duration=10", "--max-memory", "1M"]
    refuse(args, tmp_path, capsys, "--max-memory", "simulation.log_every=")
    # thinned as the line says, the same flight fits
    out = tmp_path / "thin"
    code = main([*args, "--set", "simulation.log_every=20", "--out", str(out), "--quiet"])
    assert code == 0 and (out / "meta.json").is_file()
    capsys.readouterr()  # a cold cache's "compiling flight kernels" is that flight's, not the next
    refuse(["run", "hover", "--max-memory", "lots"], tmp_path, capsys, "--max-memory")


def test_simulate_refuses_before_allocating(monkeypatch):
    monkeypatch.setattr(memory, "available", lambda: 10_000_000)
    cfg = load_config("hover", ["simulation.duration=100"])  # no sim.check: simulate checks
    with pytest.raises(ConfigError, match="log_every"):
        simulate(cfg)
    with pytest.raises(ConfigError, match="batch needs"):
        simulate_batch(cfg, 4, threads=2)


# --------------------------------------------------------------------------------------
# plans are bounded and refused quickly when too large


def test_a_huge_batch_is_refused_before_planning(tmp_path, capsys):
    t0 = time.perf_counter()
    refuse(["batch", "hover", *SHORT, "--runs", "10000000"], tmp_path, capsys, "10,000,000")
    assert time.perf_counter() - t0 < 30  # it took 85 s before the first flight


def test_a_huge_study_is_refused_before_planning(tmp_path, capsys):
    s = _study(tmp_path, '[study]\nbase = "hover"\nseeds = 1000000000\n')
    refuse(["sweep", s], tmp_path, capsys, "seeds")
    axes = ["vehicle.mass", "vehicle.kT", "aero.scale", "wind.speed_factor", "turbulence.scale"]
    lo = {"vehicle.mass": 100.0, "vehicle.kT": 0.004}
    grid = "\n".join(
        f'"{a}" = [{", ".join(str(lo.get(a, 0.1) + 0.01 * i) for i in range(20))}]' for a in axes
    )
    s = _study(tmp_path, f'[study]\nbase = "hover"\n[grid]\n{grid}\n')
    t0 = time.perf_counter()
    refuse(["sweep", s], tmp_path, capsys, "3,200,000 grid points")
    assert time.perf_counter() - t0 < 30  # it was still loading after 90 s


def test_a_batch_draws_its_seeds_lazily_and_matches_run_seeds():
    from quadwind.runs.batch import run_seeds

    cfg = load("hover", ["simulation.duration=0.02"])
    res = simulate_batch(cfg, 5, seed=7, start=3, threads=2)
    assert list(res.metrics["seed"]) == run_seeds(7, 5, 3)[1]
    assert list(res.metrics["run"]) == [3, 4, 5, 6, 7]


# --------------------------------------------------------------------------------------
# the checks a mutation run removed without a test noticing


def test_duration_must_be_a_whole_number_of_steps(tmp_path, capsys):
    refuse(
        ["run", "hover", "--set", "simulation.duration=1.0005", "--set", "simulation.dt=0.001"],
        tmp_path,
        capsys,
        "simulation.duration",
        "whole number",
    )


def test_inertia_needs_three_values(tmp_path, capsys):
    refuse(["run", "hover", "--set", "vehicle.inertia=[1, 2]"], tmp_path, capsys, "vehicle.inertia")
    with pytest.raises(ConfigError, match="controller.model.inertia"):
        load("hover", ["controller.model.inertia=[1, 2]"])


# --------------------------------------------------------------------------------------
# the property: --set over every key, with random values of every type


def all_keys() -> list[str]:
    """Every key of the core sections and of the built-in models' own sections."""
    keys = []
    builtin = {
        t: cls
        for t, (fam, name, cls) in model_tables().items()
        if registry.get(fam, name).source.get("builtin")
    }
    tables = {**CORE, **SUBSECTIONS, **builtin}
    for table, cls in tables.items():
        if table == "plugins":
            continue
        for f in dataclasses.fields(cls):
            if f.init and f.metadata.get("kind") != "section":
                keys.append(f"{table}.{f.name}")
    return sorted(keys)


def toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml(x)}" for k, x in v.items()) + "}"
    return v  # a bare word: --set takes what does not parse as TOML as a string


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([0, 1, -1, 5e-324, 1e-300, 1e308, 2**63, 0.5, 1e30]),
)
pieces = st.fixed_dictionaries(
    {"until": numbers}, optional={"value": numbers, "rate": numbers, "start": numbers}
)
# values a key is likely to accept, so that accepted runs are drawn often too
plausible = st.one_of(
    st.sampled_from([0.0, 0.001, 0.01, 0.1, 0.5, 1, 2, 3, 10, 50, 100, 1000]),
    st.sampled_from(["pd", "rsmc", "none", "hover", "circle", "projected", "numerical", "sgn"]),
    st.lists(st.sampled_from([0.0, 0.1, 1.0, 2.0]), min_size=3, max_size=3),
)
values = st.one_of(
    plausible,
    numbers,
    st.booleans(),
    st.text(max_size=12),
    st.lists(numbers, max_size=7),
    st.lists(st.lists(numbers, max_size=4), max_size=3),
    st.lists(pieces, min_size=1, max_size=3),
    st.dictionaries(st.sampled_from(["until", "value", "x", "normal"]), numbers, max_size=3),
)


@pytest.fixture(scope="module")
def where(tmp_path_factory):
    return tmp_path_factory.mktemp("prop")


@settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(key=st.sampled_from(all_keys()), value=values)
def test_every_key_any_value_runs_or_is_refused_cleanly(key, value, where, capsys):
    out = Path(where) / "out"
    setting = f"{key}={toml(value)}"
    # --max-memory bounds the log, and with it the flight's length: a long accepted flight
    # is refused as too large, not flown for minutes
    args = ["run", "hover", "--set", "simulation.duration=0.02", "--set", setting]
    code = main([*args, "--max-memory", "8M", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    event(f"exit {code}")
    assert code in (0, 2, 3), (setting, err)
    assert "Traceback" not in err
    if code == 2:
        assert err.startswith("quadwind: error: ") and err.count("\n") == 1, (setting, err)
        assert not out.exists(), setting
    assert not [p for p in Path(where).iterdir() if p.name.startswith(".out.")], setting
    if out.exists():
        shutil.rmtree(out)


EVENT_FIELDS = {
    "gusts": ["start", "duration", "length", "airspeed", "amplitude", "direction", "shape"],
    "faults": ["rotor", "time", "kind", "effectiveness"],
}


@settings(
    max_examples=120,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data(), name=st.sampled_from(sorted(EVENT_FIELDS)))
def test_events_with_any_values_run_or_are_refused_cleanly(data, name, where, capsys):
    fields = EVENT_FIELDS[name]
    events = data.draw(
        st.lists(st.dictionaries(st.sampled_from(fields), values, max_size=len(fields)), max_size=3)
    )
    out = Path(where) / "out"
    setting = f"{name}={toml(events)}"
    args = ["run", "hover", "--set", "simulation.duration=0.02", "--set", setting]
    code = main([*args, "--max-memory", "8M", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert code in (0, 2, 3), (setting, err)
    if code == 2:
        assert err.startswith("quadwind: error: ") and err.count("\n") == 1, (setting, err)
        assert not out.exists(), setting
    if out.exists():
        shutil.rmtree(out)


# --------------------------------------------------------------------------------------
# docs/config.md lists each key's allowed range


def test_docs_config_lists_every_key_with_its_range():
    from quadwind.config.ranges import RANGES, describe
    from quadwind.report import config_doc

    page = (Path(__file__).resolve().parents[1] / "docs" / "config.md").read_text()
    block = page[page.index(config_doc.BEGIN) : page.index(config_doc.END) + len(config_doc.END)]
    # rendered in a fresh interpreter: plug-ins loaded by other tests add models here
    fresh = subprocess.run(
        [sys.executable, "-m", "quadwind.report.config_doc"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert block + "\n" == fresh, (
        "docs/config.md is stale: python -m quadwind.report.config_doc docs/config.md"
    )
    for key in all_keys():
        table, _, name = key.rpartition(".")
        assert f"#### [{table}]" in block and f"| `{name}` |" in block, key
    ints = ("scenario.version", "simulation.seed", "simulation.log_every")
    for key in RANGES:  # a range for a key that does not exist would check nothing
        assert key in all_keys(), key
        table, _, name = key.rpartition(".")
        rows = block.split(f"#### [{table}]\n", 1)[1].split("####", 1)[0].splitlines()
        text = describe(key, "int" if key in ints else "float")
        assert any(r.startswith(f"| `{name}` |") and text in r for r in rows), key
