"""Parameter bundles that pass into the kernels.

NamedTuples of floats, ints and fixed-size tuples of floats; numba types them
structurally, so a kernel compiled once serves every parameter value.  They hold no
arrays on purpose: touching an array member of a tuple inside a kernel costs reference
counting on every access (measured: ~200 ns per right-hand side), while tuples of floats
live in registers.  Variable-length data (the open-loop rotor schedule, the noise, the
log) pass as plain array arguments.  Schedules are padded to :data:`MAX_PIECES`.
The validated dataclasses of :mod:`quadwind.config` build these (see :mod:`quadwind.sim`).
Integer codes select models inside the hot loop; their names live in :mod:`quadwind.codes`.
"""

from __future__ import annotations

from typing import NamedTuple

MAX_PIECES = 16  # pieces of a wind schedule (padded)


class Vehicle(NamedTuple):
    """Rigid body, rotors and allocation (Table 1, Eqs. 8-13, 51)."""

    m: float  # total mass, kg
    g: float  # gravity, m/s^2
    J: tuple  # principal inertia diag, kg m^2 (3,)
    Jinv: tuple  # 1 / J (3,)
    s: tuple  # rotor positions in B, m: 4 rows of (x, y, z)
    spin: tuple  # (-1)^i rotor drag-torque sign (4,)
    kT: float  # thrust coefficient, N s^2
    kR: float  # drag-torque coefficient, N m s^2
    A: tuple  # allocation matrix, 4 rows of 4, Eq. 51
    Ainv: tuple  # its inverse, 4 rows of 4
    max_rotor_speed: float  # rad/s, inf = no limit
    tau_motor: float  # first-order motor time constant, s (0 = ideal)


class Aero(NamedTuple):
    """Aerodynamic drag force and moment (Eqs. 14-15)."""

    rho: float  # air density, kg/m^3
    C_D: float  # drag coefficient (carries the reference area), m^2
    C_M: float  # moment coefficient (carries area and arm), m^3
    scale: float  # 1 = the paper, 0 = off


class Wind(NamedTuple):
    """Mean wind (Eqs. 39-41), its schedules, and Dryden turbulence (Eqs. 42-50)."""

    enabled: bool
    z0: float  # reference height of the power law, m
    alpha: float  # shear exponent
    min_height: float  # heights below this are clamped, m
    sp_end: tuple  # speed schedule: end time of each piece, s
    sp_v0: tuple  # speed at the start of each piece, m/s
    sp_rate: tuple  # slope of each piece, m/s^2
    dir_end: tuple  # direction schedule: end times, s
    dir_v0: tuple  # direction at piece start, rad
    dir_rate: tuple  # slope, rad/s
    turb_on: bool
    law: int  # intensity law code (codes.LAW_*)
    v_mode: int  # frozen-turbulence airspeed code (codes.AIRSPEED_*)
    v_fixed: float  # airspeed for AIRSPEED_FIXED, m/s
    v_floor: float  # lower bound on that airspeed, m/s
    turb_scale: float  # multiplies all three intensities (1 = the model)


class Trajectory(NamedTuple):
    """Desired path (Eqs. 79-80 and others) chosen by code."""

    kind: int  # codes.TRAJ_*
    p: tuple  # kind-specific parameters (see kernels.trajectory)


class Control(NamedTuple):
    """Controller choice, options and gains (Tables 2 and 3)."""

    kind: int  # codes.CTRL_*
    thrust: int  # codes.THRUST_*
    wd_mode: int  # codes.WD_*
    switch: int  # codes.SWITCH_*
    hold: int  # steps between controller evaluations (1 = every step)
    Kp_p: tuple  # PD position proportional gain (3,)
    Kd_p: tuple
    Kp_a: tuple
    Kd_a: tuple
    eta_p: tuple  # RSMC position K_eta (3,)
    sigma_p: tuple
    delta_p: tuple
    lambda_p: tuple
    eta_a: tuple  # RSMC attitude K_eta (3,)
    sigma_a: tuple
    delta_a: tuple
    lambda_a: tuple
    boundary: float  # boundary-layer width of tanh(x / boundary); 1 = the paper
    open_t: object  # float64 array (k,): open-loop rotor schedule start times, s
    open_w: object  # float64 array (k, 4): open-loop rotor speeds, rad/s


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
    """Step, horizon, logging and divergence guards."""

    dt: float
    n_steps: int
    log_every: int
    max_pos_error: float  # m; beyond it the run is declared diverged
    max_rate: float  # rad/s; beyond it the run is declared diverged
