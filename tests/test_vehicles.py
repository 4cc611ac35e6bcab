"""The vehicle library: presets, n-rotor geometry and allocation, rotor drag, motor faults.

Hover speeds against ``sqrt(m g / (n kT))``; the steady tilt in a constant wind against the
force balance of each drag law, solved here independently of the simulator; the hexarotor's
pseudo-inverse allocation against its defining properties; faults against what they must do
to the thrust.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from ctrl_util import HOVER

import quadwind
from quadwind.config.presets import preset_names
from quadwind.kernels.rotors import allocation_matrix, rotor_wrench
from quadwind.sim import build_vehicle

G, RHO = 9.81, 1.225
PRESETS = ("paper", "crazyflie", "hummingbird", "hexarotor")


def test_the_shipped_vehicles_are_the_docs_table():
    # docs/vehicles.md's table: rotor count, mass, hover speed and thrust-to-weight per preset
    page = (Path(__file__).resolve().parents[1] / "docs" / "vehicles.md").read_text()
    rows = {}
    for line in page.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 7 and cells[0].startswith("`") and cells[2].isdigit():
            rows[cells[0].split("`")[1]] = cells
    assert set(rows) == set(preset_names()) and set(PRESETS) <= set(rows)
    for name, (_, _, n, m, hover, tw, _) in rows.items():
        cfg = quadwind.load("hover", [f"vehicle.preset={name}"])
        veh = build_vehicle(cfg)
        assert len(veh.spin) == int(n), name
        assert cfg.vehicle.mass == pytest.approx(float(m)), name
        om = math.sqrt(veh.m * veh.g / (len(veh.spin) * veh.kT))
        assert om == pytest.approx(float(hover), rel=5e-3), name
        if tw[0].isdigit():
            ratio = len(veh.spin) * veh.kT * veh.max_rotor_speed**2 / (veh.m * veh.g)
            assert ratio == pytest.approx(float(tw), rel=5e-3), name
        else:
            assert math.isinf(veh.max_rotor_speed), name


@pytest.mark.parametrize("preset", PRESETS)
def test_hover_at_sqrt_mg_over_n_kT(preset):
    cfg = quadwind.load("hover", [f"vehicle.preset={preset}", "simulation.duration=2"])
    res = quadwind.simulate(cfg)
    v = cfg.vehicle
    n = res.n_rotors
    assert n == (6 if preset == "hexarotor" else 4)
    hover = math.sqrt(v.mass * G / (n * v.kT))
    np.testing.assert_allclose(res.rotor_speeds, hover, rtol=1e-14)
    assert np.linalg.norm(res.position - res.position[0], axis=1).max() < 1e-9
    assert np.abs(res.rates).max() < 1e-9


def test_explicit_keys_win_over_the_preset():
    cfg = quadwind.load("hover", ["vehicle.preset=crazyflie", "vehicle.mass=0.03"])
    assert cfg.vehicle.mass == 0.03 and cfg.vehicle.kT == 2.22e-8
    assert cfg.aero.rotor_kd == 1.02506e-6 and cfg.aero.C_D == 0.0
    assert cfg.section("ring").arm == 0.046


def test_hexarotor_pseudo_inverse_allocation():
    veh = build_vehicle(quadwind.load("hover", ["vehicle.preset=hexarotor"]))
    A = allocation_matrix(veh.s, veh.spin, veh.kT, veh.kR)
    P = np.asarray(veh.Ainv)
    assert A.shape == (4, 6) and P.shape == (6, 4)
    np.testing.assert_allclose(A @ P, np.eye(4), atol=1e-10)  # every wrench is produced
    null = np.linalg.svd(A)[2][4:]  # the 2-D null space: speeds that change no wrench
    assert null.shape == (2, 6)
    np.testing.assert_allclose(null @ P, 0.0, atol=1e-8)  # minimum norm: nothing of it added
    rng = np.random.default_rng(4)
    for _ in range(20):
        O2 = rng.uniform(1e5, 6e5, 6)
        f, m = rotor_wrench(O2, veh.s, veh.spin, veh.kT, veh.kR)
        np.testing.assert_allclose([f[2], *m], A @ O2, rtol=1e-12, atol=1e-9)


def _hover_in_wind(preset, U=5.0, duration=60.0):
    sets = [
        f"vehicle.preset={preset}",
        "controller.kind=rsmc",
        *HOVER[1:],  # the hover point on the circle kernel the RSMC's other tests compile
        "wind.enabled=true",
        f"wind.speed={U}",
        "wind.alpha=0",
        "turbulence.enabled=false",
        "aero.scale=1",
        f"simulation.duration={duration}",
        "simulation.log_every=100",
        "initial.position=[0, 0, 5]",
    ]
    cfg = quadwind.load("hover", sets)
    res = quadwind.simulate(cfg)
    assert res.status.ok
    assert np.abs(res.velocity[-1]).max() < 1e-3  # at rest: the relative wind is the wind
    q = res.quaternion[-1]
    tilt = math.acos(1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2))
    return cfg, res, tilt


def test_steady_tilt_under_body_drag():
    # f_a = 1/2 rho C_D |W| W; hovering still in a wind U the tilt balances it exactly
    cfg, res, tilt = _hover_in_wind("paper")
    c = 0.5 * RHO * cfg.aero.C_D
    assert math.tan(tilt) == pytest.approx(c * 25.0 / (135.0 * G), rel=1e-6)
    # and the vehicle leans into the wind: body z tilted towards -x (the wind blows to +x)
    q = res.quaternion[-1]
    assert 2.0 * (q[1] * q[3] + q[0] * q[2]) < 0.0  # R[0, 2], the E x part of body z


def _rotor_drag_tilt(m, kT, kd, kz, n, U):
    """Solve tan(t) = kd U S / (m g), T = m g cos t + kz U S sin t, S = n sqrt(T / (n kT))."""
    T = m * G
    for _ in range(200):
        S = n * math.sqrt(T / (n * kT))
        t = math.atan(kd * U * S / (m * G))
        T = m * G * math.cos(t) + kz * U * S * math.sin(t)
    return t


@pytest.mark.parametrize("preset", ["crazyflie", pytest.param("hexarotor", marks=pytest.mark.slow)])
def test_steady_tilt_under_rotor_drag(preset):
    cfg, res, tilt = _hover_in_wind(preset)
    v, a = cfg.vehicle, cfg.aero
    want = _rotor_drag_tilt(v.mass, v.kT, a.rotor_kd, a.rotor_kz, res.n_rotors, 5.0)
    # the hexarotor's hubs sit 0.037 m above the centre of mass: its H-force pitches it and
    # the allocation redistributes the speeds, which moves sum(Omega) by ~1e-4 (relative)
    tol = 2e-4 if preset == "hexarotor" else 1e-5
    assert tilt == pytest.approx(want, rel=tol)
    assert math.degrees(tilt) > 4.0  # a real lean, not a trivially small one


def test_a_rotor_that_loses_half_its_effectiveness_loses_half_its_thrust():
    # open loop at hover: after rotor 1 drops to 50 % the thrust is (3 + 0.5) / 4 of the weight
    sets = [
        "simulation.duration=0.2",
        "faults=[{rotor = 1, time = 0.1, kind = 'loss', effectiveness = 0.5}]",
    ]
    res = quadwind.simulate(quadwind.load("hover", sets))
    k = int(round(0.1 / 0.001))
    az = np.diff(res["vz"]) / np.diff(res.t)
    assert np.abs(az[: k - 1]).max() < 1e-9  # hovering before
    assert az[k] == pytest.approx(G * (3.5 / 4.0 - 1.0), rel=1e-3)
    np.testing.assert_array_equal(res["eta_1"][:k], 1.0)
    np.testing.assert_array_equal(res["eta_1"][k:], 0.5)
    np.testing.assert_array_equal(res["eta_2"], 1.0)
    assert abs(res["p"][-1]) > 1e-3  # the thrust imbalance rolls it


def test_a_stuck_rotor_keeps_its_speed_whatever_is_commanded():
    sets = ["controller.kind=rsmc", "simulation.duration=3"]
    sets.append("faults=[{rotor = 3, time = 1.0, kind = 'stuck'}]")
    res = quadwind.simulate(quadwind.load("paper-s1", sets))
    k = int(round(1.0 / 0.001))
    w3 = res["rotor_3"]
    assert np.ptp(w3[:k]) > 1.0  # it was moving with the commands before
    np.testing.assert_array_equal(w3[k:], w3[k])
    np.testing.assert_array_equal(res["rotor_cmd_3"][k:], w3[k])
    assert np.ptp(res["rotor_1"][k:]) > 1.0  # the others still follow the controller


def test_a_stuck_rotor_with_a_lagging_motor_holds_its_actual_speed_not_the_new_command():
    # with an ideal motor (the paper's) speed and command are the same number, so only a
    # motor with a time constant tells "the speed it had" from "the command it was given"
    sets = ["controller.kind=rsmc", "simulation.duration=3", "vehicle.motor_time_constant=0.05"]
    sets.append("faults=[{rotor = 3, time = 1.0, kind = 'stuck'}]")
    res = quadwind.simulate(quadwind.load("paper-s1", sets))
    k = int(round(1.0 / 0.001))
    w3, c3 = res["rotor_3"], res["rotor_cmd_3"]
    assert np.abs(c3[k - 1] - w3[k - 1]) > 1.0  # the motor lagged its command before
    np.testing.assert_array_equal(w3[k:], w3[k])  # then it holds the speed it had
    np.testing.assert_array_equal(c3[k:], w3[k])
    assert np.abs(res["rotor_1"][k:] - res["rotor_cmd_1"][k:]).max() > 1.0  # others still lag


def test_a_fault_on_a_rotor_the_vehicle_does_not_have_is_refused():
    with pytest.raises(quadwind.ConfigError, match="rotor = 5"):
        quadwind.load("hover", ["faults=[{rotor = 5, time = 1.0}]"])


def test_a_fault_table_must_name_its_rotor():
    # an empty [[faults]] table used to be a complete loss of rotor 1 at t = 0
    for events in ("[{}]", "[{time = 3.0, effectiveness = 0.5}]"):
        with pytest.raises(quadwind.ConfigError, match=r"^faults\[0\]\.rotor: missing"):
            quadwind.load("hover", [f"faults={events}"])
    (fault,) = quadwind.load("hover", ["faults=[{rotor = 2}]"]).faults
    assert (fault.rotor, fault.time, fault.kind, fault.effectiveness) == (2, 0.0, "loss", 0.0)


def test_a_geometry_without_inertia_is_refused():
    with pytest.raises(quadwind.ConfigError, match="vehicle.inertia"):
        quadwind.load("hover", ["vehicle.geometry=ring"])
