"""The flight model against exact solutions, conservation laws, RK4's order and the oracle.

``tests/oracle.py`` is an independent plain-NumPy implementation of the same equations
(NOTES.md, Eqs. 8-23, 38-41, 51-53, 62-78); agreement to round-off on random inputs means
the numba kernels implement those equations, not merely something self-consistent.
"""

import math

import numpy as np
import oracle
import pytest
from kern import Models, allocate, euler_from_quat, rotmat, rotor_positions, spin_signs

from quadwind import load, simulate
from quadwind.kernels.rotors import aero_wrench, allocation_matrix, rotor_wrench
from quadwind.sim import hover_speed, kernel_args

# Table 1 of the paper (NOTES.md), written out here rather than read from the config
M, M_R, A_ARM, B_ARM, KT, KR, G = 135.0, 15.0, 0.35, 0.55, 0.0047, 3.93e-4, 9.81

# rotors off, aerodynamics off: only gravity acts on the centre of mass
ROTORS_OFF = ["rotors.speeds=[0, 0, 0, 0]", "aero.scale=0", "controller.kind=none"]
NO_GUARD = ["simulation.max_position_error=1e9"]


def random_unit_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def random_state(rng):
    """A state anywhere near the flight envelope, heights below min_height included."""
    r = np.array([rng.uniform(-80, 80), rng.uniform(-80, 80), rng.uniform(-1.0, 40.0)])
    return np.concatenate((r, rng.normal(0, 5, 3), random_unit_quat(rng), rng.normal(0, 2, 3)))


# --------------------------------------------------------------------------------------
# exact solutions


def test_free_fall_is_exact():
    # constant acceleration: RK4 integrates a quadratic exactly, so only round-off remains
    cfg = load("hover", ROTORS_OFF + NO_GUARD + ["simulation.duration=2"])
    res = simulate(cfg)
    assert res.status.ok
    t = res.t
    z0 = cfg.initial.position[2]
    g = cfg.vehicle.g
    scale = z0 + g * t[-1] ** 2 / 2
    assert len(t) == cfg.simulation.n_steps + 1
    assert np.abs(res["z"] - (z0 - g * t**2 / 2)).max() < 1e-12 * scale
    assert np.abs(res["vz"] + g * t).max() < 1e-12 * g * t[-1]
    assert np.abs(res.position[:, :2]).max() == 0.0
    assert np.abs(res.rates).max() == 0.0
    np.testing.assert_array_equal(res.quaternion, np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1)))


def test_hover_speed_of_the_paper_vehicle():
    cfg = load("hover")
    hover = math.sqrt(M * G / (4 * KT))
    assert abs(hover - 265.4) < 0.05
    assert hover_speed(cfg) == pytest.approx(hover, rel=1e-15)


def test_hover_keeps_the_vehicle_still():
    cfg = load("hover")
    assert cfg.simulation.duration == 10.0 and cfg.aero.scale == 0.0
    res = simulate(cfg)
    assert res.status.ok
    hover = math.sqrt(M * G / (4 * KT))
    np.testing.assert_allclose(res.rotor_speeds, hover, rtol=1e-14)
    drift = np.linalg.norm(res.position - res.position[0], axis=1).max()
    assert drift < 1e-9
    assert np.abs(res.rates).max() < 1e-12
    assert np.abs(res.euler).max() < 1e-12


def body_momentum(cfg, res):
    J = np.diag(oracle.inertia(cfg.vehicle.rotor_mass, cfg.vehicle.a, cfg.vehicle.b))
    L = np.array(
        [oracle.rotmat(q) @ (J * w) for q, w in zip(res.quaternion, res.rates, strict=True)]
    )
    E = 0.5 * np.einsum("ij,j,ij->i", res.rates, J, res.rates)
    return L, E


