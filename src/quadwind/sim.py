"""``simulate(config) -> Result``: the friendly layer around the flight kernel.

:func:`~quadwind.bundles.kernel_args` (:mod:`quadwind.bundles`, whose names this module
gives too) turns a validated :class:`~quadwind.config.Config` into the parameter bundles of
the plant and of the selected models, the log layout and the initial state; :func:`run_kernel`
flies them with the compiled kernel of the model combination (:mod:`quadwind.dispatch`) and
its controller law compiled alone (:mod:`quadwind.address`).
"""

from __future__ import annotations

import math
import numbers
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import address, plugins
from . import metrics as metrics_mod
from .bundles import (  # noqa: F401  (the friendly layer's names: sim.kernel_args, ...)
    KernelArgs,
    _f3,
    build_aero,
    build_disturbance,
    build_faults,
    build_gusts,
    build_model,
    build_model_vehicle,
    build_sensing,
    build_sim,
    build_vehicle,
    check,
    check_memory,
    check_replay_memory,
    columns,
    freeze_model,
    geometry,
    hover_speed,
    inertia,
    initial_state,
    kernel_args,
    layout,
    load,
    model_config,
    model_sets,
    n_log_rows,
    sensor_rng,
    turbulence_noise,
    turbulence_rng,
)
from .config import Config, ConfigError, config_hash  # noqa: F401  (sim.config_hash)
from .dispatch import (
    announce_if_compiling,
    by_address,
    compile_guard,
    flight_kernel,
    flight_specs,
    prepare,
)
from .kernels.status import STATUS_LAW, STATUS_LAW_NONFINITE, STATUS_OK, STATUS_REASONS
from .schema import whole_number

# --------------------------------------------------------------------------------------
# result


@dataclass
class Status:
    """Outcome of a run: ``ok``, ``diverged`` or ``error``, with the time and the reason.

    ``diverged``: a guard stopped the flight at ``time``.  ``error``: a plug-in's compiled
    code raised (the reason names the file, the model and the exception); ``time`` is that
    of the last row logged before it, which the result keeps.
    """

    state: str
    time: float = math.nan
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def __str__(self) -> str:
        if self.ok:
            return "ok"
        if self.state == "error":
            return f"stopped by an error after t = {self.time:.4f} s: {self.reason}"
        return f"diverged at t = {self.time:.4f} s: {self.reason}"


