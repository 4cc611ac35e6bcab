"""Small integer codes that select models inside the numba loop, and their names.

Kernels branch on these codes instead of taking Python callables (a kernel that takes a
jitted function recompiles in every new process).
"""

CTRL_NONE = 0  # open loop: rotor speeds from a schedule
CTRL_PD = 1
CTRL_RSMC = 2
CONTROLLERS = {"none": CTRL_NONE, "pd": CTRL_PD, "rsmc": CTRL_RSMC}

THRUST_NORM = 0  # U1 = |f| (the paper, Eq. 52)
THRUST_PROJECTED = 1  # U1 = f . (R e3), f projected on the current body z axis
THRUST_MODES = {"norm": THRUST_NORM, "projected": THRUST_PROJECTED}

WD_FEEDFORWARD = 0  # w_d, w_d' of the path's feed-forward attitude, analytic
WD_NUMERICAL = 1  # backward differences of the actual q_d
WD_ZERO = 2  # w_d = w_d' = 0 (study option)
WD_MODES = {"feedforward": WD_FEEDFORWARD, "numerical": WD_NUMERICAL, "zero": WD_ZERO}

SWITCH_TANH = 0  # the paper's boundary layer
SWITCH_SGN = 1  # the ideal signum of the Lyapunov proof
SWITCHES = {"tanh": SWITCH_TANH, "sgn": SWITCH_SGN}

TRAJ_CIRCLE = 0
TRAJ_HOVER = 1
TRAJ_FIGURE8 = 2
TRAJECTORIES = {"circle": TRAJ_CIRCLE, "hover": TRAJ_HOVER, "figure8": TRAJ_FIGURE8}

LAW_NOTES = 0  # sigma/W = c1 (1/z)^0.01 - c2 (NOTES.md reading of Eqs. 45-47)
LAW_LOG = 1  # sigma_u/W = 1/ln(z/0.01), sigma_v = 0.8 sigma_u, sigma_w = 0.5 sigma_u
INTENSITY_LAWS = {"notes": LAW_NOTES, "log": LAW_LOG}

AIRSPEED_RELATIVE = 0  # |mean wind - v|, floored
AIRSPEED_MEAN_WIND = 1  # W(z), floored
AIRSPEED_FIXED = 2  # a given constant
AIRSPEED_MODES = {
    "mean-relative": AIRSPEED_RELATIVE,
    "mean-wind": AIRSPEED_MEAN_WIND,
    "fixed": AIRSPEED_FIXED,
}

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_POSITION = 2
STATUS_RATE = 3
STATUS_REASONS = {
    STATUS_OK: "ok",
    STATUS_NONFINITE: "state became non-finite",
    STATUS_POSITION: "position error exceeded simulation.max_position_error",
    STATUS_RATE: "body rate exceeded simulation.max_body_rate",
}
