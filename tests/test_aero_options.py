"""RotorPy's translational lift and anisotropic body drag (``aero.translational_lift``,
``aero.drag_axes``) against RotorPy's equations written out here in NumPy.

The exact solution checked is the steady hover of the ``hummingbird`` preset in a 10 m/s
horizontal wind: the pitch and the common rotor speed at which RotorPy's force balance
(``Multirotor.compute_body_wrench``: parasitic drag ``-|V| diag(c_D) V``, the rotors'
H-force and inflow drag ``-Omega diag(k_d, k_d, k_z) v_i`` and the translational lift
``k_h (v_ix^2 + v_iy^2)``) is zero, found by scipy; quadwind's right-hand side at that state
must accelerate the vehicle by nothing.
"""

import math

import numpy as np
import pytest
from scipy.optimize import fsolve

import quadwind
from quadwind.kernels.dynamics import rhs_into
from quadwind.kernels.rotors import rotor_drag, translational_lift
from quadwind.sim import kernel_args
from quadwind.state import IQ, IW, NX

# RotorPy's hummingbird_params.py
M, G = 0.5, 9.81
K_ETA, K_D, K_Z, K_H = 5.57e-6, 1.19e-4, 2.32e-4, 3.39e-3
# the preset's C_D = 8.1633e-3 m^2 is 2 c_Dx / rho rounded: RotorPy's c_Dx = 0.5e-2 to 2e-6
C_DX = 0.5 * 1.225 * 8.1633e-3
C_D_ROTORPY = (C_DX, C_DX, 2.0 * C_DX)
WIND = 10.0


def _pitch(th):
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rotorpy_trim(k_h, c_d):
    """Pitch (rad) and rotor speed (rad/s) of RotorPy's force balance in the wind."""

    def residual(p):
        th, om = p
        R = _pitch(th)
        va = R.T @ (-np.array([WIND, 0.0, 0.0]))  # body airspeed: R^T (v - wind), v = 0
        drag = -np.linalg.norm(va) * np.diag(c_d) @ va
        h = 4.0 * (-om * np.diag([K_D, K_D, K_Z]) @ va)
        thrust = 4.0 * (K_ETA * om**2 + k_h * (va[0] ** 2 + va[1] ** 2))
        f = R @ (np.array([0.0, 0.0, thrust]) + h + drag) - np.array([0.0, 0.0, M * G])
        return [f[0], f[2]]

    th, om = fsolve(residual, [-0.5, 500.0], xtol=1e-13)
    return th, om


def _accelerations(sets, th, om):
    cfg = quadwind.load(
        "hover",
        ["vehicle.preset=hummingbird", "aero.scale=1", "turbulence.enabled=false", *sets],
    )
    a = kernel_args(cfg)
    x = np.zeros(NX)
    x[2] = 5.0
    x[IQ : IQ + 4] = (math.cos(th / 2), 0.0, math.sin(th / 2), 0.0)
    out = np.empty(NX)
    O2 = np.full(len(a.veh.spin), om * om)
    rhs_into(x, 0.0, O2, a.veh, a.aero, (WIND, 0.0, 0.0), (0.0, 0.0, 0.0), a.dist, out)
    return out[3:6], out[IW : IW + 3]


@pytest.mark.parametrize(
    ("sets", "k_h", "c_d", "pitch_deg", "speed"),
    [
        # the preset: RotorPy's current model (translational lift, c_Dz = 2 c_Dx)
        ([], K_H, C_D_ROTORPY, -31.7, 532.0),
        # both terms off: the isotropic in-plane drag that the preset had before
        (
            ["aero.translational_lift=0", "aero.drag_axes=[1, 1, 1]"],
            0.0,
            (C_DX,) * 3,
            -33.3,
            572.0,
        ),
    ],
)
def test_hummingbird_hovers_in_wind_where_rotorpys_forces_balance(sets, k_h, c_d, pitch_deg, speed):
    th, om = _rotorpy_trim(k_h, c_d)
    assert math.degrees(th) == pytest.approx(pitch_deg, abs=0.05)
    assert om == pytest.approx(speed, abs=0.5)
    lin, ang = _accelerations(sets, th, om)
    np.testing.assert_allclose(lin, 0.0, atol=1e-10 * G)
    np.testing.assert_allclose(ang, 0.0, atol=1e-9)
    # and the balance is a sharp one: 1 % more rotor speed climbs
    lin_up, _ = _accelerations(sets, th, 1.01 * om)
    assert lin_up[2] > 0.1


