"""Numba kernels: all of quadwind's physics, written once.

Plain floats, float64 arrays and NamedTuples only; no I/O, no classes.  Each module's
docstring names the equations of Bae & Kang (2025) that it implements, and a line that
implements a term carries ``# Eq. (n)``.  ``docs/equations.md`` maps equation -> function
-> test.
"""

from ..fingerprint import refresh_numba_cache

# before any kernel module is imported: numba would otherwise load machine code compiled
# from an older version of a function that a cached kernel calls or inlines
refresh_numba_cache()
