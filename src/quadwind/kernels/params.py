"""The parameter bundles of the plant and the loop that every model combination shares.

NamedTuples of floats, ints and fixed-size tuples of floats; numba types them structurally,
so a kernel compiled once serves every parameter value.  They hold no arrays on purpose:
touching an array member of a tuple inside a kernel costs reference counting on every
access (measured: ~200 ns per right-hand side), while tuples of floats live in registers.
Variable-length data (the noise, the log) pass as plain array arguments.

The models' own bundles (controller gains, path, wind, turbulence) are defined in the
model files under :mod:`quadwind.models`; :mod:`quadwind.sim` builds all of them from a
validated :class:`quadwind.config.Config`.
"""

from __future__ import annotations

from typing import NamedTuple


class Vehicle(NamedTuple):
    """Rigid body, rotors and allocation (Table 1, Eqs. 8-13, 51) of ``n`` rotors.

    The plant is one of these; the controller's own model of the vehicle
    (``[controller.model]``) is another, which may differ from the plant.
    """

    m: float  # total mass, kg
    g: float  # gravity, m/s^2
    J: tuple  # principal inertia diag, kg m^2 (3,)
    Jinv: tuple  # 1 / J (3,)
    s: tuple  # rotor positions in B, m: n rows of (x, y, z)
    spin: tuple  # rotor drag-torque sign of each rotor (n,): (-1)^i for the paper's quad
    kT: float  # thrust coefficient, N s^2
    kR: float  # drag-torque coefficient, N m s^2
    Ainv: tuple  # allocation (pseudo-)inverse, n rows of 4: Omega^2 = Ainv [U1, u2]
    max_rotor_speed: float  # rad/s, inf = no limit
    tau_motor: float  # first-order motor time constant, s (0 = ideal)


class Aero(NamedTuple):
    """Aerodynamic drag force and moment (Eqs. 14-15) and the rotors' drag (H-force)."""

    rho: float  # air density, kg/m^3
    C_D: float  # drag coefficient (carries the reference area), m^2
    C_M: float  # moment coefficient (carries area and arm), m^3
    scale: float  # 1 = the paper, 0 = off (body drag only)
    # the two switches are True when on and None (not False) when off: numba types None as a
    # constant, so the default kernel has no rotor-drag or Eq. 77 code at all (as runtime
    # booleans, tested in each of the four right-hand sides and the log row, they cost a few
    # per cent of a step); code outside the kernels reads them as truth values
    rotor_drag: bool | None  # the rotor-drag law is on (kd or kz nonzero)
    kd: float  # in-plane rotor drag, N per (rad/s) per (m/s)
    kz: float  # axial rotor drag (inflow), N per (rad/s) per (m/s)
    # aero.moment_divisor = "mass": Eq. 15's m_a turns the body at m_a / m (Eq. 77 as printed, a
    # hypothesis about the paper's code), not J^-1 m_a; None (off: physics) is the default
    moment_by_mass: bool | None = None
    # aero.drag_axes: Eq. 14's f_a scaled along the body's x, y, z (RotorPy's anisotropic
    # parasitic drag); the switch is None when every factor is 1, so the default kernel has no
    # such code (the factors stay a tuple so that the dead branch still types)
    anisotropic: bool | None = None
    drag_axes: tuple = (1.0, 1.0, 1.0)
    # aero.translational_lift: each rotor's thrust grows by k_h times its hub's squared in-plane
    # airspeed (RotorPy 1.2); None when k_h = 0
    lift: bool | None = None
    kh: float = 0.0  # translational lift coefficient k_h, N/(m/s)^2 per rotor


class Disturbance(NamedTuple):
    """Known injected disturbance: D_inj (E, m/s^2) and T_inj (B, rad/s^2).

    ``D_inj(t) = D0 + D1 sin(2 pi f t + phase)``, likewise T.  Used by the tests that check
    the sliding dynamics with a known bounded disturbance.
    """

    on: bool
    D0: tuple
    D1: tuple
    T0: tuple
    T1: tuple
    freq: float  # Hz
    phase: tuple  # (6,) rad


class Sim(NamedTuple):
    """Step, horizon, controller hold, logging and divergence guards."""

    dt: float
    n_steps: int
    hold: int  # steps between controller evaluations (1 = every step)
    log_every: int
    max_pos_error: float  # m; beyond it the run is declared diverged
    max_rate: float  # rad/s; beyond it the run is declared diverged
    # write the Euler-angle columns; a batch that keeps only metrics skips them (the metrics
    # do not read them, and their atan2/asin were a tenth of a step)
    angles: bool


class Layout(NamedTuple):
    """Where the models' diagnostic columns start in a log row (see :mod:`.log`)."""

    ncol: int  # columns of a row
    ctrl: int  # first column of the controller's diagnostics
    n_ctrl: int
    wind: int  # first column of the mean-wind model's diagnostics
    n_wind: int
    turb: int  # first column of the turbulence model's diagnostics
    n_turb: int
    gust: int  # first of the three gust columns (when there are gusts)
    fault: int  # first of the n rotor-effectiveness columns (when there are faults)