def test_the_vertical_drag_factor_moves_the_steady_tilt():
    # the docs' old claim "the tilt depends on the in-plane drag alone" holds only roughly:
    # the wind meets a tilted body partly along its z axis
    th_iso, _ = _rotorpy_trim(0.0, (C_DX,) * 3)
    th_aniso, _ = _rotorpy_trim(0.0, C_D_ROTORPY)
    assert abs(math.degrees(th_aniso - th_iso)) > 0.3
    lin, _ = _accelerations(
        ["aero.translational_lift=0"], th_iso, _rotorpy_trim(0.0, C_D_ROTORPY)[1]
    )
    assert np.abs(lin).max() > 1e-3  # the isotropic trim does not balance the anisotropic body


def test_translational_lift_per_hub_matches_rotorpys_form_on_a_turning_body():
    rng = np.random.default_rng(7)
    for _ in range(20):
        s = tuple(tuple(rng.uniform(-0.3, 0.3, 3)) for _ in range(4))
        w = tuple(rng.uniform(-5, 5, 3))
        Wb = tuple(rng.uniform(-10, 10, 3))
        f, m = translational_lift(w, Wb, s, K_H)
        F = np.zeros(3)
        Mo = np.zeros(3)
        for r in s:
            v = np.cross(w, r) - np.array(Wb)  # the hub's airspeed: RotorPy's local airspeed
            fi = np.array([0.0, 0.0, K_H * (v[0] ** 2 + v[1] ** 2)])
            F += fi
            Mo += np.cross(r, fi)
        np.testing.assert_allclose(f, F, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(m, Mo, rtol=1e-12, atol=1e-15)


def test_translational_lift_enters_the_logged_disturbance():
    # the preset flown open loop (the combination of the preset's hover test) in a uniform
    # 5 m/s wind along E x: at t = 0 the level body rests, every hub meets 5 m/s in its
    # plane, the wind has no z component in B, so D_z (Eq. 27, every aerodynamic effect) is
    # the four rotors' lift over the mass alone, and the body's own drag f_a has no z part
    sets = ["vehicle.preset=hummingbird", "simulation.duration=0.01", "wind.enabled=true"]
    sets += ["wind.speed=5", "wind.alpha=0", "turbulence.enabled=false", "aero.scale=1"]
    res = quadwind.simulate(quadwind.load("hover", sets))
    assert res["D_z"][0] == pytest.approx(4 * K_H * 5.0**2 / M, rel=1e-12)
    assert res["fa_z"][0] == 0.0 and res["fa_x"][0] > 0.0  # the wind pushes along +x


def test_rotor_drag_and_lift_share_the_hub_airspeed():
    # the same hub velocity feeds both laws: with k_d = k_z = k and a body at rest in a pure
    # in-plane wind, the H-force magnitude is Omega k |W| and the lift k_h |W|^2 per rotor
    s = ((0.1, 0.1, 0.0), (0.1, -0.1, 0.0), (-0.1, -0.1, 0.0), (-0.1, 0.1, 0.0))
    Wb = (3.0, 4.0, 0.0)
    f_r, _ = rotor_drag((0.0, 0.0, 0.0), Wb, np.full(4, 100.0), False, s, 1e-4, 1e-4)
    f_l, _ = translational_lift((0.0, 0.0, 0.0), Wb, s, K_H)
    assert math.hypot(f_r[0], f_r[1]) == pytest.approx(4 * 100.0 * 1e-4 * 5.0)
    assert f_l[2] == pytest.approx(4 * K_H * 25.0)
