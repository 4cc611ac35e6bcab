"""``sweep``: a ``--scheduler`` that is no Dask scheduler, and a study naming plug-ins.

A listener that is not a Dask scheduler (an HTTP server, a port that never answers) is one
line, exit 2, within the handshake timeout, before anything is written; a study file's
``[plugins]`` table is accepted under ``--allow-plugins``, as a scenario's is by ``run``.
"""

from __future__ import annotations

import http.server
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

STUDY = """
[study]
name = "tiny"
base = "hover"
seeds = 1

[study.set]
"simulation.duration" = 0.05

[grid]
"wind.speed" = [0.0]
"""


def _sweep(tmp_path, scheduler, timeout="2"):
    """``quadwind sweep`` of a one-point study on ``scheduler``, in a child with a deadline."""
    study = tmp_path / "tiny.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    env = {**os.environ, "QUADWIND_SCHEDULER_TIMEOUT": timeout}
    cmd = [sys.executable, "-m", "quadwind", "sweep", str(study), "--scheduler", scheduler]
    t0 = time.monotonic()
    try:
        p = subprocess.run(
            [*cmd, "--out", str(out), "--no-progress"],
            capture_output=True,
            text=True,
            env=env,
            timeout=90,
            check=False,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"quadwind sweep --scheduler {scheduler} did not end in 90 s")
    assert not out.exists()
    return p, time.monotonic() - t0


def test_a_scheduler_address_of_an_http_server_is_not_a_dask_scheduler(tmp_path):
    # Dask read 'HTTP/1.1 400' as a message length and tried to allocate 3 EiB: the user
    # was told "out of memory; make the plan smaller"
    server = http.server.HTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        addr = f"tcp://127.0.0.1:{server.server_address[1]}"
        p, _ = _sweep(tmp_path, addr)
    finally:
        server.shutdown()
        server.server_close()
    err = p.stderr.strip()
    assert p.returncode == 2, err
    assert err.count("\n") == 0 and f"--scheduler {addr}: not a Dask scheduler" in err, err
    assert "out of memory" not in err


def test_a_scheduler_address_that_never_answers_times_out_in_one_line(tmp_path):
    # a listener that accepts and says nothing: no output after 180 s
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        addr = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        p, took = _sweep(tmp_path, addr, timeout="2")
    err = p.stderr.strip()
    assert p.returncode == 2, err
    assert err.count("\n") == 0 and "not a Dask scheduler" in err, err
    assert "no answer to Dask's handshake in 2 s" in err and "QUADWIND_SCHEDULER_TIMEOUT" in err
    assert took < 60, took


def test_the_scheduler_timeout_variable_is_checked(tmp_path):
    p, _ = _sweep(tmp_path, "tcp://127.0.0.1:9", timeout="soon")
    err = p.stderr.strip()
    assert p.returncode == 2 and err.count("\n") == 0, err
    assert "QUADWIND_SCHEDULER_TIMEOUT=soon: allowed: seconds" in err, err


def test_the_default_scheduler_timeout_is_the_documented_20_s(monkeypatch):
    from pathlib import Path

    from quadwind.runs.sweep.cluster import scheduler_timeout

    monkeypatch.delenv("QUADWIND_SCHEDULER_TIMEOUT", raising=False)
    assert scheduler_timeout() == 20.0
    page = (Path(__file__).resolve().parents[1] / "docs" / "sweeps.md").read_text()
    assert "QUADWIND_SCHEDULER_TIMEOUT" in page and "20 s" in page


# --------------------------------------------------------------------------------------
# a study's [plugins]

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "plugins"
PLUGIN_STUDY = """
[plugins]
files = ["plug/spiral.py"]

[study]
name = "helix"
base = "calm"
seeds = 1

[study.set]
"simulation.duration" = 0.05
"trajectory.kind" = "spiral"

[grid]
"spiral.climb" = [0.1, 0.25]
"""


def _plugin_study(tmp_path) -> Path:
    (tmp_path / "plug").mkdir()
    shutil.copy(EXAMPLES / "spiral.py", tmp_path / "plug" / "spiral.py")
    study = tmp_path / "helix.toml"
    study.write_text(PLUGIN_STUDY)
    return study


def test_a_study_naming_plugins_loads_them_under_allow_plugins(tmp_path):
    # sweep --help says a study may name [plugins]; the study was refused as 'unknown table'
    from quadwind.runs.sweep import load_study

    study = load_study(str(_plugin_study(tmp_path)), allow_plugins=True)
    assert [p.config.models["spiral"].climb for p in study.points] == [0.1, 0.25]
    plugin = str((tmp_path / "plug" / "spiral.py").resolve())
    assert all(p.config.plugins.files == (plugin,) for p in study.points)


