"""quadwind: quadrotor flight in realistic wind, and controllers compared on it.

A quaternion 6-DOF model of the quadrotor of Bae & Kang (2025), a sheared, scheduled,
Dryden-turbulent wind field, a PD baseline and the quaternion robust sliding-mode
controller, integrated with fixed-step RK4 in numba kernels.

>>> import quadwind
>>> cfg = quadwind.load("paper-s1", ["simulation.duration=1"])
>>> res = quadwind.simulate(cfg)
>>> res.status.ok
True
"""

from .config import Config, ConfigError, builtin_names, load
from .sim import Result, Status, simulate

__version__ = "0.1.0"

__all__ = [
    "Config",
    "ConfigError",
    "Result",
    "Status",
    "builtin_names",
    "load",
    "simulate",
    "simulate_batch",
    "__version__",
]


def __getattr__(name):
    # the batch runner pulls in threads and metrics; import it when asked for
    if name == "simulate_batch":
        from .batch import simulate_batch

        return simulate_batch
    raise AttributeError(f"module 'quadwind' has no attribute {name!r}")