@dataclass
class Result:
    """Logged time series of one run, with named columns and the run's status.

    ``result["x"]`` is one column; ``result.columns`` names them all and ``result.units``
    gives each one's unit.  The properties group them: ``t``, ``position`` (N, 3),
    ``velocity``, ``quaternion`` (N, 4), ``euler`` (roll, pitch, yaw), ``rates``,
    ``rotor_speeds`` (N, n), ``aero_force`` and ``aero_moment`` (body), ``wind_body``,
    ``desired_position``, ``D`` (E) and ``T`` (body).

    ``wall_time`` is the run's seconds; ``timing`` splits them for :func:`simulate`'s runs:
    ``compile_s``, the flight kernel's compile or cache load (0 when it was in memory),
    ``compile`` (``"compiled"``, ``"loaded"`` or ``""``) and ``flight_s``, the rest, the
    flight's own time.
    """

    data: np.ndarray
    config: Config
    status: Status
    wall_time: float = 0.0
    meta: dict = field(default_factory=dict)
    schema: tuple = ()  # (name, unit, description) of every column; default: the config's
    timing: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.schema:
            self.schema = columns(self.config)
        self._index = {c[0]: j for j, c in enumerate(self.schema)}

    @property
    def columns(self) -> tuple:
        return tuple(c[0] for c in self.schema)

    @property
    def units(self) -> dict:
        return {c[0]: c[1] for c in self.schema}

    def __getitem__(self, name: str) -> np.ndarray:
        if not isinstance(name, str):  # res[0:10], res[["x", "y"]]: "unhashable type" before
            raise TypeError(
                f"Result[{name!r}]: a Result is indexed by a column name (Result.columns); "
                "rows are Result.data[rows] or Result.to_pandas().iloc[rows]"
            )
        try:
            j = self._index[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns)}") from None
        return self.data[:, j]

    # without these, ``"x" in res`` and ``list(res)`` fell back to res[0], res[1] ...
    def __contains__(self, name) -> bool:
        return name in self._index

    def __iter__(self):
        return iter(self.columns)

    def _block(self, first: str, n: int) -> np.ndarray:
        j = self._index[first]
        return self.data[:, j : j + n]

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def n_rotors(self) -> int:
        return sum(1 for c in self.schema if c[0].startswith("rotor_cmd_"))

    t = property(lambda self: self["t"])
    position = property(lambda self: self._block("x", 3))
    velocity = property(lambda self: self._block("vx", 3))
    quaternion = property(lambda self: self._block("qw", 4))
    rates = property(lambda self: self._block("p", 3))
    euler = property(lambda self: self._block("roll", 3))
    rotor_speeds = property(lambda self: self._block("rotor_1", self.n_rotors))
    rotor_commands = property(lambda self: self._block("rotor_cmd_1", self.n_rotors))
    desired_position = property(lambda self: self._block("x_d", 3))
    desired_euler = property(lambda self: self._block("roll_d", 3))
    wind_body = property(lambda self: self._block("wind_bx", 3))
    relative_wind = property(lambda self: self._block("rel_u", 3))
    aero_force = property(lambda self: self._block("fa_x", 3))
    aero_moment = property(lambda self: self._block("ma_x", 3))
    D = property(lambda self: self._block("D_x", 3))
    T = property(lambda self: self._block("T_x", 3))
    xi = property(lambda self: self._block("xi_x", 3))
    zeta = property(lambda self: self._block("zeta_x", 3))

    @property
    def final_state(self) -> np.ndarray:
        """The state of the last logged row (position, velocity, quaternion, rates)."""
        if not len(self):  # a plug-in raised before the first row: IndexError, index -1
            raise ValueError(f"final_state: the run logged no row; status: {self.status}")
        return self.data[-1, 1:14].copy()

    @property
    def simulated_time(self) -> float:
        """Seconds flown: the duration, the time a guard stopped a diverged run, or (an
        error) the last logged time.  Not the last row's time for every run: with
        ``log_every`` N the last row may come before the end (a 25-s flight logged every
        3,000 steps said "simulated: 24.00 s")."""
        if self.status.ok:
            return float(self.config.simulation.duration)
        if self.status.state == "diverged" and math.isfinite(self.status.time):
            return float(self.status.time)
        return float(self.data[-1, 0]) if len(self) else 0.0

    @property
    def hover_speed(self) -> float:
        """The plant's hover rotor speed (rad/s), the reference of ``power_ratio``."""
        return hover_speed(self.config)

    def metrics(self, tol: float = 1.0) -> dict:
        """The run's metrics (``docs/metrics.md`` defines each, with its unit)."""
        # a tol <= 0 made every convergence metric NaN without a word; "a" failed in float()
        ok = isinstance(tol, numbers.Real) and not isinstance(tol, bool)
        key = float(tol) if ok else math.nan
        if not (math.isfinite(key) and key > 0):
            raise ConfigError(
                f"metrics(tol={tol!r}): tol is a position error (m) and must be finite and > 0"
            )
        cache = self.__dict__.setdefault("_metrics", {})
        if key not in cache:
            cache[key] = metrics_mod.of_result(self, key)
        return dict(cache[key])

    def headline(self) -> list[str]:
        """Status, simulated time and the headline metrics, a line each."""
        return metrics_mod.headline_lines(self.metrics(), str(self.status), self.simulated_time)

    def _label(self) -> str:
        c = self.config
        name = c.scenario.name or "run"
        return f"{name}: {c.selected('controller').name}, seed {c.simulation.seed}"

    def __repr__(self) -> str:
        lines = self.headline()
        return f"<quadwind.Result {self._label()}; " + "; ".join(lines) + ">"

    def _repr_html_(self) -> str:
        from html import escape

        rows = "".join(
            "<tr><td>{}</td><td>{}</td></tr>".format(*map(escape, ln.split(": ", 1)))
            for ln in self.headline()
        )
        return (
            f"<b>quadwind.Result</b> {escape(self._label())}, {len(self)} rows x "
            f"{len(self.columns)} columns<table>{rows}</table>"
        )

    def to_pandas(self):
        """The time series as a pandas DataFrame; ``df.attrs["units"]`` maps column -> unit.

        ``df.attrs`` also holds ``status`` and ``seed``.  Needs pandas
        (``pip install "quadwind[analysis]"``).
        """
        from .optional import require

        pd = require("pandas", "analysis")
        df = pd.DataFrame(self.data, columns=list(self.columns))
        df.attrs.update(units=self.units, status=str(self.status), seed=self.config.simulation.seed)
        return df

    def save(self, out, *, format: str = "parquet", force: bool = False):
        """Write the run into the folder ``out`` as ``quadwind run --out`` writes it.

        ``timeseries.parquet`` (or ``timeseries.csv`` with ``columns.json`` for
        ``format="csv"``), ``config.toml``, ``meta.json`` and ``metrics.json``;
        :func:`quadwind.read` reads the table back with its units.  A folder that holds
        anything is refused unless ``force`` is true and quadwind wrote it (it is then
        replaced); a file quadwind did not write is never overwritten.  Returns the folder.
        """
        from .output import RUN_FORMATS, write_run  # pyarrow loads only when a run is saved

        if not isinstance(out, str | os.PathLike):
            raise ConfigError(f"Result.save(out={out!r}): out is a folder's path (str or Path)")
        if format not in RUN_FORMATS:
            allowed = ", ".join(map(repr, RUN_FORMATS))
            raise ConfigError(f"Result.save(format={format!r}): allowed: {allowed}")
        if not isinstance(force, bool):
            raise ConfigError(f"Result.save(force={force!r}): allowed: True, False")
        # a refusal names the argument, not the command line's --out and --force ('' is
        # refused as empty, not taken for the working directory as Path('') is)
        return write_run(
            out, self, fmt=format, force=force, command="Result.save", what="Result.save(out)"
        )

    def plot(self, out=None):
        """The standard run figures (path, states, errors, rotors, wind, disturbance).

        Without ``out``: ``{name: matplotlib Figure}`` to show; with ``out`` (a folder): the
        PNG and SVG files written there.  As ``quadwind plot``, it writes only into a new
        folder or one quadwind wrote, and never over a file it did not write.
        """
        from .optional import require
        from .report import runs as run_figures  # a convenience that calls up a layer
        from .report.figures import guest_of_the_user

        require("matplotlib", "plot")  # the pip command, not a ModuleNotFoundError mid-figure

        cols = {c: self.data[:, j] for j, c in enumerate(self.columns)}
        cols["_status"] = self.status.state
        runs = {self._label(): cols}
        with guest_of_the_user():  # the user's backend, figures and style stay
            if out is None:
                return run_figures.figures(runs, self._label())
            from . import outdir

            # it wrote over a user's path.png: the folder is claimed as the CLI's plot claims it
            with outdir.claim(out, "figures", run_figures.is_figure_file, "Result.plot(out)") as (
                where,
                _,
            ):
                return run_figures.standard_figures(runs, self._label(), where)


