"""A fingerprint of the code that produces numbers, for caches that must not go stale.

Two caches depend on more than a version string:

- numba's on-disk cache is invalidated only when the *decorated function's own file*
  changes, not when a function it calls (or inlines) from another file does.
  :func:`refresh_numba_cache` deletes the package's cached machine code whenever the
  fingerprint of the jitted sources changes, so a kernel edit can never run stale code.
- results reused by ``quadwind reproduce`` and ``quadwind sweep`` are keyed on
  :func:`code_fingerprint`, so a code change recomputes them.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from functools import lru_cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
STAMP = "quadwind-code.stamp"


def digest(paths, root: Path | None = None) -> str:
    """A hash of the files ``paths``: their names relative to ``root`` and their bytes."""
    root = PACKAGE if root is None else root
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of every Python source file of the package."""
    return digest(PACKAGE.rglob("*.py"))


# what marks a file whose code ends up in machine code: jitted functions, and the numba
# extensions (overloads, intrinsics) they call
_JIT_MARKS = ("njit", "@overload", "@intrinsic")


def jitted_files() -> list[Path]:
    """The package's source files that hold jitted functions or numba extensions."""
    return [p for p in PACKAGE.rglob("*.py") if any(m in p.read_text() for m in _JIT_MARKS)]


@lru_cache(maxsize=1)
def jitted_fingerprint() -> str:
    """Hash of :func:`jitted_files`."""
    return digest(jitted_files())


def cache_root() -> Path:
    """quadwind's own cache directory: generated flight kernels and shipped plug-ins.

    ``QUADWIND_CACHE_DIR`` if set, else ``NUMBA_CACHE_DIR/quadwind`` if that is set, else
    ``$XDG_CACHE_HOME/quadwind`` (``~/.cache/quadwind``).
    """
    if os.environ.get("QUADWIND_CACHE_DIR"):
        return Path(os.environ["QUADWIND_CACHE_DIR"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "quadwind"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "quadwind"


def _numba_version() -> str:
    """numba's version, read from its files: ``import quadwind`` imports neither numba (0.2 s)
    nor ``importlib.metadata`` (0.05 s), so that the script can hand a command to a server
    (quadwind.cli.serve) at once."""
    spec = importlib.util.find_spec("numba")
    where = (spec.submodule_search_locations or [None])[0] if spec else None
    if where is not None:
        text = Path(where, "_version.py").read_text()  # versioneer's: the version and revision
        for line in text.splitlines():
            if line.strip().startswith('"version":'):
                return line.split(":", 1)[1].strip().strip('",')
    import numba  # an install without versioneer's file

    return numba.__version__


def refresh_numba_cache() -> None:
    """Drop the package's numba cache files if the jitted sources changed since written.

    Best effort: a read-only install (where numba caches elsewhere or not at all) is left
    alone.
    """
    try:
        key = f"{jitted_fingerprint()} numba {_numba_version()}"
        stamp = PACKAGE / "kernels" / "__pycache__" / STAMP
        if stamp.is_file() and stamp.read_text() == key:
            return
        for pat in ("*.nbi", "*.nbc"):
            for f in PACKAGE.rglob(pat):
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(key)
    except OSError:
        pass
