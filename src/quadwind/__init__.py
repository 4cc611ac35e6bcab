"""quadwind: multirotor flight in realistic wind, and controllers compared on it.

A quaternion 6-DOF model of the quadrotor of Bae & Kang (2025), a sheared, scheduled,
turbulent wind field, the paper's PD and quaternion robust sliding-mode controllers, and
an open set of models (controllers, paths, wind, turbulence, vehicles: one file each, see
:mod:`quadwind.models`), integrated with fixed-step RK4 in numba kernels.

>>> import quadwind
>>> cfg = quadwind.load("paper-s1", ["simulation.duration=1"])
>>> res = quadwind.simulate(cfg)
>>> res.status.ok
True
"""

import importlib

from .fingerprint import point_numba_cache, refresh_numba_cache
from .version import __version__

# before numba is imported: it reads NUMBA_CACHE_DIR once
point_numba_cache()
# before any kernel module is imported: numba would otherwise load machine code compiled
# from an older version of a function that a cached kernel calls or inlines
refresh_numba_cache()

# What each public name is imported from, on first use: ``import quadwind`` itself imports
# neither NumPy nor numba, so that the ``quadwind`` script can hand a command to a running
# ``quadwind serve`` (quadwind.cli.serve) in a few milliseconds.
_PUBLIC = {
    "Config": ".config",
    "ConfigError": ".config",
    "builtin_names": ".config",
    "Result": ".sim",
    "Status": ".sim",
    "load": ".sim",
    "simulate": ".sim",
    "simulate_batch": ".runs.batch",
    "read": ".tables",
    "units": ".tables",
}

__all__ = [*_PUBLIC, "__version__"]


def __getattr__(name):
    where = _PUBLIC.get(name)
    if where is None:
        raise AttributeError(f"module 'quadwind' has no attribute {name!r}")
    value = getattr(importlib.import_module(where, __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted({*globals(), *_PUBLIC})