def status_of(code: int, fail_time: float) -> Status:
    """The :class:`Status` of a kernel's return code."""
    if code == STATUS_OK:
        return Status("ok")
    return Status("diverged", float(fail_time), STATUS_REASONS[code])


def run_kernel(
    cfg: Config,
    seed_seq=None,
    log: np.ndarray | None = None,
    angles: bool = True,
    args: KernelArgs | None = None,
    timing: dict | None = None,
):
    """Run the kernel for ``cfg``; return ``(log_rows, status)``. Releases the GIL.

    A plug-in whose compiled code raises in flight gives the rows logged before it and a
    status of ``error`` naming the exception (a plug-in numba cannot compile raises
    :class:`ConfigError`).

    ``angles=False`` leaves the Euler-angle columns (``roll`` .. ``yaw_d``) NaN, for a caller
    that keeps only the metrics (a batch); every other column is the same, bit for bit.
    ``args``: ``kernel_args(cfg, angles)`` built already (a batch whose runs differ only in
    their seed); the kernel does not write into them.
    ``timing``: a dict that gets ``compile_s``, the seconds spent compiling the kernel for
    this call's types or loading it from numba's cache (waiting for another process's
    compile of it included; 0 when it was in memory), ``compile`` (``"compiled"``,
    ``"loaded"`` or ``""``) and ``kernel_s``, the compiled flight's own seconds.
    """
    if args is None:
        args = kernel_args(cfg, angles)
    rng, nbuf = turbulence_rng(cfg, seed_seq)
    if log is None:
        log = np.empty((n_log_rows(cfg), args.lay.ncol))
    law_timing: dict = {}
    fn, fargs = flight(cfg, args, timing=law_timing)
    specs = list(flight_specs(cfg).values())
    users = plugins.user_specs(specs)
    if users:  # the kernel writes a row's time last: a row with its time is whole
        log[:, 0] = math.nan
    call = (*fargs, sensor_rng(cfg, seed_seq), rng, nbuf, log)
    compiled = _with_law(_compile(fn, call, specs), law_timing)
    t1 = time.perf_counter()
    try:
        with plugins.compiling(specs):
            code, nrow, fail_time = fn(*call)
    except plugins.RaisedInFlight as exc:
        # the data flown up to the exception is kept, as a divergence keeps its own
        unwritten = np.flatnonzero(np.isnan(log[:, 0]))
        nrow = int(unwritten[0]) if len(unwritten) else len(log)
        last = float(log[nrow - 1, 0]) if nrow else 0.0
        return log[:nrow], Status("error", last, str(exc))
    if timing is not None:
        timing.update(compiled, kernel_s=time.perf_counter() - t1)
    if code in (STATUS_LAW, STATUS_LAW_NONFINITE):
        return log[:nrow], _law_failed(cfg.selected("controller"), code, fail_time)
    return log[:nrow], status_of(code, fail_time)