def test_a_study_naming_plugins_is_refused_without_allow_plugins(tmp_path, capsys):
    from quadwind.cli import main

    study = _plugin_study(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "helix.toml: names plug-in files" in err, err
    assert "spiral.py" in err and "--allow-plugins" in err, err
    assert not out.exists()


def test_sweep_help_says_what_a_study_may_name():
    from quadwind.runs.sweep.study import TOP_TABLES

    p = subprocess.run(
        [sys.executable, "-m", "quadwind", "sweep", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "study names in [plugins]" in " ".join(p.stdout.split())
    assert "plugins" in TOP_TABLES


def test_a_grid_point_whose_replay_is_no_file_is_refused_before_the_sweep(tmp_path, capsys):
    # each chunk failed in a worker with its traceback on stderr, exit 1
    from quadwind.cli import main

    study = tmp_path / "replay.toml"
    study.write_text(
        STUDY.replace('"wind.speed" = [0.0]', '"wind.replay" = ["/dev/zero"]').replace(
            "[study.set]\n", '[study.set]\n"wind.enabled" = true\n'
        )
    )
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--workers", "1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "grid point {'wind.replay': '/dev/zero'}" in err, err
    assert "is not a regular file" in err and not out.exists()


SINE_STUDY = """
[plugins]
files = ["sine_wind.py"]

[study]
name = "gusts"
base = "hover"
seeds = 1

[study.set]
"simulation.duration" = 0.05

[grid]
"wind.model" = ["sine-wind"]
"wind.enabled" = [true]
"sine-wind.speed" = [8.0, 9.0]
"""


def test_a_grid_may_sweep_a_key_of_a_plugin_model_the_base_does_not_select(tmp_path):
    # the base flies the built-in wind, so its config kept no [sine-wind]: checking each
    # grid value against it was an internal error (KeyError: 'sine-wind')
    from quadwind.runs.sweep import load_study

    shutil.copy(EXAMPLES / "sine_wind.py", tmp_path / "sine_wind.py")
    (tmp_path / "gusts.toml").write_text(SINE_STUDY)
    study = load_study(str(tmp_path / "gusts.toml"), allow_plugins=True)
    assert [p.config.models["sine-wind"].speed for p in study.points] == [8.0, 9.0]
    assert all(p.config.wind.model == "sine-wind" for p in study.points)


def test_with_values_sets_and_selects_a_plugin_model_the_config_does_not_keep():
    from quadwind import config as config_mod
    from quadwind.plugins import load_files

    load_files([str(EXAMPLES / "sine_wind.py")])
    base = config_mod.load("hover")
    assert "sine-wind" not in base.models
    got = config_mod.with_values(base, {"sine-wind.speed": 9.0})
    assert got.models["sine-wind"].speed == 9.0
    assert got.models["sine-wind"].amplitude == 2.0  # the section's default
    chosen = config_mod.with_values(base, {"wind.model": "sine-wind"})
    want = config_mod.load("hover", ["wind.model=sine-wind"])
    assert chosen.models.keys() == want.models.keys()
    assert chosen.to_dict() == want.to_dict()


def test_editing_a_studys_plugin_code_makes_it_another_study(tmp_path):
    # the sweep reused the chunks flown with the old code: "1 already done, 0 computed"
    plugin = tmp_path / "sine_wind.py"
    text = (EXAMPLES / "sine_wind.py").read_text()
    plugin.write_text(text)
    (tmp_path / "gusts.toml").write_text(SINE_STUDY)

    def study_hash():  # in a new process, as each sweep command is: one plug-in a name
        code = (
            "import sys; from quadwind.runs.sweep import load_study; "
            "print(load_study(sys.argv[1], allow_plugins=True).hash)"
        )
        cmd = [sys.executable, "-c", code, str(tmp_path / "gusts.toml")]
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()

    first = study_hash()
    plugin.write_text(text.replace("# cos gamma", "# the cosine of gamma"))
    assert study_hash() == first  # a comment is no change of the code
    flown = "return (p.W + p.A * math.sin(2.0 * math.pi * p.f * t),)"
    assert flown in text
    plugin.write_text(text.replace(flown, flown.replace("(p.W", "(10.0 * p.W")))
    assert study_hash() != first


def test_a_study_of_builtin_models_hashes_no_plugin_code(tmp_path):
    from quadwind.runs.sweep import load_study

    (tmp_path / "tiny.toml").write_text(STUDY)
    assert "plugins" not in load_study(str(tmp_path / "tiny.toml")).canonical


def test_a_study_moved_with_its_plugin_keeps_its_hash(tmp_path):
    def study_hash(folder):
        folder.mkdir()
        shutil.copy(EXAMPLES / "sine_wind.py", folder / "sine_wind.py")
        (folder / "gusts.toml").write_text(SINE_STUDY)
        code = (
            "import sys; from quadwind.runs.sweep import load_study; "
            "print(load_study(sys.argv[1], allow_plugins=True).hash)"
        )
        cmd = [sys.executable, "-c", code, str(folder / "gusts.toml")]
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()

    assert study_hash(tmp_path / "here") == study_hash(tmp_path / "there")
