"""What the bench scripts that profile one scenario share: its arguments, and loading it."""

from __future__ import annotations

import sys


def add_arguments(ap) -> None:
    """``SCENARIO`` (paper-s1 by default) and repeatable ``--set KEY=VALUE``."""
    ap.add_argument("scenario", nargs="?", default="paper-s1")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")


def load(prog: str, scenario: str, sets: list[str]):
    """The validated config, or ``None`` after one line on stderr (the caller exits 2)."""
    import quadwind

    try:
        return quadwind.load(scenario, sets)
    except quadwind.ConfigError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return None


def counts_ok(prog: str, **counts: int) -> bool:
    """Whether every ``--name N`` is at least 1; else one line on stderr for the first."""
    for name, n in counts.items():
        if n < 1:
            flag = name.replace("_", "-")
            print(f"{prog}: error: --{flag} {n}: must be at least 1", file=sys.stderr)
            return False
    return True