def test_torque_free_tumble_conserves_momentum_and_energy():
    sets = ROTORS_OFF + NO_GUARD + ["initial.rates=[0.3, -0.5, 0.7]"]
    sets += ["simulation.duration=100", "simulation.dt=0.001", "simulation.log_every=50"]
    cfg = load("hover", sets)
    res = simulate(cfg)
    assert res.status.ok
    L, E = body_momentum(cfg, res)
    # a real tumble: the body rate wanders far from its initial value
    assert np.abs(res.rates - res.rates[0]).max() > 0.3
    assert np.linalg.norm(L - L[0], axis=1).max() < 1e-9 * np.linalg.norm(L[0])
    assert np.abs(E - E[0]).max() < 1e-9 * E[0]


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_principal_axis_spin_matches_closed_form(axis):
    w = np.zeros(3)
    w[axis] = 0.7
    sets = ROTORS_OFF + NO_GUARD + ["initial.euler_deg=[10, -20, 30]", "simulation.duration=10"]
    sets.append(f"initial.rates={w.tolist()}")
    cfg = load("hover", sets + ["simulation.log_every=10"])
    res = simulate(cfg)
    q0 = oracle.quat_from_euler(*np.radians([10.0, -20.0, 30.0]))
    for t, q, rate in zip(res.t, res.quaternion, res.rates, strict=True):
        exact = oracle.qmul(q0, oracle.axis_quat(np.eye(3)[axis], 0.7 * t))
        assert np.abs(q - exact).max() < 1e-9
        np.testing.assert_allclose(rate, w, atol=1e-12)


# --------------------------------------------------------------------------------------
# convergence order


def test_rk4_is_fourth_order_on_a_forced_tumble():
    # unequal rotors (thrust and torque), wind and drag, a motor lag and a time-varying
    # injected disturbance: every term of the right-hand side is exercised and smooth
    # (high start, so the shear's min_height clamp is never reached)
    sets = [
        "rotors.speeds=[262, 268, 264, 266]",
        "initial.rates=[0.3, -0.5, 0.7]",
        "initial.position=[0, 0, 50]",
        "simulation.duration=2",
        "aero.scale=1",
        "wind.enabled=true",
        "wind.speed=8",
        "wind.direction_deg=30",
        "turbulence.enabled=false",
        "vehicle.motor_time_constant=0.05",
        "disturbance.enabled=true",
        "disturbance.D1=[1, 2, 3]",
        "disturbance.T1=[0.5, 0.2, 0.1]",
        "disturbance.frequency=0.7",
    ]

    def final(dt):
        return simulate(load("hover", sets + [f"simulation.dt={dt}"])).final_state

    dts = [0.02 / 2**k for k in range(5)]
    ref = final(dts[-1] / 8)
    errs = [np.abs(final(dt) - ref).max() for dt in dts]
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(order - 4.0) < 0.3, (order, errs)
    assert errs[-1] > 1e-13  # still above round-off, so the fit means something


# --------------------------------------------------------------------------------------
# allocation