def flight(
    cfg: Config,
    args: KernelArgs,
    compile: bool = True,
    timing: dict | None = None,
    announce: bool = True,
):
    """``(kernel, arguments)`` of ``cfg``'s flight: a short-form law called by its address.

    The law is compiled alone (or loaded) here, and its bundle
    (:class:`quadwind.kernels.address.LawByAddress`) takes the place of the controller's
    parameters, its memory an array; ``compile=False``: the arguments' types only (the
    law's address 0).  ``announce``: say on stderr that the law compiles.  A law whose
    parameters cannot cross a buffer, a full-form controller, or a run with numba's JIT off:
    the kernel with the controller in it, and ``args``.
    """
    spec = cfg.selected("controller")
    if not by_address(spec):
        return flight_kernel(cfg), args
    bundle = address.law_bundle(
        spec, args.cp, args.cveh, args.mem0, args.lay.n_ctrl, compile, timing, announce
    )
    if bundle is None:
        return flight_kernel(cfg, inline=True), args
    return flight_kernel(cfg), args._replace(cp=bundle, mem0=np.array(args.mem0, dtype=float))


def law_of(cfg: Config, args: KernelArgs) -> tuple[str | None, bool]:
    """The generated module of ``cfg``'s law compiled alone (``None``: the controller is in
    the kernel), and whether its machine code is in memory or cached."""
    spec = cfg.selected("controller")
    if not by_address(spec) or not address.addressable(args.cp):
        return None, True
    shape = (spec, args.cp, args.cveh, len(args.mem0), args.lay.n_ctrl)
    return address.shim_stem(*shape), address.shim_cached(*shape)


def _with_law(compiled: dict, law: dict) -> dict:
    """The kernel's compile timing with the law's (compiled alone) added to it."""
    if not law.get("law"):
        return compiled
    hows = (compiled["compile"], law["law"])
    how = "compiled" if "compiled" in hows else "loaded"
    return {"compile_s": compiled["compile_s"] + law["law_s"], "compile": how}


