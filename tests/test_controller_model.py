"""The controller's own model of the vehicle (``[controller.model]``): what the laws believe.

At the hover point with zero error the RSMC commands exactly the weight it believes in,
``U1 = m_model g``; the plant then accelerates by ``(m_model / m - 1) g``.  These are exact
consequences of the laws, so they test that the laws read the model and the dynamics the plant.
"""

import math

import numpy as np
import pytest
from ctrl_util import HOVER

import quadwind

G = 9.81
HOVER = [
    "controller.kind=rsmc",
    # the hover point on the circle model (R = 0): the kernel the RSMC's other tests compile
    *HOVER[1:],
    "simulation.duration=0.2",
    "initial.position=[0, 0, 5]",
    "simulation.log_every=1",
]


def _fly(*sets):
    res = quadwind.simulate(quadwind.load("hover", HOVER + list(sets)))
    assert res.status.ok
    return res


@pytest.mark.parametrize("model_mass", [135.0, 162.0])
def test_the_controller_commands_the_weight_it_believes(model_mass):
    res = _fly("vehicle.mass=162", f"controller.model.mass={model_mass}")
    assert res["U1"][0] == pytest.approx(model_mass * G, rel=1e-14)
    # the plant (162 kg) meets that thrust: its initial vertical acceleration
    a0 = (res["vz"][1] - res["vz"][0]) / (res.t[1] - res.t[0])
    assert a0 == pytest.approx((model_mass / 162.0 - 1.0) * G, rel=1e-6, abs=1e-9)


def test_by_default_the_controller_knows_the_plant():
    res = _fly("vehicle.mass=162")
    assert res["U1"][0] == pytest.approx(162.0 * G, rel=1e-14)
    assert np.abs(res["z"] - 5.0).max() < 1e-12  # exact hover: no error, nothing moves


def test_the_model_inertia_and_rotor_coefficients_reach_the_allocation():
    # a controller that believes a larger kT asks for slower rotors: Omega^2 = U1 / (4 kT)
    res = _fly("controller.model.kT=0.0094")
    hover = math.sqrt(135.0 * G / (4 * 0.0094))
    np.testing.assert_allclose(res.rotor_commands[0], hover, rtol=1e-12)


def test_dispersions_move_the_plant_and_not_the_controllers_model():
    cfg = quadwind.load("hover", HOVER).replace(
        **{"dispersions.vehicle.mass": {"uniform": [120.0, 150.0]}}
    )
    b = quadwind.simulate_batch(cfg, 6, seed=3, keep_timeseries=True, keep_every=1, threads=1)
    masses = b.metrics["vehicle.mass"]
    assert np.ptp(masses) > 5.0
    for r, m in zip(b.timeseries, masses, strict=True):
        assert r.config.vehicle.mass == m and r.config.controller.model.mass == 135.0
        assert r["U1"][0] == pytest.approx(135.0 * G, rel=1e-14)
