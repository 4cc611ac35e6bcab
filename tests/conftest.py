"""Test-session setup: keep the tests' own numba caches in step with the package's code.

Some tests define ``@njit(cache=True)`` helpers that call the package's kernels; numba
would not notice a change in those kernels and could run stale machine code.
"""

import hashlib
from pathlib import Path

import quadwind.kernels  # noqa: F401  (refreshes the package's own cache first)
from quadwind.fingerprint import code_fingerprint

_HERE = Path(__file__).resolve().parent


def _refresh_test_caches() -> None:
    tests = sorted(_HERE.glob("*.py"))
    key = code_fingerprint() + hashlib.sha256(b"".join(p.read_bytes() for p in tests)).hexdigest()
    stamp = _HERE / "__pycache__" / "quadwind-tests.stamp"
    try:
        if stamp.is_file() and stamp.read_text() == key:
            return
        for pat in ("*.nbi", "*.nbc"):
            for f in (_HERE / "__pycache__").glob(pat):
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(key)
    except OSError:
        pass


_refresh_test_caches()