def _law_failed(spec, code: int, fail_time: float) -> Status:
    """The status of a flight whose controller law (compiled alone) raised, or whose
    plug-in law returned a non-finite command from a finite state."""
    who = f"controller model {spec.name!r}"
    if not spec.source.get("builtin", True):
        who = f"plug-in {spec.source.get('file')}: {who}"
    what = (
        "its law raised an exception in the flight"
        if code == STATUS_LAW
        else f"its law returned a non-finite thrust, torque or attitude at t = {fail_time:.4f} s "
        "from a finite state"
    )
    hint = "NUMBA_DISABLE_JIT=1 runs it as Python, with a traceback"
    return Status("error", float(fail_time), f"{who}: {what} ({hint})")


def _compile(fn, call: tuple, specs, announce: bool = True) -> dict:
    """Give ``fn`` machine code for the types of ``call`` (compiled, or loaded from numba's
    cache), waiting for another process compiling it; return :func:`run_kernel`'s timing."""
    t0 = time.perf_counter()
    with compile_guard(fn, call):  # another process compiling it: wait, then load
        if announce:
            announce_if_compiling(fn, args=call)
        with plugins.compiling(specs):
            _, how = prepare(fn, call)
    return {"compile_s": time.perf_counter() - t0 if how else 0.0, "compile": how}


def kernel_call(cfg: Config, args: KernelArgs | None = None) -> tuple:
    """``cfg``'s flight kernel and arguments of its types, for a compile without a flight.

    The log is one row: numba's type of an array is its element type, rank and layout, not
    its length, so the kernel compiled for it is the one every flight of ``cfg`` calls.
    """
    if args is None:
        args = kernel_args(cfg)
    log = np.empty((1, args.lay.ncol))
    fn, fargs = flight(cfg, args, compile=False)
    return fn, (*fargs, sensor_rng(cfg), *turbulence_rng(cfg), log)


def compile_kernel(cfg: Config, args: KernelArgs | None = None, announce: bool = True) -> dict:
    """Compile ``cfg``'s flight kernel (or load it from the cache) without flying.

    Parameters
    ----------
    cfg : Config
        A validated configuration; its models and its switches (rotor count, gusts, faults)
        decide which kernel and which of its signatures.
    args : KernelArgs, optional
        ``kernel_args(cfg)`` built already.
    announce : bool
        Say on stderr that a compile starts (:func:`quadwind.dispatch.announce_if_compiling`).

    Returns
    -------
    dict
        ``compile_s`` (0 when the kernel was in memory) and ``compile`` (``"compiled"``,
        ``"loaded"`` or ``""``), as :func:`run_kernel`'s ``timing``.
    """
    if args is None:
        args = kernel_args(cfg)
    law: dict = {}
    # the law alone first (no lock: another law's worker may hold the loop's)
    flight(cfg, args, timing=law, announce=announce)
    fn, call = kernel_call(cfg, args)
    return _with_law(_compile(fn, call, list(flight_specs(cfg).values()), announce), law)


def simulate(config: Config, *, seed: int | None = None) -> Result:
    """Fly one run of ``config`` and return its :class:`Result`.

    Parameters
    ----------
    config : Config
        A validated configuration (see :func:`quadwind.load`).
    seed : int, optional
        Overrides ``config.simulation.seed``.

    Returns
    -------
    Result
        Logged time series and status.  A run that diverges returns what it computed up
        to the divergence, with ``status.state == "diverged"``; one whose plug-in raised in
        flight, what it logged before that, with ``status.state == "error"``.
    """
    if not isinstance(config, Config):
        raise ConfigError(f"simulate() needs a quadwind Config, got {type(config).__name__}")
    if seed is not None:
        # int(seed) took 1.5 as 1 and True as 1: another run than the one asked for
        config = config.replace(**{"simulation.seed": whole_number("seed", seed)})
    check_memory(config)  # a clear refusal, not a MemoryError from the log allocation
    t0 = time.perf_counter()
    timing: dict = {}
    data, status = run_kernel(config, timing=timing)
    wall = time.perf_counter() - t0
    timing = {
        "compile_s": timing.get("compile_s", 0.0),
        "compile": timing.get("compile", ""),
        "flight_s": wall - timing.get("compile_s", 0.0),
    }
    return Result(data=data, config=config, status=status, wall_time=wall, timing=timing)
