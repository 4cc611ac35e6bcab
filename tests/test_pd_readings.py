"""The paper's PD under the two readings of w_d, and the filtered numerical w_d.

Linearised at hover (x axis, psi_d = 0, Table 2: Kp_p = 2, Kd_p = 8, Kp_a = 10, Kd_a = 5):
``x'' = g theta``, ``g theta_d = -Kp_p x - Kd_p x'`` (Eqs. 31, 62, 52) and
``theta'' = -Kp_a/2 (theta - theta_d) - Kd_a (theta' - w_d)`` (Eqs. 33, 34, 63).

- ``w_d`` ignores the feedback (``feedforward``, ``zero``; at hover both are 0):
  ``s^4 + 5 s^3 + 5 s^2 + 40 s + 10``, unstable (0.3213 +- 2.6726i).
- ``w_d`` is the rate of the actual ``q_d`` (``numerical``, ``w_d = theta_d'``):
  ``s^4 + 5 s^3 + 45 s^2 + 50 s + 10``, stable (-1.889 +- 6.047i, -0.964, -0.2585).
- filtered (``w_d = F(s) theta_d'``, ``F = a^2/(s^2 + 2 zeta a s + a^2)``, ``a = 1/tau``):
  ``s^2 (s^2 + 5s + 5)(s^2 + 2 zeta a s + a^2) + (5 (s^2 + 2 zeta a s + a^2) + 5 a^2 s)(8 s + 2)``.

The poles are measured from the logged error by a Prony fit (a sampled linear response
obeys an exact linear recurrence; its roots give the poles) and compared with the roots of
the polynomial of each reading; each test also checks that the other reading's polynomial
would fail, so a wrong model cannot pass.  The offsets are small enough for the response
to stay linear; the 0.3 % residual is the controller's hold (dt/2) and the backward
difference (dt/2), checked in docs/controllers.md by a delay model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ctrl_util import HOVER, run
from test_baselines import prony, rel_dist

from quadwind.kernels import attitude as att
from quadwind.kernels.quat import qmul

POLY_F = [1.0, 5.0, 5.0, 40.0, 10.0]  # w_d ignores the feedback
POLY_N = [1.0, 5.0, 45.0, 50.0, 10.0]  # w_d is the rate of the actual q_d
ZETA = 1.0 / math.sqrt(2.0)


def poly_filtered(tau: float) -> np.ndarray:
    a = 1.0 / tau
    filt = [1.0, 2.0 * ZETA * a, a * a]
    lhs = np.polymul(np.polymul([1.0, 0.0, 0.0], [1.0, 5.0, 5.0]), filt)
    rhs = np.polymul(np.polyadd(np.polymul([5.0], filt), [5.0 * a * a, 0.0]), [8.0, 2.0])
    return np.polyadd(lhs, rhs)


def _hover_pd(*sets, offset="[1e-5, 0, 5]", duration=20):
    res = run(
        *HOVER,  # the circle kernel the PD's other tests compile: the same desired point
        "controller.kind=pd",
        f"simulation.duration={duration}",
        f"initial.position={offset}",
        *sets,
    )
    assert res.status.ok
    return res


@pytest.mark.parametrize("w_d", ["feedforward", "zero"])
def test_pd_hover_poles_when_w_d_ignores_the_feedback(w_d):
    res = _hover_pd(f"controller.w_d={w_d}", duration=8)
    # the fast -5.39 pole is visible only early: fit the first 8 s
    s = prony(res.t, res["ex"])
    pred = np.roots(POLY_F)
    assert rel_dist(s, pred).max() < 0.01
    assert s.real.max() > 0.3  # growing: unstable
    # the complex pair and the fast pole tell the readings apart (the slow pole does not)
    assert np.sort(rel_dist(s, np.roots(POLY_N)))[-3:].min() > 0.5
    assert np.abs(res["ey"]).max() < 1e-12  # the y-roll loop is not excited


@pytest.mark.parametrize("axis", ["x", "y"])
def test_pd_hover_poles_when_w_d_is_the_rate_of_the_actual_q_d(axis):
    offset = "[1e-5, 0, 5]" if axis == "x" else "[0, 1e-5, 5]"
    res = _hover_pd("controller.w_d=numerical", offset=offset)
    s = prony(res.t, res[f"e{axis}"])
    pred = np.roots(POLY_N)
    assert rel_dist(s, pred).max() < 0.01  # measured 3.3e-3 (the hold and the difference)
    assert s.real.max() < 0  # stable
    assert np.sort(rel_dist(s, np.roots(POLY_F)))[-3:].min() > 0.5
    # the response is linear: a 1000 x larger offset gives the same poles
    big = _hover_pd("controller.w_d=numerical", offset=offset.replace("1e-5", "1e-2"))
    assert rel_dist(prony(big.t, big[f"e{axis}"]), pred).max() < 0.01


@pytest.mark.parametrize("tau", [0.02, 0.05])
def test_pd_hover_poles_with_the_filtered_w_d(tau):
    res = _hover_pd(
        "controller.w_d=numerical", f"controller.w_d_filter={tau}", offset="[1e-4, 0, 5]"
    )
    # the two filter poles (-36 +- 35i at tau = 0.02) have decayed by 0.5 s
    s = prony(res.t, res["ex"], t0=0.5)
    roots = np.roots(poly_filtered(tau))
    slow = roots[np.argsort(-roots.real)][:4]
    assert rel_dist(s, slow).max() < 0.01
    assert rel_dist(s, np.roots(POLY_N)).max() > 0.05  # the filter's lag is visible


def test_too_slow_a_w_d_filter_destabilises_pd():
    # the filter's delay eats the derivative action on q_d's motion: above tau = 0.067 s
    # the hover pair crosses into the right half plane (+0.564 +- 5.563i at tau = 0.1)
    roots = np.roots(poly_filtered(0.1))
    lead = roots[np.argmax(roots.real)]
    assert lead.real > 0
    res = _hover_pd("controller.w_d=numerical", "controller.w_d_filter=0.1", duration=12)
    s = prony(res.t, res["ex"], t0=4.0)
    top = s[np.argmax(s.real)]
    assert top.real == pytest.approx(lead.real, rel=0.01)
    assert abs(top.imag) == pytest.approx(abs(lead.imag), rel=0.01)


def _axis_quat(n, th):
    n = np.asarray(n, dtype=float) / np.linalg.norm(n)
    return (math.cos(th / 2),) + tuple(math.sin(th / 2) * n)


def _feed(qd_of_t, tau, n_steps, h=1e-3):
    mem = att.NUMERICAL_MEMORY
    out = []
    for k in range(n_steps):
        wd, wdd, mem = att.numerical_rates(mem, qd_of_t(k * h), k * h, tau)
        out.append((wd, wdd))
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


@pytest.mark.parametrize("f", [1.0, 8.0])
def test_filtered_rates_are_the_second_order_filter_of_the_rate(f):
    # small rotation theta0 sin(w t) about n from a tilted attitude: the rate and the
    # acceleration are F(jw) jw Theta and F(jw) (jw)^2 Theta; the rate leads by the half
    # step of its held sample (the filter updates with the new sample before it outputs)
    tau, h, th0 = 0.02, 1e-3, 1e-4
    a, w = 1.0 / tau, 2 * math.pi * f
    n, q0 = (0.3, -0.5, 0.8), _axis_quat([1, 1, 0], 0.7)
    wd, wdd = _feed(lambda t: qmul(q0, _axis_quat(n, th0 * math.sin(w * t))), tau, 6000)
    t = np.arange(6000) * h
    sel = t > 1.0
    A = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel])])
    nn = np.asarray(n) / np.linalg.norm(n)

    def phasor(y):
        c, *_ = np.linalg.lstsq(A, y[sel] @ nn, rcond=None)
        return c[1] - 1j * c[0]

    s = 1j * w
    F = a * a / (s * s + 2 * ZETA * a * s + a * a)
    Th = -1j * th0
    assert abs(phasor(wd) / (F * s * Th * np.exp(s * h / 2)) - 1) < 1e-3
    assert abs(phasor(wdd) / (F * s * s * Th) - 1) < 1e-3


def test_filtered_rates_follow_a_steady_rotation_and_bound_a_step():
    tau, h = 0.02, 1e-3
    n, q0 = (0.3, -0.5, 0.8), _axis_quat([1, 1, 0], 0.7)
    nn = np.asarray(n) / np.linalg.norm(n)
    # 1 rad/s about n for 8 s (several turns, q_d changes sign): w_d -> 1 rad/s along n
    wd, wdd = _feed(lambda t: qmul(q0, _axis_quat(n, t)), tau, 8000)
    assert np.abs(wd[-1] - nn).max() < 1e-3 and np.abs(wdd[-1]).max() < 1e-9
    # a 0.1-rad step of q_d: backward differences kick w_d' by 0.1 / h^2, the filter
    # by at most a^2 0.1 (|s^2 F| <= a^2)
    step = lambda t: _axis_quat(n, 0.1 if t >= 0.1 else 0.0)  # noqa: E731
    _wd, wdd = _feed(step, tau, 400)
    assert np.abs(wdd).max() <= 0.1 / tau**2
    _wd, raw = _feed(step, 0.0, 400)
    assert np.abs(raw).max() > 0.5 * 0.1 / h**2


@pytest.mark.parametrize(
    "sets",
    [
        ("paper-s1", "controller.thrust=projected", "controller.w_d=numerical"),
        ("paper-s2", "controller.w_d=numerical"),
    ],
    ids=["s1-projected", "s2-norm"],
)
def test_rsmc_flies_with_the_filtered_numerical_w_d(sets):
    # the raw second backward difference of q_d amplifies every step's change: diverges
    raw = run(*sets)
    assert not raw.status.ok
    res = run(*sets, "controller.w_d_filter=0.02")
    assert res.status.ok
    assert res.rotor_speeds.max() < 700.0  # no derivative kicks (raw: 1e5 rad/s)
    assert res["pos_err"][res.t > 20].max() < 100.0
