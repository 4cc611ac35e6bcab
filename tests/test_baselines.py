"""The baseline controllers se3, pd-ff and indi, and the force limits any controller can use.

Every check is against an exact solution or an independent model: the path's feed-forward
solution (on-path tracking), the linearised closed loop at hover (poles measured by a
Prony fit of the logged error), closed-form steady errors under a constant disturbance,
the frequency response of the INDI loop with its discrete filter, finite differences of
the desired frame, and the definition of the force limits.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from ctrl_util import HOVER, load, run, states
from hypothesis import given, settings
from hypothesis import strategies as st
from kern import Models

from quadwind import sim
from quadwind.cli import main
from quadwind.config import ConfigError
from quadwind.kernels import attitude as att
from quadwind.kernels.quat import qnormalize, rot
from quadwind.models import get, names
from quadwind.models.controllers import indi, se3

BASELINES = ("se3", "pd-ff", "indi")
M, G = 135.0, 9.81
J = (7.35, 18.15, 25.5)


def prony(t, e, order=4, h=0.02, t0=0.0, t1=math.inf):
    """Continuous poles of a sampled linear response: ``e_{k+n} = sum a_j e_{k+n-j}`` fitted
    by least squares, ``s = ln(z) / h`` for the roots ``z`` of the recurrence."""
    step = int(round(h / (t[1] - t[0])))
    e = e[(t >= t0) & (t <= t1)][::step]
    A = np.column_stack([e[order - 1 - j : len(e) - 1 - j] for j in range(order)])
    a, *_ = np.linalg.lstsq(A, e[order:], rcond=None)
    return np.log(np.roots(np.concatenate([[1.0], -a])).astype(complex)) / h


def rel_dist(measured, predicted):
    """For each predicted pole, the relative distance to the nearest measured one."""
    return np.array([np.min(np.abs(measured - p)) / abs(p) for p in predicted])


# --------------------------------------------------------------------------------------
# registry, tuning bounds, gain rule


def test_baselines_are_registered_and_listed(capsys):
    for k in BASELINES:
        assert k in names("controller")
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for k in BASELINES:
        assert f"  {k} " in out


@pytest.mark.parametrize("kind", ["pd", "rsmc", *BASELINES])
def test_tune_bounds_name_fields_and_contain_the_defaults(kind):
    spec = get("controller", kind)
    assert spec.tune, f"{kind} declares no tuning bounds"
    defaults = spec.section()
    for key, (lo, hi, scale) in spec.tune.items():
        assert key in spec.section.__dataclass_fields__
        assert scale in ("log", "linear") and lo < hi
        if scale == "log":
            assert lo > 0
        val = getattr(defaults, key)
        for v in val if isinstance(val, tuple | list) else (val,):
            assert lo <= v <= hi, f"{kind}.{key} default {v} outside [{lo}, {hi}]"


def test_default_gains_are_the_stated_rule_for_the_paper_vehicle():
    veh = sim.kernel_args(load("paper-s1")).veh  # m = 135 kg, J from Eq. 8
    assert veh.m == M and np.allclose(veh.J, J, rtol=1e-12)
    wp, zp, wa, za = 1.0, 1.0, 6.0, 1.0
    s = se3.SE3Gains()
    assert np.allclose(s.kx, veh.m * wp**2) and np.allclose(s.kv, 2 * zp * wp * veh.m)
    assert np.allclose(s.kR, np.array(veh.J) * wa**2)
    assert np.allclose(s.kW, 2 * za * wa * np.array(veh.J))
    for sec in (get("controller", "pd-ff").section(), indi.INDIGains()):
        assert np.allclose(sec.Kp, wp**2) and np.allclose(sec.Kd, 2 * zp * wp)
        assert np.allclose(sec.Kpa, 2 * wa**2) and np.allclose(sec.Kda, 2 * za * wa)


# --------------------------------------------------------------------------------------
# exact properties


# exactness is the for se3 and pd-ff; INDI (a kernel of its own here) runs with -m slow
@pytest.mark.parametrize(
    "kind", [k if k != "indi" else pytest.param(k, marks=pytest.mark.slow) for k in BASELINES]
)
def test_on_path_calm_tracking_is_exact(kind):
    # On the path's feed-forward state with aero off every feedback term is zero, and on
    # the circle the feed-forward rotor speeds are constant (so the hold is exact too).
    res = run(
        "calm",
        f"controller.kind={kind}",
        "initial.on_path=true",
        "aero.scale=0",
        "simulation.duration=60",
    )
    assert res.status.ok
    assert res["pos_err"].max() < 1e-6
    assert res["att_err"].max() < 1e-6
    # the check can fail: the drag of the vehicle's own airspeed pushes it off the path
    res = run("calm", f"controller.kind={kind}", "initial.on_path=true", "simulation.duration=5")
    assert res["pos_err"].max() > 1e-3


# At hover (psi_d = 0, w_d = 0 in the "command" mode) the x/pitch cascade of all three is
# x'' = g theta, theta'' = -wa^2 (theta - theta_d) - 2 za wa theta', g theta_d = -Kp x - Kd x'
# (se3: kR/J = wa^2 and e_R ~ theta; pd-ff, indi: Kpa/2 = wa^2), so with wp = zp = za = 1,
# wa = 6: s^2 (s + 6)^2 + 36 (2 s + 1) = s^4 + 12 s^3 + 36 s^2 + 72 s + 36.
HOVER_POLY = [1.0, 12.0, 36.0, 72.0, 36.0]
# se3 with the true W_d of the commanded R_d: the attitude loop tracks theta_d with
# derivative action on the error, so the loops decouple: (s + 1)^2 (s + 6)^2.
HOVER_POLY_TRUE_RATE = np.polymul([1.0, 2.0, 1.0], [1.0, 12.0, 36.0]).tolist()


@pytest.mark.parametrize("kind", BASELINES)
def test_hover_offset_settles_at_the_predicted_poles(kind):
    res = run(
        *HOVER,
        f"controller.kind={kind}",
        "simulation.duration=20",
        "initial.position=[1e-3, -1e-3, 5]",
    )
    assert res.status.ok
    pred = np.roots(HOVER_POLY)
    wrong = np.roots(HOVER_POLY_TRUE_RATE)
    for e in (res["ex"], -res["ey"]):  # the y axis has the same loop (two signs cancel)
        s = prony(res.t, e)
        assert rel_dist(s, pred).max() < 0.01
        assert rel_dist(s, wrong).max() > 0.2  # the fit tells the two loops apart
    # the vertical channel is exactly e'' + Kd e' + Kp e = 0: e = e0 (1 + t) e^-t
    res = run(
        *HOVER, f"controller.kind={kind}", "simulation.duration=20", "initial.position=[0, 0, 6]"
    )
    t = res.t
    # 1.9e-4 is the hold's delay of dt/2 times the largest e' (0.37 m/s)
    assert np.abs(res["ez"] - (1.0 + t) * np.exp(-t)).max() < 5e-4
    assert np.abs(res["ex"]).max() == 0.0 and np.abs(res["ey"]).max() == 0.0
    # a 1 m offset on every axis settles: below 1 cm by 8 s and staying there
    res = run(
        *HOVER, f"controller.kind={kind}", "simulation.duration=20", "initial.position=[1, 1, 6]"
    )
    assert res.status.ok
    assert res["pos_err"][res.t >= 8.0].max() < 0.01
    assert res["pos_err"][-1] < 1e-5


def test_se3_closed_loop_w_d_is_the_true_rate_of_the_commanded_attitude():
    res = run(
        *HOVER,
        "controller.kind=se3",
        "se3.w_d=closed-loop",
        "simulation.duration=20",
        "initial.position=[1e-3, 0, 5]",
    )
    # double roots move by sqrt(perturbation): compare the polynomial's coefficients
    coef = np.real(np.poly(prony(res.t, res["ex"])))
    assert np.allclose(coef, HOVER_POLY_TRUE_RATE, rtol=0.01)
    assert not np.allclose(coef, HOVER_POLY, rtol=0.1)


def _smooth(t):
    """A smooth force history (N) and heading with their two derivatives, for the frame."""
    F = np.array([300 * np.sin(0.7 * t), 200 * np.cos(1.3 * t), 1300 + 100 * np.sin(t)])
    F1 = np.array([210 * np.cos(0.7 * t), -260 * np.sin(1.3 * t), 100 * np.cos(t)])
    F2 = np.array([-147 * np.sin(0.7 * t), -338 * np.cos(1.3 * t), -100 * np.sin(t)])
    psi = (0.4 * t + 0.1 * t * t, 0.4 + 0.2 * t, 0.2)
    return F, F1, F2, psi


def _frame(t):
    F, F1, F2, psi = _smooth(t)
    c, s = math.cos(psi[0]), math.sin(psi[0])
    b1, b2, b3, W, Wd = se3.lee_frame_rates(tuple(F), tuple(F1), tuple(F2), psi, c, s)
    return np.column_stack([b1, b2, b3]), np.array(W), np.array(Wd)


@pytest.mark.parametrize("t", [0.0, 0.9, 2.3])
def test_lee_frame_is_lees_construction_and_its_rates_match_finite_differences(t):
    R, W, Wd = _frame(t)
    F, _F1, _F2, psi = _smooth(t)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) > 0
    assert np.allclose(R[:, 2], F / np.linalg.norm(F), atol=1e-15)  # b3d along F
    c1 = np.array([math.cos(psi[0]), math.sin(psi[0]), 0.0])
    assert abs(R[:, 1] @ c1) < 1e-14 and R[:, 0] @ c1 > 0  # b1d is c1 projected
    h = 1e-5
    Rp, Wp, _ = _frame(t + h)
    Rm, Wm, _ = _frame(t - h)
    Rdot = (Rp - Rm) / (2 * h)
    S = R.T @ Rdot  # hat(W_d)
    assert np.allclose([S[2, 1], S[0, 2], S[1, 0]], W, rtol=1e-7, atol=1e-9)
    assert np.allclose((Wp - Wm) / (2 * h), Wd, rtol=1e-6, atol=1e-8)


@given(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
        lambda v: sum(x * x for x in v) > 1e-3
    )
)
@settings(max_examples=200, deadline=None)
def test_quat_from_frame_inverts_the_rotation_matrix(v):
    q = np.asarray(qnormalize(tuple(v)))
    R = np.asarray(rot(q)).reshape(3, 3)
    p = np.asarray(att.quat_from_frame(tuple(R[:, 0]), tuple(R[:, 1]), tuple(R[:, 2])))
    assert abs(abs(p @ q) - 1.0) < 1e-12  # the same rotation (q or -q)


# --------------------------------------------------------------------------------------
# disturbances: closed-form steady errors, the INDI estimate, the frequency response


@pytest.mark.parametrize("kind", BASELINES)
def test_constant_disturbance_steady_error(kind):
    # At equilibrium se3 balances m D with kx e (e = m D / kx = D / wp^2 = 2 m), pd-ff
    # likewise (D / Kp); INDI measures D and cancels it (no integrator).
    sets = ["disturbance.enabled=true", "disturbance.D0=[2, 0, 0]", "simulation.duration=40"]
    res = run(*HOVER, f"controller.kind={kind}", *sets)
    assert res.status.ok
    tail = res.t >= 30.0
    if kind == "indi":
        assert res["pos_err"][tail].max() < 1e-6
        assert np.allclose(res["D_hat_x"][tail], 2.0, atol=1e-9)
    else:
        assert np.allclose(res["ex"][tail], 2.0, atol=1e-4)
        assert np.abs(res["ey"][tail]).max() < 1e-6 and np.abs(res["ez"][tail]).max() < 1e-6
    # a constant angular-acceleration disturbance too: INDI's inner loop cancels it, the
    # others hold a steady attitude offset that tilts the thrust and moves the vehicle
    res = run(*HOVER, f"controller.kind={kind}", *sets, "disturbance.T0=[0.5, -0.5, 0.3]")
    assert res.status.ok
    if kind == "indi":
        assert res["pos_err"][tail].max() < 1e-6
    else:
        assert np.abs(res["ex"][tail] - 2.0).max() > 0.05


def _butter(x, cf):
    """The filter of :func:`indi.filter_coefficients`, started at rest on ``x[0]``."""
    b0, b1, b2, a1, a2 = cf
    y = np.empty_like(x)
    z1, z2 = (1 - b0) * x[0], (b2 - a2) * x[0]
    for k, u in enumerate(x):
        y[k] = b0 * u + z1
        z1, z2 = b1 * u - a1 * y[k] + z2, b2 * u - a2 * y[k]
    return y


def test_indi_disturbance_estimate_is_the_filtered_disturbance():
    # D_hat = s_f - tau_f / m = LPF(s - tau / m) = LPF(D): the filter is linear and the
    # same on every channel, so the command's history cancels from the estimate
    res = run(
        *HOVER,
        "controller.kind=indi",
        "simulation.duration=5",
        "disturbance.enabled=true",
        "disturbance.D0=[0.5, -0.2, 0.1]",
        "disturbance.D1=[1.0, 0.5, 0.3]",
        "disturbance.frequency=1.5",
        "disturbance.phase=[0.3, 1.0, 2.0, 0, 0, 0]",
    )
    cf = indi.filter_coefficients(10.0, 1 / math.sqrt(2), 1e-3)
    for ax in "xyz":
        assert np.abs(res[f"D_hat_{ax}"] - _butter(res[f"D_{ax}"], cf)).max() < 1e-9


def test_indi_filter_has_unit_dc_gain_and_its_cut_off():
    h = 1e-3
    for fc in (2.0, 10.0, 50.0):
        b0, b1, b2, a1, a2 = indi.filter_coefficients(fc, 1 / math.sqrt(2), h)
        assert (b0 + b1 + b2) / (1 + a1 + a2) == pytest.approx(1.0, abs=1e-12)
        z = np.exp(2j * np.pi * fc * h)
        H = (b0 + b1 / z + b2 / z**2) / (1 + a1 / z + a2 / z**2)
        assert abs(H) == pytest.approx(1 / math.sqrt(2), rel=1e-9)  # pre-warped
    with pytest.raises(ConfigError, match="indi.filter_hz"):
        load(*HOVER, "controller.kind=indi", "indi.filter_hz=450")


def _sine_amplitude(res, w, t0):
    sel = res.t > t0
    t = res.t[sel]
    A = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    c, *_ = np.linalg.lstsq(A, res["ex"][sel], rcond=None)
    return math.hypot(c[0], c[1])


@pytest.mark.parametrize("fc", [2.0, 10.0])
def test_sine_disturbance_response_is_the_linear_prediction(fc):
    # Linear model at hover, x axis: x'' = G (a_ref - D_hat) + D with the attitude loop
    # G = 36 / (s + 6)^2, a_ref = -(2 s + 1) x and D_hat = H D (the discrete filter; 0 for
    # pd-ff).  So X = (1 - G H) D / (s^2 + G (2 s + 1)).
    f, amp, h = 0.5, 0.1, 1e-3
    w = 2 * math.pi * f
    s = 1j * w
    Gs = 36.0 / (s + 6.0) ** 2
    L = s * s + Gs * (2 * s + 1)
    b0, b1, b2, a1, a2 = indi.filter_coefficients(fc, 1 / math.sqrt(2), h)
    z = np.exp(1j * w * h)
    H = (b0 + b1 / z + b2 / z**2) / (1 + a1 / z + a2 / z**2)
    sets = [
        "simulation.duration=40",
        "disturbance.enabled=true",
        f"disturbance.D1=[{amp}, 0, 0]",
        f"disturbance.frequency={f}",
    ]
    measured = _sine_amplitude(
        run(*HOVER, "controller.kind=indi", f"indi.filter_hz={fc}", *sets), w, 20
    )
    assert measured == pytest.approx(amp * abs((1 - Gs * H) / L), rel=2e-3)
    assert abs(measured / (amp * abs((1 - Gs) / L)) - 1) > 0.01  # the filter is visible
    pdff = _sine_amplitude(run(*HOVER, "controller.kind=pd-ff", *sets), w, 20)
    assert pdff == pytest.approx(amp * abs(1 / L), rel=2e-3)


# --------------------------------------------------------------------------------------
# the force limits (controller.max_tilt_deg, controller.min_vertical_thrust)


def _limit(f, tilt_deg, k):
    tan_, cot_, fz = att.force_limits(tilt_deg, k)
    return np.asarray(att.limit_force(tuple(f), tan_, cot_, fz * M * G))


# forces in N: zero, or at least a micronewton (no subnormal squares)
force = st.one_of(st.just(0.0), st.floats(1e-6, 5e4), st.floats(-5e4, -1e-6))
vec = st.lists(force, min_size=3, max_size=3)


@given(vec, st.floats(1.0, 89.0))
@settings(max_examples=300, deadline=None)
def test_tilt_cap_bounds_the_angle_and_keeps_f_z(f, tilt):
    f = np.asarray(f)
    g = _limit(f, tilt, -math.inf)
    if f[2] >= 0:
        assert g[2] == f[2]  # the vertical part is kept
    else:
        assert np.all(g == 0.0)  # below the horizon the cone is empty
    h, hg = np.hypot(f[0], f[1]), np.hypot(g[0], g[1])
    assert hg <= g[2] * math.tan(math.radians(tilt)) * (1 + 1e-12) + 1e-300
    assert hg <= h
    if hg > 0:  # the horizontal direction is kept
        assert np.allclose(g[:2] / hg, f[:2] / h, atol=1e-12)
    if f[2] > 0 and h <= f[2] * math.tan(math.radians(tilt)):
        assert np.all(g == f)  # inside the cone nothing changes


@given(vec, st.floats(90.0, 179.0))
@settings(max_examples=200, deadline=None)
def test_wide_tilt_cap_raises_f_z_onto_the_cone(f, tilt):
    f = np.asarray(f)
    g = _limit(f, tilt, -math.inf)
    assert np.all(g[:2] == f[:2])
    if np.linalg.norm(g) > 0:
        ang = math.degrees(math.atan2(np.hypot(g[0], g[1]), g[2]))
        assert ang <= tilt + 1e-9


@given(vec, st.floats(-0.5, 1.0), st.sampled_from([30.0, 60.0, 180.0]))
@settings(max_examples=200, deadline=None)
def test_minimum_vertical_thrust(f, k, tilt):
    g = _limit(f, tilt, k)
    assert g[2] >= k * M * G - 1e-9
    assert g[2] == max(f[2], k * M * G, 0.0 if tilt < 90 else -math.inf)


def test_limits_off_leave_the_force_unchanged():
    for f in ([1e3, -2e3, -5e2], [0.0, 0.0, -1.0], [3.0, 4.0, 1e4]):
        g = _limit(f, 180.0, -math.inf)
        assert np.array_equal(g, f)


def _tilt_of_desired(res):
    # body z of R_d = Rz Ry Rx has E z component cos(roll_d) cos(pitch_d)
    return np.degrees(np.arccos(np.clip(np.cos(res["roll_d"]) * np.cos(res["pitch_d"]), -1, 1)))


def test_tilt_cap_bounds_the_commanded_tilt_and_keeps_f_z_in_rsmc():
    sets = ("controller.kind=rsmc", "simulation.duration=20")
    free = run("paper-s1", *sets)
    assert _tilt_of_desired(free).max() > 60.0  # the paper's start asks for a steep tilt
    cfg = load("paper-s1", *sets, "controller.max_tilt_deg=30")
    res = sim.simulate(cfg)
    assert res.status.ok
    tilt = _tilt_of_desired(res)
    assert tilt.max() <= 30.0 + 1e-9
    on = tilt > 30.0 - 1e-9
    assert on.sum() > 100  # the cap acts
    # f_z of the printed law, from its definition at the logged states (Eqs. 64, 70):
    # f_z = m (r_d''_z - L v_e - (eta + delta) tanh(xi) - sigma xi) + m g, xi = v_e + L r_e
    ve = res["vz"] - res["vz_d"]
    xi = ve + 0.4 * res["ez"]
    fz = M * (-0.4 * ve - 1.2 * np.tanh(xi) - 0.5 * xi) + M * G  # r_d''_z = 0 on the circle
    assert fz.min() > 0
    # with U1 = |f| along b3d: U1 cos(tilt_d) is the vertical part of the limited force
    assert np.allclose(res["U1"] * np.cos(np.radians(tilt)), fz, rtol=1e-9)
    # and the horizontal direction is the law's: b3d's heading is that of f_xy
    mod = Models(cfg)
    X = states(res)
    for k in np.flatnonzero(on)[::50]:
        f_free = mod.controller(X[k], res.t[k])[1]["u1"][:2]
        qd = mod.controller(X[k], res.t[k])[1]["qd"]
        b3d = np.asarray(rot(qd)).reshape(3, 3)[:, 2]
        assert np.allclose(b3d[:2] / np.hypot(*b3d[:2]), f_free / np.hypot(*f_free), atol=1e-9)


def test_tilt_cap_prevents_the_rsmc_loss_of_control():
    # the seed of the issue: the printed RSMC climbs to 189 m and flies away
    seed = "simulation.seed=3450620893523593171"
    res = run("paper-s1", seed)
    assert not res.status.ok and res["z"].max() > 150.0
    res = run("paper-s1", seed, "controller.max_tilt_deg=60")
    assert res.status.ok
    assert res["z"].max() < 30.0 and _tilt_of_desired(res).max() <= 60.0 + 1e-9


@pytest.mark.parametrize(
    ("kind", "sets", "cap"),
    [
        ("pd-ff", ("controller.max_tilt_deg=20",), 20.0),  # stricter than its own 60
        ("indi", ("indi.max_tilt_deg=25",), 25.0),
        ("se3", ("controller.max_tilt_deg=45",), 45.0),
    ],
)
def test_tilt_caps_of_the_baselines(kind, sets, cap):
    res = run("paper-s1", f"controller.kind={kind}", "simulation.duration=10", *sets)
    assert res.status.ok
    assert np.degrees(res["tilt_cmd"]).max() <= cap + 1e-9
    assert np.degrees(res["tilt_cmd"]).max() >= cap - 1e-6  # and it is reached
    assert _tilt_of_desired(res).max() <= cap + 1e-6


# --------------------------------------------------------------------------------------
# the command line


@pytest.mark.parametrize("kind", BASELINES)
def test_baseline_flies_paper_s1_from_the_command_line(kind, tmp_path):
    out = tmp_path / kind
    assert main(["run", "paper-s1", "--set", f"controller.kind={kind}", "--out", str(out)]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "ok"


@pytest.mark.parametrize(
    ("setting", "field"),
    [
        ("pd-ff.max_tilt_deg=0", "pd-ff.max_tilt_deg"),
        ("indi.filter_hz=-1", "indi.filter_hz"),
        ("se3.w_d=numerical", "se3.w_d"),
        ("pd-ff.min_vertical_thrust=2", "pd-ff.min_vertical_thrust"),
    ],
)
def test_bad_baseline_options_are_config_errors(setting, field):
    kind = field.split(".")[0]
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load(*HOVER, f"controller.kind={kind}", setting)
