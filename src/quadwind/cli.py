"""Command-line interface: ``quadwind run | scenario | wind | reproduce | plot | batch | sweep``.

Errors in the input (unknown key, bad value, unparsable file) print one line naming the
problem and exit with status 2, before anything is written.  A run that diverges keeps
its data, prints when and why, and exits with status 3.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .config import ConfigError

EXIT_INPUT = 2
EXIT_DIVERGED = 3


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "config", help="built-in scenario id (see 'quadwind scenario list') or TOML file"
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one config value (repeatable), e.g. --set controller.kind=pd",
    )
    p.add_argument("--seed", type=int, default=None, help="shorthand for --set simulation.seed=N")


def _load(args):
    from .config import load

    sets = list(args.sets)
    if getattr(args, "seed", None) is not None:
        if args.seed < 0:
            raise ConfigError(f"--seed {args.seed}: must be >= 0")
        sets.append(f"simulation.seed={args.seed}")
    return load(args.config, sets)


def cmd_run(args) -> int:
    from .output import check_out, write_run
    from .sim import simulate

    if args.format not in ("parquet", "csv"):
        raise ConfigError(f"--format {args.format}: allowed: parquet, csv")
    cfg = _load(args)
    check_out(args.out, args.force)  # before the flight, not after it
    res = simulate(cfg)
    write_run(Path(args.out), res, fmt=args.format, force=args.force)
    if not args.quiet:
        print(
            f"{cfg.scenario.name}: {len(res)} rows, {cfg.simulation.duration:g} s simulated in "
            f"{res.wall_time:.3f} s, status {res.status} -> {args.out}"
        )
    if not res.status.ok:
        print(f"quadwind: run {res.status}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


def cmd_scenario(args) -> int:
    from .config import builtin_names, builtin_text, load

    if args.action == "list":
        for name in builtin_names():
            cfg = load(name)
            print(f"{name:22s} {cfg.scenario.description}")
        return 0
    if not args.name:
        raise ConfigError("scenario show: name a built-in scenario, e.g. paper-s1")
    sys.stdout.write(builtin_text(args.name))
    return 0


def cmd_wind(args) -> int:
    from .windrun import run_wind_cli

    return run_wind_cli(args)


def cmd_reproduce(args) -> int:
    from .reproduce import run_reproduce_cli

    return run_reproduce_cli(args)


def cmd_plot(args) -> int:
    from .reproduce import run_plot_cli

    return run_plot_cli(args)


def cmd_batch(args) -> int:
    from .batch import run_batch_cli

    return run_batch_cli(args)


def cmd_sweep(args) -> int:
    from .sweep import run_sweep_cli

    return run_sweep_cli(args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="quadwind",
        description="Quadrotor flight in realistic wind (Bae & Kang 2025 reproduction).",
    )
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="fly one scenario and write its time series")
    _add_config_args(p)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--format", default="parquet", help="parquet (default) or csv")
    p.add_argument("--force", action="store_true", help="replace an existing --out directory")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("scenario", help="list or print the built-in scenarios")
    p.add_argument("action", choices=["list", "show"])
    p.add_argument("name", nargs="?")
    p.set_defaults(func=cmd_scenario)

    p = sub.add_parser("wind", help="sample a scenario's wind at a fixed point")
    _add_config_args(p)
    p.add_argument("--height", type=float, default=5.0, help="height z, m (default 5)")
    p.add_argument("--duration", type=float, default=None, help="s (default: the scenario's)")
    p.add_argument("--dt", type=float, default=None, help="sample step, s (default: scenario's)")
    p.add_argument("--out", required=True)
    p.add_argument("--force", action="store_true")
    p.add_argument("--no-figure", action="store_true", help="skip the Figure-3-style plot")
    p.set_defaults(func=cmd_wind)

    p = sub.add_parser("reproduce", help="reproduce the paper: runs, figures, metrics, report")
    p.add_argument("--out", default="quadwind-reproduce", help="output directory")
    p.add_argument("--quick", action="store_true", help="reduced version for CI (< 1 min)")
    p.add_argument("--force", action="store_true", help="replace an existing report")
    p.add_argument("--jobs", type=int, default=0, help="parallel runs (0 = all cores)")
    p.add_argument("--seed", type=int, default=1, help="default seed of the headline runs")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("plot", help="redraw the figures of a reproduce directory")
    p.add_argument("dir")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("batch", help="Monte-Carlo: N seeded (and dispersed) runs in parallel")
    _add_config_args(p)
    p.add_argument("--runs", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--threads", type=int, default=0, help="0 = all cores")
    p.add_argument("--keep-timeseries", action="store_true")
    p.add_argument("--keep-every", type=int, default=100, help="decimation of kept series")
    p.add_argument("--force", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("sweep", help="a robustness study on Dask (resumable)")
    p.add_argument("study", help="study TOML file or built-in study id")
    p.add_argument("--out", required=True)
    p.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of a Dask scheduler")
    p.add_argument("--workers", type=int, default=0, help="local cluster workers (0 = cores)")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--force", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_sweep)
    return ap


def main(argv: list[str] | None = None) -> int:
    import shlex

    from .output import COMMAND

    ap = build_parser()
    args = ap.parse_args(argv)
    COMMAND[0] = shlex.join(["quadwind", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"quadwind: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("quadwind: interrupted", file=sys.stderr)
        return 130
