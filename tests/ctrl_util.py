"""Helpers for the controller tests: runs, a probe of the controller kernel, the sliding laws.

The probe evaluates the plant (:func:`quadwind.kernels.dynamics.rhs`) and the controller
kernel at logged states, so that derivatives of the sliding variables can be *measured* by
central differences along the true vector field instead of taken from the controller's own
derivation.
"""

from __future__ import annotations

import math

import numpy as np
from kern import Models, qconj, qmul, rotmat

from quadwind import config as qconfig
from quadwind import sim

E3 = np.array([0.0, 0.0, 1.0])

# The hover scenario flown on the circle model with R = 0 and omega0 = 0: the same desired
# point, heading and (zero) derivatives, exactly; the controllers' circle kernels, which the
# on-path tests compile anyway, then serve these tests too (a kernel per model combination
# is most of the suite's time)
HOVER = ("hover", "trajectory.kind=circle", "trajectory.radius=0", "trajectory.omega=0")

# A known bounded injected disturbance, inside the RSMC's delta bounds
# (|D_i| <= 0.2 m/s^2, |T_i| <= 0.5 rad/s^2), with a different phase on every axis.
DISTURBANCE_SETS = [
    "disturbance.enabled=true",
    "disturbance.D0=[0.1, -0.05, 0.05]",
    "disturbance.D1=[0.05, 0.08, 0.05]",
    "disturbance.T0=[0.2, -0.1, 0.1]",
    "disturbance.T1=[0.1, 0.2, 0.15]",
    "disturbance.frequency=0.5",
    "disturbance.phase=[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]",
]


def load(base: str, *sets: str) -> qconfig.Config:
    """A validated config from a built-in id and ``section.key=value`` overrides."""
    return sim.load(base, list(sets))


def run(base: str, *sets: str) -> sim.Result:
    """Fly ``base`` with the overrides and return the result."""
    return sim.simulate(load(base, *sets))


def states(res: sim.Result) -> np.ndarray:
    """Logged states ``x_k`` (N, 13) in the layout of :mod:`quadwind.state`."""
    j = res.columns.index("x")
    return np.ascontiguousarray(res.data[:, j : j + 13])


def switch(z: np.ndarray, mode: str = "tanh", boundary: float = 1.0) -> np.ndarray:
    """The boundary-layer function of the laws, written from its definition."""
    if mode == "sgn":
        return np.sign(z)
    return np.tanh(z / boundary)


def sliding_law(z, eta, sigma, delta, mode="tanh", boundary=1.0) -> np.ndarray:
    """Undisturbed sliding dynamics ``-K_eta s(z) - K_sigma z - K_delta s(z)`` (Eqs. 66, 74)."""
    z = np.asarray(z, dtype=float)
    s = switch(z, mode, boundary)
    return -np.asarray(eta) * s - np.asarray(sigma) * z - np.asarray(delta) * s


def k_eff(eta, sigma, delta) -> float:
    """Smallest linear damping of the tanh law inside its boundary layer ``|z_i| <= 1``.

    ``tanh(z)/z`` decreases in ``|z|``, so ``z tanh z >= tanh(1) z^2`` for ``|z| <= 1`` and
    ``z . law(z) <= -(K_sigma + (K_eta + K_delta) tanh 1) |z|^2``.  The minimum over the
    axes is taken so the bound holds for per-axis gains.
    """
    eta, sigma, delta = (np.broadcast_to(np.asarray(a, float), (3,)) for a in (eta, sigma, delta))
    return float(np.min(sigma + (eta + delta) * math.tanh(1.0)))


def transport_term(qd, qd_dot, q, wd, lambda_a) -> np.ndarray:
    """Extra term in ``zeta'`` when ``w_d`` is not the body rate of the actual ``q_d``.

    With ``Omega_d = 2 vec(q_d* (x) q_d')`` the true rate of ``q_d`` and
    ``eps = R_e^T (w_d - Omega_d)``, differentiating Eq. (72) gives
    ``zeta' = law + T + eps x (R_e^T w_d) + La/2 sgn(p0) (p0 I + [p]x) eps``:
    ``p' = 1/2 (p0 I + [p]x)(w_e + eps)`` and ``(R_e^T)' = -[w_e + eps]x R_e^T``.  The
    term vanishes when ``q_d`` follows the path's feed-forward attitude.
    """
    omd = 2.0 * np.asarray(qmul(qconj(qd), qd_dot))[1:]
    qe = np.asarray(qmul(qconj(qd), q))
    Re = np.asarray(rotmat(qe))
    p0, p = qe[0], qe[1:]
    eps = Re.T @ (wd - omd)
    sp0 = -1.0 if p0 < 0.0 else 1.0
    return np.cross(eps, Re.T @ wd) + 0.5 * np.asarray(lambda_a) * sp0 * (
        p0 * eps + np.cross(p, eps)
    )


