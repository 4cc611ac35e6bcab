"""Memory estimates, checked before work starts.

A flight's log is a float64 array of ``rows x columns`` (``rows = steps // log_every + 1``);
it is allocated whole before the kernel runs.  :func:`check_log` refuses a log that does
not fit in the memory available (or in an explicit limit, ``--max-memory``) with a line
that says how much it needs and how to thin it, instead of a NumPy MemoryError after the
other allocations.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from .schema import ConfigError, whole_number

#: Fraction of the available memory one command may plan to use.
SHARE = 0.8
_UNITS = {"": 1, "B": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
_MAX_SIZE = 2**62


def available() -> int | None:
    """Bytes of memory available now (Linux ``MemAvailable``; else free pages), or None."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def parse_size(text: str, what: str = "--max-memory") -> int:
    """``"512M"``, ``"2G"``, ``"1.5GiB"`` or a number of bytes, as bytes."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([KMGT]?)(i?B)?\s*", str(text), re.IGNORECASE)
    if not m:
        raise ConfigError(f"{what} {text}: must be a size like 512M, 2G or a number of bytes")
    n = float(m.group(1)) * _UNITS[m.group(2).upper()]
    # the limit is whole bytes: a fraction of one rounds to a limit of 0, which nothing fits
    if n < 1:
        raise ConfigError(f"{what} {text}: must be at least 1 byte (e.g. 512M, 2G)")
    # a float that overflowed (400 digits) is inf; byte counts stay well inside an int64
    if not n < _MAX_SIZE:
        raise ConfigError(
            f"{what} {text}: too large; must be less than {_MAX_SIZE // _UNITS['T']}T (2**62 bytes)"
        )
    return int(n)


def fmt(n: float) -> str:
    """Bytes in words: ``27.0 GiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover


def budget(max_memory: int | None = None) -> tuple[int | None, str]:
    """The bytes a command may use and where that number comes from."""
    if max_memory is not None:
        what = "a whole number of bytes >= 1, e.g. 2**30"
        n = whole_number("max_memory", max_memory, what)  # int("1G") was a bare ValueError
        if n < 1:
            raise ConfigError(f"max_memory = {max_memory!r}: must be {what}")
        return n, "--max-memory"
    avail = available()
    if avail is None:
        return None, ""
    return int(avail * SHARE), f"{SHARE:.0%} of the memory available"


def check_log(
    rows: int,
    cols: int,
    copies: int = 1,
    max_memory: int | None = None,
    log_every: int = 1,
    what: str = "the flight log",
    fix: str | None = None,
) -> int:
    """Refuse a log of ``rows x cols`` float64 (times ``copies``) that does not fit.

    The message says how much it needs and ``fix`` (default: the ``simulation.log_every``
    that would fit).  Returns the estimate in bytes.
    """
    need = rows * cols * 8 * copies
    limit, where = budget(max_memory)
    if limit is not None and need > limit:
        thin = -(-need // limit)  # the factor log_every must grow by, at least
        fix = fix or (
            f"log fewer rows with --set simulation.log_every={log_every * thin} (or more), "
            "or shorten the flight"
        )
        raise ConfigError(
            f"{what} needs {fmt(need)} ({rows:,} rows x {cols} columns x 8 bytes"
            + (f" x {copies} threads" if copies > 1 else "")
            + f"), more than {fmt(limit)} ({where}); {fix}"
        )
    return need
