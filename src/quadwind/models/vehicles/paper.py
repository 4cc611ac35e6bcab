"""The paper's quadrotor layout (Eqs. 4-8; docs/equations.md).

Figure 1 is missing from the extraction; ``J = diag(4 m_r a^2, 4 m_r b^2, 4 m_r (a^2 + b^2))``
(Eq. 8) puts the rotors at ``|y| = a`` (``vehicle.a``), ``|x| = b`` (``vehicle.b``): rotor 1
front-right, numbered counter-clockwise seen from above, ``s_1 = [b, -a, 0]``,
``s_2 = [b, a, 0]``, ``s_3 = [-b, a, 0]``, ``s_4 = [-b, -a, 0]``, drag-torque signs ``(-1)^i``
(Eq. 13: rotors 1 and 3 give ``-kR Omega^2``).
"""

from __future__ import annotations

from .. import Geometry, register


def build(ctx, section):
    v = ctx.config.vehicle
    a, b = float(v.a), float(v.b)
    positions = ((b, -a, 0.0), (b, a, 0.0), (-b, a, 0.0), (-b, -a, 0.0))
    spin = tuple((-1.0) ** (i + 1) for i in range(4))  # Eq. (13)
    return positions, spin


MODEL = register(
    Geometry(name="paper", build=build, doc="the paper's quad: rotors at [+-b, +-a, 0] (Eq. 8)")
)