# ---- vectorised quaternion algebra (rows of arrays), written from the definitions of
# ---- state.py so that checks on logged data do not go through the kernels


def vqmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of rows ``a (x) b`` (scalar first)."""
    a0, av = a[..., :1], a[..., 1:]
    b0, bv = b[..., :1], b[..., 1:]
    s = a0 * b0 - np.sum(av * bv, axis=-1, keepdims=True)
    v = a0 * bv + b0 * av + np.cross(av, bv)
    return np.concatenate([s, v], axis=-1)


def vqconj(q: np.ndarray) -> np.ndarray:
    """Conjugate of rows."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def vrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q) v`` for rows (body to earth)."""
    zero = np.zeros(v.shape[:-1] + (1,))
    return vqmul(vqmul(q, np.concatenate([zero, v], axis=-1)), vqconj(q))[..., 1:]


def vrotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q)^T v`` for rows."""
    return vrotate(vqconj(q), v)


def vquat_from_euler(eul: np.ndarray) -> np.ndarray:
    """``q`` of ``R = Rz(psi) Ry(theta) Rx(phi)`` (Eq. 22) for rows ``[phi, theta, psi]``."""
    h = 0.5 * np.asarray(eul)
    n = h.shape[:-1]
    qx = np.stack([np.cos(h[..., 0]), np.sin(h[..., 0]), np.zeros(n), np.zeros(n)], axis=-1)
    qy = np.stack([np.cos(h[..., 1]), np.zeros(n), np.sin(h[..., 1]), np.zeros(n)], axis=-1)
    qz = np.stack([np.cos(h[..., 2]), np.zeros(n), np.zeros(n), np.sin(h[..., 2])], axis=-1)
    return vqmul(vqmul(qz, qy), qx)


def sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip rows of a quaternion series so that consecutive rows have a positive dot."""
    q = q.copy()
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0.0:
            q[k] = -q[k]
    return q


def desired_quaternions(res: sim.Result) -> np.ndarray:
    """``q_d`` rebuilt from the logged desired Euler angles, sign-continuous in time."""
    return sign_continuous(vquat_from_euler(res.desired_euler))


def vtransport_term(qd, qd_dot, q, wd, lambda_a) -> np.ndarray:
    """Row-wise :func:`transport_term`."""
    omd = 2.0 * vqmul(vqconj(qd), qd_dot)[:, 1:]
    qe = vqmul(vqconj(qd), q)
    p0, p = qe[:, :1], qe[:, 1:]
    eps = vrotate_inv(qe, wd - omd)
    rwd = vrotate_inv(qe, wd)
    sp0 = np.where(p0 < 0.0, -1.0, 1.0)
    return np.cross(eps, rwd) + 0.5 * np.asarray(lambda_a) * sp0 * (p0 * eps + np.cross(p, eps))


class Probe(Models):
    """The kernels of one config, evaluated at arbitrary states and times."""

    def __init__(self, cfg: qconfig.Config):
        super().__init__(cfg)
        self.turb = np.zeros(3)

    def xdot(self, x, t, omega):
        """Plant derivative for rotor speeds ``omega`` (aero off or held turbulence zero)."""
        return self.rhs(x, t, np.asarray(omega, dtype=float) ** 2, self.turb)

    def aux_rate(self, x, t, omega, h=1e-6):
        """``(aux(x, t), d/dt aux)`` along the closed-loop flow, by central differences.

        The controller is re-evaluated at ``x +- h x'``, ``t +- h`` with ``x'`` the plant
        derivative under the held command ``omega``, so that the dependence of ``q_d`` on
        the state (through ``u1``) is differentiated too.
        """
        xd = self.xdot(x, t, omega)
        _, a0 = self.controller(x, t)
        _, ap = self.controller(x + h * xd, t + h)
        _, am = self.controller(x - h * xd, t - h)
        return a0, {n: (ap[n] - am[n]) / (2.0 * h) for n in a0}
