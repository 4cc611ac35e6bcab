"""Per-axis gains act on their own axis: a gain of one axis leaves the others' terms as they are.

Every flight test sets equal gains on all three axes, where a term that read the wrong
axis's gain would not show.  Here each law's outputs are computed with one axis's gain
changed; only that axis's output may move, and by the gain's change times that axis's error.
"""

import numpy as np
import pytest

import quadwind
from quadwind.models.controllers.se3 import law as se3_law
from quadwind.sim import kernel_args
from quadwind.state import IQ, IV, IW, NX

BASE = {"kx": [140.0, 150.0, 160.0], "kv": [260.0, 280.0, 300.0]}
BASE |= {"kR": [250.0, 650.0, 900.0], "kW": [90.0, 210.0, 300.0]}


def _state():
    x = np.zeros(NX)
    x[0:3] = (1.0, -2.0, 7.5)  # off the path on every axis
    x[IV : IV + 3] = (0.3, -0.4, 0.2)
    q = np.array([0.98, 0.05, -0.1, 0.15])
    x[IQ : IQ + 4] = q / np.linalg.norm(q)
    x[IW : IW + 3] = (0.2, -0.1, 0.05)
    return x


def _se3(gains):
    sets = ["controller.kind=se3"] + [f"se3.{k}={v}" for k, v in gains.items()]
    a = kernel_args(quadwind.load("paper-s1", sets))
    x = _state()
    rd = ((0.0, 0.0, 5.0), (0.1, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    s = se3_law(a.cp, a.cveh, 1.0, x, rd, (0.1, 0.0, 0.0), a.mem0)
    ex = x[0:3] - np.array(rd[0])
    ev = x[IV : IV + 3] - np.array(rd[1])
    return np.array(s.f), np.array(s.u2), ex, ev


@pytest.mark.parametrize("gain", ["kx", "kv"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_se3_position_gain_of_one_axis_moves_only_that_axis_of_the_force(gain, axis):
    Fd, _, ex, ev = _se3(BASE)
    changed = {k: list(v) for k, v in BASE.items()}
    changed[gain][axis] *= 1.5
    Fd2, _, _, _ = _se3(changed)
    others = [i for i in range(3) if i != axis]
    np.testing.assert_array_equal(Fd2[others], Fd[others])
    err = (ex if gain == "kx" else ev)[axis]
    assert Fd2[axis] - Fd[axis] == pytest.approx(-0.5 * BASE[gain][axis] * err, rel=1e-9)


@pytest.mark.parametrize("gain", ["kR", "kW"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_se3_attitude_gain_of_one_axis_moves_only_that_axis_of_the_moment(gain, axis):
    _, M, _, _ = _se3(BASE)
    changed = {k: list(v) for k, v in BASE.items()}
    changed[gain][axis] *= 1.5
    _, M2, _, _ = _se3(changed)
    others = [i for i in range(3) if i != axis]
    np.testing.assert_array_equal(M2[others], M[others])
    assert abs(M2[axis] - M[axis]) > 1e-6
