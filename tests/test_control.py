"""The controllers: exact tracking, the sliding dynamics, Lyapunov decrease, desired attitude.

The RSMC attitude law of ``models/controllers/rsmc.py`` is built so that (docs/interpretations.md)

    zeta' = -Keta_a tanh(zeta) - Ksig_a zeta - Kdel_a tanh(zeta) + T.

Derivation, checked here by measurement: with ``q_e = q_d* (x) q``, ``q' = 1/2 q (x) (0, w)``
and ``q_d' = 1/2 q_d (x) (0, Omega_d)`` one gets ``q_e' = 1/2 q_e (x) (0, w - R_e^T Omega_d)``,
so ``p' = 1/2 (p0 I + [p]x) w_e`` and ``(R_e^T)' = -[w_e]x R_e^T`` *if* ``w_d = Omega_d``.
Then ``zeta' = w' + w_e x (R_e^T w_d) - R_e^T w_d' + La/2 sgn(p0) (p0 I + [p]x) w_e`` and
``w' = J^-1 (u2 - w x J w) + T``; inserting ``u2`` of Eq. (78, exact form) leaves the law.
With the feed-forward ``w_d`` (the body rate of the *path's* attitude, not of the actual
``q_d``) an extra transport term remains whenever ``q_d`` leaves the feed-forward attitude
(:func:`ctrl_util.transport_term`); the tests check the law exactly where ``q_d`` is the
feed-forward attitude, and the law plus that measured term in the general closed loop.

"Measured" derivatives never reuse the controller's derivation: the plant derivative comes
from the dynamics kernel under the logged command, and the sliding variables are
re-evaluated from their definitions (controller kernel at perturbed states) and
differenced.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ctrl_util import (
    DISTURBANCE_SETS,
    E3,
    HOVER,
    Probe,
    desired_quaternions,
    k_eff,
    load,
    run,
    sign_continuous,
    sliding_law,
    states,
    vqconj,
    vqmul,
    vrotate,
    vtransport_term,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from kern import Models, desired_attitude, euler_from_quat, qconj, qmul, rotmat

from quadwind import sim
from quadwind.cli import main
from quadwind.config import ConfigError

ON_PATH = ("initial.on_path=true", "aero.scale=0")
# RSMC gains of Table 3 (the config defaults)
ETA_P, SIG_P, DEL_P, LAM_P = 1.0, 0.5, 0.2, 0.4
ETA_A, SIG_A, DEL_A, LAM_A = 2.0, 2.0, 0.5, 6.0
M, G, KT = 135.0, 9.81, 0.0047


def feedforward_qd_sets(kind: str) -> tuple[str, ...]:
    """Overrides that make ``q_d`` the path's feed-forward attitude, with a rate error.

    Position gains zero make ``u1 = m r_d''`` exactly, so ``q_d`` is the feed-forward
    attitude and ``w_d`` its true body rate.  The start is the path's position, velocity and
    feed-forward attitude at t = 0, with a 2.5 rad/s rate error: large enough for
    ``tanh(zeta)`` to saturate, small enough that no rotor command clips at zero (a clipped
    allocation cannot deliver ``u2`` and no law would hold).
    """
    cfg = load("calm", f"trajectory.kind={kind}")
    rd, _psi, q, _wd, _wdd = Models(cfg).feedforward_state(0.0, M, G)
    rd = np.asarray(rd)
    eul = np.degrees(np.asarray(euler_from_quat(np.asarray(q))))
    vec = lambda v: "[" + ", ".join(repr(float(a)) for a in v) + "]"  # noqa: E731
    return (
        f"trajectory.kind={kind}",
        "aero.scale=0",
        f"initial.position={vec(rd[0])}",
        f"initial.velocity={vec(rd[1])}",
        f"initial.euler_deg={vec(eul)}",
        "initial.rates=[2.0, -1.5, 0.0]",
        "rsmc.eta_p=0",
        "rsmc.sigma_p=0",
        "rsmc.delta_p=0",
        "rsmc.lambda_p=0",
    )


# --------------------------------------------------------------------------------------
# tracking from the path's own feed-forward state


def test_rsmc_tracks_circle_exactly_from_the_path():
    # On the path with no disturbance every error is zero and the feed-forward rotor
    # speeds hold the exact circle; what remains is round-off.
    res = run("calm", *ON_PATH, "simulation.duration=60")
    assert res.status.ok
    assert res.t[-1] == pytest.approx(60.0)
    assert res["pos_err"].max() < 1e-6
    # att_err = 2 acos|p0| has a round-off floor of ~ 2 sqrt(2 eps) = 3e-8 rad
    assert res["att_err"].max() < 1e-6
    # it is really flying the circle: radius 60 m at 5 m height, heading along the path
    r = res.position
    assert np.abs(np.hypot(r[:, 0], r[:, 1]) - 60.0).max() < 1e-6
    assert np.abs(r[:, 2] - 5.0).max() < 1e-6


def test_pd_on_circle_diverges_and_keeps_its_data():
    # PD as printed (Eq. 62) has no r_d'' feed-forward, so even from the path it first
    # lags; and its outer loop (Kd_p = 8, a pole near -7.7 rad/s) is faster than its
    # attitude loop (Kp_a/2 = 5 on the half-angle p, Kd_a = 5: poles -1.4, -3.6 rad/s),
    # which makes the cascade unstable (see the hover test for the linear analysis).
    res = run("calm", *ON_PATH, "controller.kind=pd", "simulation.duration=20")
    st_ = res.status
    assert st_.state == "diverged"
    assert 1.0 < st_.time < 20.0
    assert "position error" in st_.reason
    # data up to the divergence is kept, all finite, and ends at the guard's time
    assert len(res) >= 100
    assert res.t[-1] == pytest.approx(st_.time)
    assert np.isfinite(res.data).all()
    assert np.all(np.diff(res.t) > 0)
    assert res["pos_err"][-1] > load("calm").simulation.max_position_error
    # and it is an instability, not an error: the early rows track to a few cm
    assert res["pos_err"][res.t < 0.5].max() < 0.05


def _oscillation_fit(t, x):
    """Growth rate and angular frequency of ``x(t) ~ A e^{s t} cos(w t + phi)``."""
    peaks = np.where((np.abs(x[1:-1]) > np.abs(x[:-2])) & (np.abs(x[1:-1]) >= np.abs(x[2:])))[0]
    peaks += 1
    tp, ap = t[peaks], np.abs(x[peaks])
    growth = np.polyfit(tp, np.log(ap), 1)[0]
    omega = math.pi / np.mean(np.diff(tp))  # |x| peaks every half period
    return growth, omega


def test_pd_hover_equilibrium_and_its_linear_instability():
    # Started on the hover point, PD holds it exactly (all errors zero)...
    res = run(*HOVER, "controller.kind=pd", "simulation.duration=20")
    assert res.status.ok
    assert res["pos_err"].max() < 1e-12 and res["att_err"].max() < 1e-6
    # ...but the printed gains make the x-pitch cascade linearly unstable.  Linearised at
    # hover: x'' = g theta, p ~ (theta - theta_d)/2, theta'' = -Kp_a/2 (theta - theta_d)
    # - Kd_a theta', g theta_d = -Kp_p x - Kd_p x'; characteristic polynomial
    # s^4 + Kd_a s^3 + Kp_a/2 s^2 + Kp_a/2 Kd_p s + Kp_a/2 Kp_p: Routh's third row is
    # (5 * 5 - 40) / 5 < 0.  A 10-um offset stays linear for 25 s, so the measured growth
    # and frequency must be those of the unstable root pair.
    roots = np.roots([1.0, 5.0, 5.0, 40.0, 10.0])
    lead = roots[np.argmax(roots.real)]
    assert lead.real > 0
    res = run(
        *HOVER, "controller.kind=pd", "simulation.duration=25", "initial.position=[1e-5, 0, 5]"
    )
    assert res.status.ok
    sel = res.t > 10.0
    growth, omega = _oscillation_fit(res.t[sel], res["x"][sel])
    assert growth == pytest.approx(lead.real, rel=0.02)
    assert omega == pytest.approx(abs(lead.imag), rel=0.01)
    assert np.abs(res["y"]).max() < 1e-12  # the y-roll loop is not excited


# --------------------------------------------------------------------------------------
# the sliding dynamics, measured


def _measure(cfg, res, every):
    """Measured ``zeta'``, ``xi'`` and the terms of their laws at every ``every``-th row."""
    pr = Probe(cfg)
    X = states(res)
    om = res.rotor_commands
    out = {k: [] for k in ("zeta", "zd", "xi", "xid", "T", "D", "corr", "u1a", "u1c", "ok")}
    for k in range(0, len(res) - 1, every):
        x, t = X[k], res.t[k]
        # a rotor command clipped at zero (Eq. 53) means the allocation did not deliver
        # the commanded U1, u2, so the laws are not expected to hold at that step
        out["ok"].append(om[k].min() > 0.0)
        a0, ad = pr.aux_rate(x, t, om[k])
        D, T = pr.injected(t)
        qd = a0["qd"]
        qdd = ad["qd"]
        wd = a0["wd"]
        out["zeta"].append(a0["zeta"])
        out["zd"].append(ad["zeta"])
        out["xi"].append(a0["xi"])
        out["xid"].append(ad["xi"])
        out["T"].append(T)
        out["D"].append(D)
        out["corr"].append(
            vtransport_term(qd[None], qdd[None], x[None, 6:10], wd[None], [LAM_A] * 3)[0]
        )
        # the force the rotors really give: thrust along the *actual* body z
        thrust = KT * np.sum(om[k] ** 2)
        out["u1a"].append(thrust * np.asarray(rotmat(x[6:10]))[:, 2] - M * G * E3)
        out["u1c"].append(a0["u1"])
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("kind", ["circle", "figure8"])  # figure8: w_d' != 0
def test_attitude_sliding_law_holds_exactly_when_qd_is_feedforward(kind):
    # q_d = feed-forward attitude (feedforward_qd_sets): the law must hold with no extra
    # term.  Checked by mutation: a flipped transport, w_d' or gyroscopic term, a dropped
    # La/2 term, tanh of the wrong argument or a 1 % gain error all fail it.
    cfg = load("calm", *feedforward_qd_sets(kind), "simulation.duration=6", *DISTURBANCE_SETS)
    res = sim.simulate(cfg)
    assert res.status.ok
    assert res.rotor_commands.min() > 0.0  # allocation never clipped
    m = _measure(cfg, res, every=5)
    assert np.abs(m["zeta"]).max() > 1.5  # the test reaches the saturated part of tanh
    law = sliding_law(m["zeta"], ETA_A, SIG_A, DEL_A) + m["T"]
    resid = np.abs(m["zd"] - law).max()
    assert resid < 1e-6, resid
    assert np.abs(m["corr"]).max() < 1e-6  # no transport term here, by construction


@pytest.mark.parametrize(
    "start",
    [ON_PATH, ("aero.scale=0",), (*ON_PATH, "trajectory.kind=figure8")],
    ids=["on-path", "paper-start", "figure8-on-path"],
)
def test_sliding_laws_hold_along_closed_loop(start):
    # Full RSMC with a known disturbance.  zeta' = law + T + transport term, where the
    # transport term (eps = R_e^T (w_d - Omega_d), Omega_d the true rate of the actual q_d
    # measured by differencing q_d) vanishes when q_d follows the path's attitude.
    cfg = load("calm", *start, "simulation.duration=8", *DISTURBANCE_SETS)
    res = sim.simulate(cfg)
    assert res.status.ok
    m = _measure(cfg, res, every=4)
    ok = m["ok"]
    assert ok.mean() > 0.9  # the paper start clips the rotors for its first few tenths of a s
    m = {k: v[ok] for k, v in m.items()}
    law_a = sliding_law(m["zeta"], ETA_A, SIG_A, DEL_A) + m["T"]
    scale_a = 1.0 + np.abs(m["zd"]).max()
    resid_a = np.abs(m["zd"] - law_a - m["corr"]).max()
    assert resid_a < 1e-6 * scale_a, resid_a
    # xi' = law + D + (u1_actual - u1_cmd)/m: the last term is the thrust-direction error
    # and vanishes when the attitude tracks
    law_p = sliding_law(m["xi"], ETA_P, SIG_P, DEL_P) + m["D"] + (m["u1a"] - m["u1c"]) / M
    scale_p = 1.0 + np.abs(m["xid"]).max()
    resid_p = np.abs(m["xid"] - law_p).max()
    assert resid_p < 1e-6 * scale_p, resid_p


# --------------------------------------------------------------------------------------
# Lyapunov functions


def _radius(d, kef):
    """Radius beyond which ``dV/dt < 0``, ``V = |z|^2/2``, for disturbance ``d``.

    Inside the boundary layer ``|z_i| <= 1``, ``z . law(z) <= -k_eff |z|^2`` (see
    :func:`ctrl_util.k_eff`), so ``dV/dt <= |z| |d| - k_eff |z|^2 < 0`` once
    ``|z| > |d| / k_eff``.  An axis with ``|z_i| > 1`` dissipates at least
    ``|z_i| (k_eff - |d_i|)``, far more than the at most ``d_j^2 / (4 k_eff)`` any axis in
    the layer can gain, so the same radius serves there too for ``|d_i| < k_eff``.
    """
    return np.linalg.norm(d, axis=-1) / kef


def test_attitude_lyapunov_decreases_outside_the_boundary_layer_exact_case():
    # q_d = feed-forward attitude (position gains zero): the only disturbance on zeta is
    # the injected T, so one fixed level from its bound applies for the whole run.
    cfg = load("calm", *feedforward_qd_sets("circle"), "simulation.duration=10", *DISTURBANCE_SETS)
    res = sim.simulate(cfg)
    assert res.status.ok
    assert np.abs(res.T).max() < DEL_A  # inside the Lyapunov premise |T_i| <= delta_a
    z = res.zeta
    V = 0.5 * np.sum(z * z, axis=1)
    dV = np.gradient(V, res.t)  # measured from the logged zeta, not from the law
    r_star = _radius(res.T, k_eff(ETA_A, SIG_A, DEL_A)).max()
    above = np.sqrt(2 * V) > r_star
    assert above[:100].all() and not above[-1000:].any()  # starts outside, ends inside
    assert np.all(dV[above] < 0)


def test_lyapunov_in_paper_s1_with_weak_aerodynamics():
    # aero.scale = 0.02 keeps the wind disturbances of Scenario 1 (turbulence included)
    # inside the delta bounds.  Pointwise disturbances seen by the sliding variables:
    #   on xi:   D + (u1_actual - u1_cmd)/m   (thrust along the actual body z);
    #   on zeta: T + transport term (q_d moving away from the feed-forward attitude).
    # Both are rebuilt from logged columns only.
    cfg = load("paper-s1", "aero.scale=0.02", "simulation.duration=40")
    res = sim.simulate(cfg)
    assert res.status.ok
    D, T, t = res.D, res.T, res.t
    assert np.abs(D).max() < DEL_P and np.abs(T).max() < DEL_A
    q = res.quaternion
    qd = desired_quaternions(res)
    om = res.rotor_commands
    u1a = (KT * np.sum(om**2, axis=1))[:, None] * vrotate(q, np.tile(E3, (len(q), 1)))
    u1c = res["U1"][:, None] * vrotate(qd, np.tile(E3, (len(q), 1)))
    d_p = D + (u1a - u1c) / M
    pr = Probe(cfg)
    wd = np.array([pr.feedforward_state(tk, M, G)[3] for tk in t])
    qd_dot = np.gradient(sign_continuous(qd), t, axis=0)
    d_a = T + vtransport_term(qd, qd_dot, q, wd, [LAM_A] * 3)

    xi, z = res.xi, res.zeta
    Vp, Va = 0.5 * np.sum(xi * xi, axis=1), 0.5 * np.sum(z * z, axis=1)
    dVp, dVa = np.gradient(Vp, t), np.gradient(Va, t)
    # position: pointwise level, over the whole run (the 60 m start is far outside)
    above_p = np.sqrt(2 * Vp) > _radius(d_p, k_eff(ETA_P, SIG_P, DEL_P))
    assert above_p.mean() > 0.05
    assert np.all(dVp[above_p] < 0)
    # position, with one fixed level once the attitude has converged: body z and desired
    # z differ by at most the attitude error angle a, so |u1_actual - u1_cmd|/m <= U1 a/m
    # (equal magnitudes where no rotor clips); the level adds that bound to D's.  Position
    # and attitude converge together here, so "converged" is a = 0.03 rad (~ 3.8-6 s).
    att = res["att_err"]
    conv = (att < 0.03) & (om.min(axis=1) > 0)
    mis = (res["U1"] * att / M)[conv].max()
    r_p = (np.linalg.norm(D, axis=1).max() + mis) / k_eff(ETA_P, SIG_P, DEL_P)
    sel = conv & (np.sqrt(2 * Vp) > r_p)
    assert sel.sum() > 100
    assert np.all(dVp[sel] < 0)
    # attitude: pointwise level with the transport term; in the transient (0.9-8 s) the
    # transport term is several times T and a level from T alone would be violated
    above_a = np.sqrt(2 * Va) > _radius(d_a, k_eff(ETA_A, SIG_A, DEL_A))
    assert above_a.mean() > 0.05
    assert np.all(dVa[above_a] < 0)
    # once the position has converged the transport term is small and T's bound suffices
    late = t > 10.0
    r_a = np.linalg.norm(T, axis=1).max() / k_eff(ETA_A, SIG_A, DEL_A)
    assert np.all(dVa[late & (np.sqrt(2 * Va) > r_a)] < 0)
    # ultimate boundedness: both end inside a few boundary-layer radii
    assert np.sqrt(2 * Vp[-1]) < 3 * r_p and np.sqrt(2 * Va[-1]) < 3 * r_a


# --------------------------------------------------------------------------------------
# desired attitude and feed-forward rates

_finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(f=st.tuples(_finite, _finite, _finite), psi=st.floats(-10.0, 10.0))
def test_desired_attitude_aligns_body_z_with_thrust(f, psi):
    f = np.array(f)
    n = np.linalg.norm(f)
    # the construction is singular only for f straight down (U + a3 -> 0)
    if n < 1e-6 or f[2] < -0.999 * n:
        return
    qd, U = desired_attitude(f, psi)
    qd = np.asarray(qd)
    assert abs(np.linalg.norm(qd) - 1.0) < 1e-12
    assert U == pytest.approx(n, rel=1e-12)
    np.testing.assert_allclose(np.asarray(rotmat(qd)).T @ f, [0, 0, n], atol=1e-9 * n)
    # Eqs. 29-31: q_d = yaw(psi) (x) tilt, the tilt about a horizontal axis (w3 = 0)
    tilt = np.asarray(qmul(qconj(np.array([math.cos(psi / 2), 0, 0, math.sin(psi / 2)])), qd))
    assert abs(tilt[3]) < 1e-12


@settings(max_examples=100, deadline=None)
@given(c=st.floats(1e-3, 1e4), psi=st.floats(-10.0, 10.0))
def test_desired_attitude_yaw_is_psi_for_vertical_thrust(c, psi):
    qd, U = desired_attitude(np.array([0.0, 0.0, c]), psi)
    eul = np.asarray(euler_from_quat(np.asarray(qd)))
    assert abs(eul[0]) < 1e-12 and abs(eul[1]) < 1e-12
    wrapped = math.remainder(eul[2] - psi, 2 * math.pi)
    assert abs(wrapped) < 1e-9


def _ff(traj, t):
    _rd, _psi, q, wd, wdd = traj.feedforward_state(t, M, G)
    return np.asarray(q), np.asarray(wd), np.asarray(wdd)


@pytest.mark.parametrize("kind", ["circle", "figure8"])
def test_feedforward_rates_match_finite_differences(kind):
    traj = Models(load("calm", f"trajectory.kind={kind}"))
    h = 1e-4
    for t in np.linspace(0.0, 36.0, 13):
        q, wd, wdd = _ff(traj, t)
        qp, wdp, _ = _ff(traj, t + h)
        qm, wdm, _ = _ff(traj, t - h)
        qdot = (qp - qm) / (2 * h)
        w_fd = 2.0 * vqmul(vqconj(q[None]), qdot[None])[0, 1:]  # w = 2 vec(q* (x) q')
        scale = 1.0 + np.abs(wd).max()
        np.testing.assert_allclose(wd, w_fd, atol=1e-7 * scale)
        np.testing.assert_allclose(wdd, (wdp - wdm) / (2 * h), atol=1e-7 * (1 + np.abs(wdd).max()))
        # q_ff is the desired attitude of the feed-forward thrust m r_d'' - f_g
        rd = np.asarray(traj.feedforward_state(t, M, G)[0])
        psi = np.asarray(traj.feedforward_state(t, M, G)[1])
        q_att, _ = desired_attitude(M * rd[2] + M * G * E3, psi[0])
        np.testing.assert_allclose(np.asarray(q_att), q, atol=1e-12)


def test_feedforward_rates_closed_form_on_circle():
    cfg = load("calm")
    traj = Models(cfg)
    R, w0 = 60.0, math.pi / 18
    phi = -math.atan(R * w0**2 / G)
    assert math.degrees(phi) == pytest.approx(
        -10.55, abs=0.01
    )  # the paper's reading (docs/interpretations.md)
    for t in np.linspace(0.0, 30.0, 7):
        q, wd, wdd = _ff(traj, t)
        np.testing.assert_allclose(wd, w0 * np.array([0, math.sin(phi), math.cos(phi)]), atol=1e-12)
        np.testing.assert_allclose(wdd, 0.0, atol=1e-12)
        eul = np.asarray(euler_from_quat(q))
        # a pure roll phi_d in the heading frame, heading psi_d = w0 t + pi/2
        assert eul[0] == pytest.approx(phi, abs=1e-12)
        assert abs(eul[1]) < 1e-12
        assert math.remainder(eul[2] - (w0 * t + math.pi / 2), 2 * math.pi) == pytest.approx(
            0.0, abs=1e-12
        )


# --------------------------------------------------------------------------------------
# convergence in dt


def _metrics(res):
    t = res.t
    pe = res["pos_err"]
    rms = math.sqrt(np.mean(pe[t > 20.0] ** 2))
    # the overall peak is the first command (the 60 m start error), so also the later peak
    late = res.rotor_speeds[t > 5.0].max()
    return rms, res.rotor_speeds.max(), late, res.position[-1]


@pytest.mark.parametrize("scenario", ["paper-s1", "paper-s2"])
def test_rsmc_metrics_converge_in_dt(scenario):
    out = []
    for dt in (1e-3, 5e-4):
        res = run(scenario, "turbulence.enabled=false", f"simulation.dt={dt}")
        assert res.status.ok
        out.append(_metrics(res))
    (rms1, mx1, lt1, p1), (rms2, mx2, lt2, p2) = out
    # three significant figures
    assert abs(rms1 - rms2) <= 5e-4 * abs(rms2)
    assert abs(mx1 - mx2) <= 5e-4 * abs(mx2)
    assert abs(lt1 - lt2) <= 5e-4 * abs(lt2)
    assert np.abs(p1 - p2).max() <= 5e-4 * np.linalg.norm(p2)


# --------------------------------------------------------------------------------------
# controller rate, options


def test_controller_rate_holds_command_and_still_tracks():
    # On the circle the feed-forward command is constant, so use the figure-8, where it
    # changes every step and a hold is visible.
    base = (*ON_PATH, "trajectory.kind=figure8", "simulation.duration=20")
    res = run("calm", *base, "controller.rate=100")
    assert res.status.ok
    cmd = res.rotor_commands
    n = (len(cmd) - 1) // 10 * 10
    blocks = cmd[:n].reshape(-1, 10, 4)
    assert np.all(blocks == blocks[:, :1, :])  # constant within each 10-step block
    assert np.all(np.any(blocks[1:, 0] != blocks[:-1, 0], axis=1))  # and changes between
    assert res["pos_err"].max() < 0.5 and res["att_err"].max() < 0.02
    # the error comes from the hold: every step at the same dt tracks about 10x better
    # (measured 1.0e-3 m held vs 1.0e-4 m; an earlier 100x bound rested on a logging bug
    # that showed the reference of the last controller call instead of r_d(t))
    full = run("calm", *base)
    assert full["pos_err"].max() < 0.2 * res["pos_err"].max()


def test_projected_thrust_is_f_on_body_z():
    res = run("calm", "controller.thrust=projected", "simulation.duration=20")
    assert res.status.ok
    # f = u1 - f_g from Eq. 70 written from the logged errors and xi
    xi = res.xi
    re = np.column_stack([res["ex"], res["ey"], res["ez"]])
    ve = res.velocity - np.column_stack([res["vx_d"], res["vy_d"], res["vz_d"]])
    traj = Models(res.config)
    rdd = np.array([np.asarray(traj.feedforward_state(tk, M, G)[0])[2] for tk in res.t])
    np.testing.assert_allclose(xi, ve + LAM_P * re, atol=1e-9)
    u1 = M * (rdd - LAM_P * ve - (ETA_P + DEL_P) * np.tanh(xi) - SIG_P * xi)
    f = u1 + M * G * E3
    b3 = vrotate(res.quaternion, np.tile(E3, (len(res), 1)))
    U1 = np.maximum(np.sum(f * b3, axis=1), 0.0)
    np.testing.assert_allclose(res["U1"], U1, rtol=1e-9, atol=1e-6)
    # projected differs from |f| while the attitude lags
    assert np.abs(res["U1"] - np.linalg.norm(f, axis=1)).max() > 1.0
    # and the rotors deliver U1 wherever the allocation is not clipped at zero
    cmd = res.rotor_commands
    free = cmd.min(axis=1) > 0
    assert free.mean() > 0.9
    np.testing.assert_allclose(KT * np.sum(cmd[free] ** 2, axis=1), res["U1"][free], rtol=1e-9)


def test_norm_thrust_is_norm_of_f():
    res = run("calm", "simulation.duration=20")
    xi = res.xi
    ve = res.velocity - np.column_stack([res["vx_d"], res["vy_d"], res["vz_d"]])
    traj = Models(res.config)
    rdd = np.array([np.asarray(traj.feedforward_state(tk, M, G)[0])[2] for tk in res.t])
    f = M * (rdd - LAM_P * ve - (ETA_P + DEL_P) * np.tanh(xi) - SIG_P * xi) + M * G * E3
    np.testing.assert_allclose(res["U1"], np.linalg.norm(f, axis=1), rtol=1e-9)
    # R_d^T f = [0, 0, U1]: the logged desired attitude has its body z along f
    bd = vrotate(desired_quaternions(res), np.tile(E3, (len(res), 1)))
    np.testing.assert_allclose(bd * res["U1"][:, None], f, atol=1e-6 * np.abs(f).max())


@pytest.mark.parametrize(
    ("option", "tol_on_path"),
    [("controller.w_d=numerical", 1e-3), ("controller.switch=sgn", 0.5)],
)
def test_options_run_and_track(option, tol_on_path):
    # numerical w_d: backward differences of q_d, zero on the first call, hence a small
    # start transient.  sgn: chattering (the discontinuous xi switch makes q_d jump each
    # step), which is why the paper uses tanh; it still stays near the path.
    res = run("calm", *ON_PATH, option, "simulation.duration=20")
    assert res.status.ok
    assert res["pos_err"].max() < tol_on_path
    res = run("calm", option, "simulation.duration=30")  # from the paper's start
    assert res.status.ok
    assert res["pos_err"][res.t > 20].max() < 2.0


# --------------------------------------------------------------------------------------
# bad input and divergence


@pytest.mark.parametrize(
    ("setting", "field"),
    [
        ("controller.kind=lqr", "controller.kind"),
        ("rsmc.eta_p=-1", "rsmc.eta_p"),
        ("pd.Kd_a=-0.5", "pd.Kd_a"),
        ("rsmc.lambda_a=[1.0, 2.0]", "rsmc.lambda_a"),
        ("vehicle.max_rotor_speed=200", "vehicle.max_rotor_speed"),
    ],
)
def test_bad_controller_input_is_a_config_error(setting, field, tmp_path, capsys):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load("calm", setting)
    out = tmp_path / "run"
    assert main(["run", "calm", "--out", str(out), "--quiet", "--set", setting]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadwind: error:") and field in err
    assert not out.exists()


@pytest.mark.parametrize(
    "sets",
    [("controller.kind=pd",), ("rsmc.sigma_a=1e6",)],
    ids=["pd-from-origin", "absurd-gain"],
)
def test_divergence_stops_with_time_reason_and_data(sets, tmp_path, capsys):
    cfg = load("paper-s1", *sets, "simulation.duration=10")
    res = sim.simulate(cfg)
    assert res.status.state == "diverged"
    assert 0.0 < res.status.time < 10.0 and res.status.reason
    assert len(res) >= 1 and np.isfinite(res.data).all()
    assert res.t[-1] <= res.status.time + 1e-12
    out = tmp_path / "run"
    argv = ["run", "paper-s1", "--out", str(out), "--quiet", "--format", "csv"]
    for s in (*sets, "simulation.duration=10"):
        argv += ["--set", s]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "diverged" in err and res.status.reason in err
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    assert data.shape == res.data.shape
    np.testing.assert_array_equal(data, res.data)
