"""Discrete gusts, measured-wind replay and long schedules: the wind beyond the paper's.

Each is checked against its formula; the replay of a constant file against the power law it
must equal bit for bit; bad files against one-line errors.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import quadwind
from quadwind.cli import main
from quadwind.runs.wind import wind_columns, wind_record

CALM_POINT = ["turbulence.enabled=false", "wind.speed=0", "wind.alpha=0", "simulation.duration=10"]


def _record(sets):
    cfg = quadwind.load("paper-s1", CALM_POINT + sets)
    d = wind_record(cfg, 5.0)
    return {c[0]: d[:, j] for j, c in enumerate(wind_columns(cfg))}


def test_a_rise_and_hold_gust_is_the_1_cosine_then_its_amplitude():
    g = "gusts=[{start = 2.0, duration = 1.5, amplitude = 4.0, direction = [0, 3, 4]}]"
    d = _record([g])
    t = d["t"]
    tau = t - 2.0
    v = np.where(tau <= 0, 0.0, np.where(tau < 1.5, 2.0 * (1 - np.cos(np.pi * tau / 1.5)), 4.0))
    np.testing.assert_allclose(d["gust_y"], 0.6 * v, atol=1e-12)  # direction normalised
    np.testing.assert_allclose(d["gust_z"], 0.8 * v, atol=1e-12)
    np.testing.assert_array_equal(d["gust_x"], 0.0)
    np.testing.assert_allclose(d["w"], d["gust_z"], atol=1e-12)  # no mean wind, no turbulence
    # wind.enabled is the mean wind's and the turbulence's switch: a gust flies without it
    off = quadwind.load("hover", [g, "simulation.duration=10"])
    assert not off.wind.enabled
    calm = wind_record(off, 5.0)
    np.testing.assert_array_equal(calm[:, [c[0] for c in wind_columns(off)].index("w")], d["w"])


def test_a_full_gust_goes_back_to_zero_and_gusts_add_up():
    gs = (
        "gusts=[{start = 1.0, length = 30.0, airspeed = 10.0, amplitude = 3.0, shape = 'full'},"
        " {start = 5.0, duration = 1.0, amplitude = -1.0}]"
    )
    d = _record([gs])
    t = d["t"]
    tau = t - 1.0
    full = np.where((tau > 0) & (tau < 6.0), 1.5 * (1 - np.cos(np.pi * tau / 3.0)), 0.0)
    tau2 = t - 5.0
    rise = np.where(tau2 <= 0, 0.0, np.where(tau2 < 1.0, -0.5 * (1 - np.cos(np.pi * tau2)), -1.0))
    np.testing.assert_allclose(d["gust_x"], full + rise, atol=1e-12)
    assert d["gust_x"][t.searchsorted(4.0)] == pytest.approx(1.5 * (1 - math.cos(math.pi)))


def test_a_gust_pushes_the_flight_and_is_logged():
    sets = ["simulation.duration=6", "turbulence.enabled=false"]
    g = ["gusts=[{start = 2.0, duration = 1.0, amplitude = 8.0, direction = [0, 1, 0]}]"]
    a = quadwind.simulate(quadwind.load("paper-s1", sets))
    b = quadwind.simulate(quadwind.load("paper-s1", sets + g))
    k = int(2.0 / 0.001)
    np.testing.assert_array_equal(a.data[: k + 1, :-3], b.data[: k + 1, : a.data.shape[1]][:, :-3])
    assert np.abs(b.position[-1] - a.position[-1]).max() > 0.05
    assert b["gust_y"][-1] == 8.0


def _write_csv(path, rows, header="t,u,v,w", units=None):
    lines = [header] + ([units] if units else []) + [",".join(map(str, r)) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


REPLAY_BASE = ["turbulence.enabled=false", "simulation.duration=20"]


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_constant_replay_flies_bit_for_bit_like_the_power_law(tmp_path, fmt):
    if fmt == "csv":
        f = _write_csv(tmp_path / "const.csv", [(0, 5, 0, 0), (7.5, 5, 0, 0), (100, 5, 0, 0)])
    else:
        f = tmp_path / "const.parquet"
        pq.write_table(
            pa.table({"t": [0.0, 100.0], "u": [5.0, 5.0], "v": [0.0, 0.0], "w": [0.0, 0.0]}), f
        )
    a = quadwind.simulate(
        quadwind.load(
            "paper-s1", REPLAY_BASE + ["wind.speed=5", "wind.alpha=0", "wind.direction_deg=0"]
        )
    )
    b = quadwind.simulate(quadwind.load("paper-s1", REPLAY_BASE + [f"wind.replay={f}"]))
    assert b.config.selected("wind").name == "replay"
    assert a.columns == b.columns
    assert a.data.tobytes() == b.data.tobytes()
    assert np.abs(a["rel_u"]).max() > 1.0  # the wind really acts


def test_csv_and_parquet_replays_share_one_kernel_signature(tmp_path):
    # numba compiles a kernel per argument type, and a read-only array (Arrow's zero-copy
    # view) is a type of its own: a Parquet replay once compiled beside a CSV one
    import numba

    from quadwind import sim

    c = _write_csv(tmp_path / "w.csv", [(0, 5, 0, 0), (100, 5, 0, 0)])
    p = tmp_path / "w.parquet"
    pq.write_table(pa.table({"t": [0.0, 100.0], "u": [5.0] * 2, "v": [0.0] * 2, "w": [0.0] * 2}), p)
    wp = [sim.kernel_args(quadwind.load("paper-s1", [f"wind.replay={f}"])).wp for f in (c, p)]
    assert numba.typeof(wp[0]) == numba.typeof(wp[1])


def test_replay_interpolates_and_follows_its_after_end_mode(tmp_path):
    f = _write_csv(
        tmp_path / "w.csv", [(0, 0, 1, 0), (2, 4, 1, 0), (4, 0, 1, 2)], units="s,m/s,m/s,m/s"
    )
    base = [f"wind.replay={f}", "turbulence.enabled=false"]
    for mode, tail in (("hold", (0.0, 1.0, 2.0)), ("wrap", None)):
        cfg = quadwind.load(
            "paper-s1", [*base, "simulation.duration=6", f"wind.replay_after_end={mode}"]
        )
        d = {c[0]: col for c, col in zip(wind_columns(cfg), wind_record(cfg, 5.0).T, strict=True)}
        t = d["t"]
        inside = t <= 4.0
        u_want = np.interp(t[inside], [0, 2, 4], [0, 4, 0])
        np.testing.assert_allclose(d["u"][inside], u_want, atol=1e-12)
        np.testing.assert_allclose(
            d["w"][inside], np.interp(t[inside], [0, 2, 4], [0, 0, 2]), atol=1e-12
        )
        if tail is not None:
            np.testing.assert_allclose(d["u"][~inside], tail[0], atol=0)
            np.testing.assert_allclose(d["w"][~inside], tail[2], atol=0)
        else:
            tw = np.mod(t[~inside], 4.0)
            np.testing.assert_allclose(
                d["u"][~inside], np.interp(tw, [0, 2, 4], [0, 4, 0]), atol=1e-9
            )


def test_replay_speed_and_direction_form_and_height_scaling(tmp_path):
    f = _write_csv(tmp_path / "sd.csv", [(0, 6, 30), (100, 6, 30)], header="t,speed,direction_deg")
    cfg = quadwind.load(
        "paper-s1",
        [f"wind.replay={f}", "wind.replay_height=10", "wind.alpha=0.2", "turbulence.enabled=false"],
    )
    d = {c[0]: col for c, col in zip(wind_columns(cfg), wind_record(cfg, 2.5).T, strict=True)}
    k = (2.5 / 10.0) ** 0.2  # the power law from the measurement's height (Eq. 41)
    np.testing.assert_allclose(d["u"], 6 * k * math.cos(math.radians(30)), rtol=1e-12)
    np.testing.assert_allclose(d["v"], 6 * k * math.sin(math.radians(30)), rtol=1e-12)
    np.testing.assert_allclose(d["wind_dir"], math.radians(30), rtol=1e-12)


@pytest.mark.parametrize(
    "rows, header, units, message",
    [
        ([(0, 1, 0), (1, 1, 0)], "t,u,v", None, "needs columns"),
        ([(0, 1, 0, 0), (1, 1, 0, 0), (1, 2, 0, 0)], "t,u,v,w", None, "row 4"),
        ([(0, 1, 0, 0), (2, 1, 0, 0), (1, 2, 0, 0)], "t,u,v,w", None, "does not increase"),
        ([(0, 1, 0, 0), (1, "nan", 0, 0)], "t,u,v,w", None, "row 3: u is not finite"),
        ([(0, 1, 0, 0), (1, 1, 0, 0)], "t,u,v,w", "s,km/h,m/s,m/s", "km/h"),
        ([(0.5, 1, 0, 0), (100, 1, 0, 0)], "t,u,v,w", None, "after the start"),
        ([(0, 1, 0, 0), (5, 1, 0, 0)], "t,u,v,w", None, "ends at t = 5"),
    ],
)
def test_a_bad_replay_file_is_one_line_naming_it(tmp_path, capsys, rows, header, units, message):
    f = _write_csv(tmp_path / "bad.csv", rows, header=header, units=units)
    out = tmp_path / "out"
    assert main(["run", "paper-s1", "--set", f"wind.replay={f}", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.csv" in err and message in err, err
    assert not out.exists()


def _pq(**cols):
    return lambda f: pq.write_table(pa.table(cols), f)


GOOD = b"0,5,0,0\n100,5,0,0\n"


@pytest.mark.parametrize(
    "name, data, message",
    [
        # a duplicated column was read as its last copy
        ("dup.csv", b"t,u,v,w,u\n0,5,0,0,1\n100,5,0,0,1\n", "column 'u' appears twice"),
        # both forms: u, v, w was taken, speed, direction_deg ignored
        ("both.csv", b"t,u,v,w,speed,direction_deg\n0,5,0,0,1,90\n100,5,0,0,1,90\n", "both"),
        # a negative speed flew as the opposite direction
        ("neg.csv", b"t,speed,direction_deg\n0,5,0\n100,-5,0\n", "row 3: speed = -5 m/s"),
        # a field past the header's was dropped (e.g. a decimal comma splitting a number)
        ("extra.csv", b"t,u,v,w\n0,5,0,0\n100,5,0,0,5\n", "row 3: 5 fields, but the header has 4"),
        # the rows were counted without the blank lines: the error named line 4
        ("blank.csv", b"t,u,v,w\n\n0,5,0,0\n\n100,5,0,0\n5,1,1,1\n", "row 6: t = 5 s does not"),
        # a units row in units it did not know was 'not a number' in column t
        ("ms.csv", b"t,u,v,w\nms,m/s,m/s,m/s\n" + GOOD, "row 2: column 't' is in 'ms'"),
        ("rad.csv", b"t,speed,direction_deg\ns,m/s,rad\n0,5,0\n100,5,0\n", "is in 'rad'"),
        # float() reads '1_00' as 100
        ("sep.csv", b"t,u,v,w\n0,5,0,0\n1_00,5,0,0\n", "row 3: column 't' is not a number"),
        ("latin1.csv", b"t,u,v,w\n0,5,0,0\n100,5,0,0 # caf\xe9\n", "0xe9 at offset 31, line 3"),
        ("semi.csv", b"t;u;v;w\n0;5;0;0\n100;5;0;0\n", "no column 't'; the columns are t;u;v;w"),
        # numpy.savetxt's header: skipped as a comment, the first sample read as the header
        ("np.csv", b"# t,u,v,w\n0,5,0,0\n100,5,0,0\n", "row 2: numbers where the header"),
        ("adir.csv", None, "is a directory"),
        # a timestamp or duration became its count of ms, a bool 1.0, a string a number
        (
            "ts.parquet",
            _pq(t=pa.array([0, 100], pa.timestamp("s")), u=[5.0] * 2, v=[0.0] * 2, w=[0.0] * 2),
            "column 't' is of type timestamp",
        ),
        (
            "dur.parquet",
            _pq(t=pa.array([0, 100], pa.duration("s")), u=[5.0] * 2, v=[0.0] * 2, w=[0.0] * 2),
            "of type duration",
        ),
        (
            "bool.parquet",
            _pq(t=[0.0, 100.0], u=[True] * 2, v=[0.0] * 2, w=[0.0] * 2),
            "column 'u' is of type bool",
        ),
        (
            "str.parquet",
            _pq(t=[0.0, 100.0], u=["5"] * 2, v=[0.0] * 2, w=[0.0] * 2),
            "column 'u' is of type string",
        ),
        # a list column was a ValueError traceback (exit 1)
        (
            "list.parquet",
            _pq(t=[0.0, 100.0], u=[5.0] * 2, v=[0.0] * 2, w=[[1.0], [2.0]]),
            "column 'w' is of type list",
        ),
    ],
)
def test_an_odd_replay_file_is_refused_in_one_line(tmp_path, capsys, name, data, message):
    f = tmp_path / name
    if data is None:
        f.mkdir()
    elif callable(data):
        data(f)
    else:
        f.write_bytes(data)
    out = tmp_path / "out"
    assert main(["run", "paper-s1", "--set", f"wind.replay={f}", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and name in err and message in err, err
    assert not out.exists()


def test_a_bom_crlf_and_a_parquet_by_its_bytes_read_like_the_plain_file(tmp_path):
    from quadwind.models.wind.replay import read_replay

    plain = _write_csv(tmp_path / "w.csv", [(0, 5, 1, 0), (100, 6, 0, 2)])
    want = [a.tolist() for a in read_replay(plain)]
    # Excel's "CSV UTF-8" starts with a byte-order mark: it was part of the name 't'
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes().replace(b"\n", b"\r\n"))
    # a Parquet file named .PARQUET (or not .parquet at all) was read as CSV: 'not UTF-8'
    table = pa.table({"t": [0.0, 100.0], "u": [5.0, 6.0], "v": [1.0, 0.0], "w": [0.0, 2.0]})
    for f in (tmp_path / "w.PARQUET", tmp_path / "w.dat"):
        pq.write_table(table, f)
    for f in (bom, tmp_path / "w.PARQUET", tmp_path / "w.dat"):
        assert [a.tolist() for a in read_replay(f)] == want, f


def test_comments_and_the_columns_the_wind_is_not_read_from_are_skipped(tmp_path):
    # a logger's preamble and its time stamps: 'no column t; the columns are # mast A' and
    # "column 'stamp' is not a number", where only t, u, v, w are read
    from quadwind.models.wind.replay import memory_needed, read_replay

    plain = _write_csv(tmp_path / "w.csv", [(0, 5, 1, 0), (100, 6, 0, 2)])
    want = [a.tolist() for a in read_replay(plain)]
    logger = tmp_path / "logger.csv"
    logger.write_text(
        "# mast A, 10 m\n#logger 2.1\nstamp,t,u,v,w,site\n"
        "iso,s,m/s,m/s,m/s,\n"
        "2026-01-01T00:00:00,0,5,1,0,A\n# a gap\n2026-01-01T00:01:40,100,6,0,2,A\n"
    )
    pq.write_table(
        pa.table(
            {
                "t": [0.0, 100.0],
                "stamp": pa.array([0, 100], pa.timestamp("s")),
                "u": [5.0, 6.0],
                "v": [1.0, 0.0],
                "w": [0.0, 2.0],
                "site": ["A", "A"],
                "x": [[1], [2]],
            }
        ),
        tmp_path / "logger.parquet",
    )
    for f in (logger, tmp_path / "logger.parquet"):
        assert [a.tolist() for a in read_replay(f)] == want, f
    assert memory_needed(logger)[2] == 6  # the header's columns, not the comment's
    # a column the wind is read from still holds numbers only
    logger.write_text("# mast A\nt,u,v,w\n0,5,1,0\n100,6,0,x\n")
    with pytest.raises(quadwind.ConfigError, match="row 4: column 'w' is not a number"):
        read_replay(logger)


def test_a_replay_file_is_read_once_until_it_changes(tmp_path, monkeypatch):
    # a batch with dispersions builds every run's wind: it re-read (and re-checked) the file
    from quadwind.models.wind import replay

    f = _write_csv(tmp_path / "w.csv", [(0, 5, 1, 0), (100, 6, 0, 2)])
    reads = []
    real = replay._rows_csv
    monkeypatch.setattr(replay, "_rows_csv", lambda path: reads.append(path) or real(path))
    replay._read.cache_clear()
    first = replay.read_replay(f)
    assert [a.tolist() for a in replay.read_replay(str(f))] == [a.tolist() for a in first]
    assert len(reads) == 1
    _write_csv(f, [(0, 7, 1, 0), (100, 6, 0, 2), (200, 6, 0, 2)])  # a new size and time
    assert replay.read_replay(f)[1].tolist() == [7.0, 6.0, 6.0] and len(reads) == 2
    # each call has arrays of its own: one run (or a plug-in) writing into its wind does
    # not change the next run's
    u = replay.read_replay(f)[1]
    u[:] = 99.0
    assert replay.read_replay(f)[1].tolist() == [7.0, 6.0, 6.0] and len(reads) == 2


def test_a_replay_file_under_the_power_law_is_refused_before_the_flight(tmp_path, capsys):
    # it was not flown, and the run's hash then read it: a missing file was an internal
    # error (exit 1) after the flight
    out = tmp_path / "out"
    for f in (_write_csv(tmp_path / "w.csv", [(0, 5, 0, 0), (100, 5, 0, 0)]), tmp_path / "no.csv"):
        sets = ["wind.model=power-law", f"wind.replay={f}", "simulation.duration=0.5"]
        argv = ["run", "paper-s1", "--out", str(out)]
        assert main([*argv, *(a for s in sets for a in ("--set", s))]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f.name in err and "does not read it" in err, err
        assert not out.exists()


def test_a_replay_file_with_the_wind_off_is_refused_before_the_flight(tmp_path, capsys):
    # wind.enabled is false by default: a [wind] table naming only the file flew calm air
    out = tmp_path / "out"
    f = _write_csv(tmp_path / "w.csv", [(0, 5, 0, 0), (100, 5, 0, 0)])
    argv = ["run", "hover", "--out", str(out), "--set", f"wind.replay={f}"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f.name in err and "wind.enabled = false" in err, err
    assert not out.exists()
    assert quadwind.load("hover", [f"wind.replay={f}", "wind.enabled=true"]).wind.enabled


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_replay_file_too_large_for_memory_is_refused_before_it_is_read(tmp_path, capsys, fmt):
    # it was read whole (the CSV as text, then lists of strings: ~15x its size) whatever the
    # memory; now its samples are estimated first (a CSV's from its size, at most one a
    # minimal row) and checked like the flight log
    t = np.arange(20000) * 0.01
    f = tmp_path / f"big.{fmt}"
    if fmt == "csv":
        _write_csv(f, [(x, 5, 0, 0) for x in t])
    else:
        pq.write_table(pa.table({"t": t, "u": t * 0 + 5, "v": t * 0, "w": t * 0}), f)
    out = tmp_path / "out"
    args = ["run", "paper-s1", "--set", f"wind.replay={f}", "--max-memory", "100K"]
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "big." in err and "reading it needs about" in err, err
    # the CSV: its bytes after the 8-byte header, 8 bytes a shortest row of 4 columns
    samples = f"up to {(f.stat().st_size - 8) // 8:,}" if fmt == "csv" else "up to 20,000"
    assert f"{samples} samples x 4 columns" in err and "--max-memory" in err, err
    assert not out.exists()


def test_a_schedule_longer_than_16_pieces(tmp_path):
    pieces = ", ".join(f"{{until = {i + 1}.0, value = {i % 5}.0}}" for i in range(40))
    cfg = quadwind.load(
        "paper-s1",
        [
            f"wind.speed=[{pieces}, {{until = inf, value = 1.0}}]",
            "wind.alpha=0",
            "simulation.duration=45",
        ],
    )
    d = {c[0]: col for c, col in zip(wind_columns(cfg), wind_record(cfg, 5.0).T, strict=True)}
    t = d["t"]
    want = np.where(t < 40, np.floor(t) % 5, 1.0)
    np.testing.assert_allclose(d["wind_speed"], want, rtol=1e-15, atol=0)  # hypot of the E parts