def test_allocation_matrix_matches_eq51_and_inverts():
    cfg = load("hover")
    veh = kernel_args(cfg).veh
    s = rotor_positions(A_ARM, B_ARM)
    A = allocation_matrix(s, spin_signs(), KT, KR)
    A_notes = oracle.allocation_matrix(oracle.rotor_positions(A_ARM, B_ARM), KT, KR)
    np.testing.assert_allclose(A, A_notes, rtol=1e-15)
    # the bundle holds tuples: compare values
    vAinv = np.asarray(veh.Ainv, dtype=float)
    np.testing.assert_array_equal(allocation_matrix(veh.s, veh.spin, veh.kT, veh.kR), A)
    np.testing.assert_allclose(A @ vAinv.reshape(4, 4), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(vAinv.reshape(4, 4) @ A, np.eye(4), atol=1e-12)
    np.testing.assert_array_equal(spin_signs(), [-1.0, 1.0, -1.0, 1.0])


def test_rotor_wrench_equals_allocation_of_squared_speeds():
    rng = np.random.default_rng(1)
    s = rotor_positions(A_ARM, B_ARM)
    spin = spin_signs()
    A = allocation_matrix(s, spin, KT, KR)
    for _ in range(50):
        Om2 = rng.uniform(0, 500, 4) ** 2
        f_p, u2 = rotor_wrench(Om2, s, spin, KT, KR)
        U = A @ Om2
        assert f_p[0] == 0.0 and f_p[1] == 0.0
        assert f_p[2] == pytest.approx(U[0], rel=1e-14)
        np.testing.assert_allclose(u2, U[1:], rtol=1e-12, atol=1e-12 * U[0])
        of, om_p, om_r = oracle.rotor_wrench(Om2, oracle.rotor_positions(A_ARM, B_ARM), KT, KR)
        np.testing.assert_allclose(f_p, of, rtol=1e-14)
        np.testing.assert_allclose(u2, om_p + om_r, rtol=1e-12, atol=1e-12 * U[0])


def test_allocate_inverts_the_wrench():
    rng = np.random.default_rng(2)
    veh = kernel_args(load("hover")).veh
    for _ in range(50):
        Om = rng.uniform(50, 500, 4)
        f_p, u2 = rotor_wrench(Om**2, veh.s, veh.spin, veh.kT, veh.kR)
        np.testing.assert_allclose(allocate(f_p[2], u2, veh.Ainv, math.inf), Om, rtol=1e-12)
        # a speed limit caps every rotor at it
        assert allocate(f_p[2], u2, veh.Ainv, 200.0).max() <= 200.0
    # a wrench that needs a negative Omega^2 gets 0 for that rotor (rotors cannot push)
    Om = allocate(0.0, np.array([50.0, 0.0, 0.0]), veh.Ainv, math.inf)
    assert Om.min() == 0.0


# --------------------------------------------------------------------------------------
# kernels against the oracle on random inputs


@pytest.fixture(scope="module")
def windy():
    """Paper-s2 wind schedules, drag on, a known disturbance on, a motor lag."""
    sets = [
        "turbulence.enabled=false",
        "disturbance.enabled=true",
        "disturbance.D0=[0.1, -0.2, 0.3]",
        "disturbance.D1=[1, 2, 3]",
        "disturbance.T0=[0.05, 0.0, -0.1]",
        "disturbance.T1=[0.5, 0.2, 0.1]",
        "disturbance.frequency=0.7",
        "disturbance.phase=[0, 1, 2, 3, 4, 5]",
        "vehicle.motor_time_constant=0.03",
    ]
    cfg = load("paper-s2", sets)
    return cfg, Models(cfg), oracle.params_from_config(cfg)


def test_mean_wind_matches_oracle(windy):
    cfg, models, P = windy
    rng = np.random.default_rng(3)
    for t in np.concatenate((rng.uniform(0, 100, 200), [0.0, 30.0, 50.0, 60.0, 99.999])):
        z = rng.uniform(-1, 50)
        np.testing.assert_allclose(models.mean_wind(t, z), P.wind(t, z), rtol=1e-13, atol=1e-13)


def test_aero_wrench_matches_oracle():
    rng = np.random.default_rng(4)
    for _ in range(50):
        W = rng.normal(0, 10, 3)
        k = aero_wrench(W, 1.225, 1.35, 0.135, 0.7)
        o = oracle.aero_wrench(W, 1.225, 1.35, 0.135, 0.7)
        np.testing.assert_allclose(k[0], o[0], rtol=1e-14)
        np.testing.assert_allclose(k[1], o[1], rtol=1e-14)


def test_rotmat_and_euler_match_oracle():
    rng = np.random.default_rng(5)
    for _ in range(100):
        q = random_unit_quat(rng)
        np.testing.assert_allclose(rotmat(q), oracle.rotmat(q), atol=1e-15)
        np.testing.assert_allclose(euler_from_quat(q), oracle.euler_from_quat(q), atol=1e-14)


def test_rhs_matches_oracle_on_random_states(windy):
    cfg, models, P = windy
    rng = np.random.default_rng(6)
    for _ in range(200):
        x = random_state(rng)
        t = rng.uniform(0, 100)
        Om2 = rng.uniform(0, 450, 4) ** 2
        turb = rng.normal(0, 2, 3)
        k = models.rhs(x, t, Om2, turb)
        o = oracle.rhs(x, t, Om2, P, turb)
        np.testing.assert_allclose(k, o, rtol=1e-12, atol=1e-12 * np.abs(o).max())


def test_rk4_step_matches_oracle_on_random_states(windy):
    cfg, models, P = windy
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = random_state(rng)
        t = rng.uniform(0, 100)
        Om0, Omc = rng.uniform(0, 450, 4), rng.uniform(0, 450, 4)
        turb = rng.normal(0, 2, 3)
        dt = rng.choice([1e-3, 5e-3, 0.02])
        k = models.rk4_step(x, t, dt, Om0, Omc, turb)
        o = oracle.rk4_step(x, t, dt, Om0, Omc, P, turb)
        np.testing.assert_allclose(k, o, rtol=1e-12, atol=1e-12 * np.abs(o).max())


# --------------------------------------------------------------------------------------
# closed loop: simulate() against oracle.fly()

FLIGHTS = {
    # open loop in sheared, turning wind with drag: the dynamics and wind alone (the path
    # only enters the logged errors: hover's, whose kernel the open-loop tests share)
    "open-loop-wind": (
        "paper-s1",
        [
            "controller.kind=none",
            "trajectory.kind=hover",
            "rotors.speeds=[266, 264, 267, 265]",
            "initial.position=[0,0,5]",
        ],
        1e-9,
    ),
    "rsmc-paper-s1": ("paper-s1", [], 1e-9),
    "pd-calm-on-path": ("calm", ["controller.kind=pd", "initial.on_path=true"], 1e-9),
    "rsmc-hover-options": (
        "paper-s2",
        [
            # the hover point on the circle model (R = 0), whose kernel the RSMC's other
            # flights compile: the options below are what this flight is about
            "trajectory.radius=0",
            "trajectory.omega=0",
            "controller.thrust=projected",
            "controller.switch=sgn",
            "controller.rate=200",
            "vehicle.motor_time_constant=0.02",
            "initial.euler_deg=[5, -5, 20]",
        ],
        1e-9,
    ),
    # w_d' by a second backward difference amplifies round-off by 1/dt^2 in the command
    "rsmc-numerical-wd": ("paper-s1", ["controller.w_d=numerical"], 1e-7),
}


@pytest.mark.parametrize("name", list(FLIGHTS))
def test_simulate_agrees_with_oracle_flight(name):
    base, sets, rtol = FLIGHTS[name]
    cfg = load(base, sets + ["turbulence.enabled=false", "simulation.duration=1"])
    res = simulate(cfg)
    fl = oracle.fly(cfg)
    assert res.status.ok and fl.status == "ok"
    np.testing.assert_array_equal(res.t, fl.t)
    state = res.data[:, 1:14]
    scale = np.maximum(1.0, np.abs(fl.x).max(axis=0))
    assert (np.abs(state - fl.x) / scale).max() < 1e-9
    np.testing.assert_allclose(res.rotor_speeds, fl.rotor, rtol=rtol, atol=rtol * 300)
    np.testing.assert_allclose(res.rotor_commands, fl.rotor_cmd, rtol=rtol, atol=rtol * 300)
    if "xi_x" in res.columns:  # the sliding variables: logged by the RSMC only
        np.testing.assert_allclose(res.xi, fl.xi, atol=1e-9)
        np.testing.assert_allclose(res.zeta, fl.zeta, atol=1e-9)
    # the run moved: a comparison of two stationary runs would prove little
    assert np.abs(state - state[0]).max() > 1e-2


def test_divergence_is_detected_like_the_oracle():
    # PD from the paper's 60 m initial error is expected to lose the attitude loop (NOTES.md);
    # whatever the outcome, kernel and oracle must report the same one at the same time
    cfg = load("paper-s1", ["controller.kind=pd", "turbulence.enabled=false"])
    cfg = cfg.replace(**{"simulation.duration": 1.0})
    res = simulate(cfg)
    fl = oracle.fly(cfg)
    assert len(res) == len(fl.t)
    assert (not res.status.ok) == (fl.status != "ok")
    if not res.status.ok:
        assert res.status.time == fl.fail_time
