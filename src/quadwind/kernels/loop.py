"""The closed-loop flight kernel: controller, path, wind, turbulence, RK4, logging, guards.

One step ``k`` (time ``t_k = k dt``):

1. evaluate the path at ``t_k``, and the controller at ``x_k`` every ``hold`` steps
   (zero-order hold between); the plant limits the commanded rotor speeds;
2. evaluate the mean wind at ``x_k`` and the turbulence at the current height and airspeed,
   held over the step in body axes (Eq. 38);
3. log the row of ``t_k`` (every ``log_every`` steps);
4. check the divergence guards on ``x_k``;
5. advance ``x`` by RK4 (Eqs. 16-21), the motors by their exact lag, the turbulence by its
   model's transition.

The models are bound by :func:`bind`, which returns the loop for one combination.  That
loop is **not** cached on its own: numba keys a cached function's machine code on the types
of its arguments, and a plug-in's parameter type would enter (and break, in a process
without that plug-in) a shared index.  Each model combination gets its own small generated
module that binds its models and whose one function calls the bound loop and is cached
(:mod:`quadwind.dispatch`); the package's own pieces it calls (right-hand
side, row writer, attitude numerics) are cached separately and loaded, not recompiled, when
a new combination is compiled.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..measurement import NCH, NM
from ..state import NX
from .address import law_buffers, law_failed, prepare_law
from .borrow import borrow, release
from .dynamics import motor_advance, motor_sq_into, rhs_at, rhs_into, rk4_finish, stage_into
from .log import write_block, write_core
from .sensing import estimate_errors, specific_force
from .status import (
    STATUS_ESTIMATOR,
    STATUS_LAW,
    STATUS_LAW_NONFINITE,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_POSITION,
    STATUS_RATE,
)
from .wind import gust_velocity


# ``gusts`` and ``faults`` are ``None`` when a run has none (:func:`quadwind.sim.kernel_args`):
# numba then compiles a kernel of its own for that signature in which these helpers are
# constants, and the per-step event code is gone from the default flight (as a zero-row array
# it cost 5-10 % of a step, measured with bench/compare.py against 5a3ca21).  A zero-row array
# still works, through the general code.
def has_rows(a):
    """Whether the event array ``a`` has rows; ``False`` at compile time for ``None``."""
    return a is not None and a.shape[0] > 0


@overload(has_rows, inline="always")
def _has_rows(a):
    if isinstance(a, types.NoneType):
        return lambda a: False
    return lambda a: a.shape[0] > 0


def gust_wind(gusts, t):
    """:func:`quadwind.kernels.wind.gust_velocity`, and zero for ``gusts = None``."""
    return gust_velocity(gusts, t) if gusts is not None else (0.0, 0.0, 0.0)


# not inline="always" at numba's level: inlining gust_velocity's loop a second time made
# numba's SSA pass warn (NumbaIRAssumptionWarning); LLVM inlines the call all the same
@overload(gust_wind)
def _gust_wind(gusts, t):
    if isinstance(gusts, types.NoneType):
        return lambda gusts, t: (0.0, 0.0, 0.0)
    return lambda gusts, t: gust_velocity(gusts, t)


def apply_faults(faults, k, eta, stuck, Om, Omc, impaired):
    """Apply the motor faults due at step ``k``; return whether a rotor lost effectiveness.

    ``faults`` has a row ``(rotor, first step, kind, effectiveness)`` per fault, or is
    ``None`` (nothing to do).  A loss sets ``eta``; a stuck rotor holds the speed it had at
    its first step (``stuck``) as its command.
    """
    if faults is None:
        return impaired
    for j in range(faults.shape[0]):  # motor faults from their first step on
        if k >= faults[j, 1]:
            i = int(faults[j, 0])
            if faults[j, 2] == 0.0:
                eta[i] = faults[j, 3]
                impaired = True
            else:
                if stuck[i] < 0.0:
                    stuck[i] = Om[i]
                Omc[i] = stuck[i]
    return impaired


@overload(apply_faults, inline="always")
def _apply_faults(faults, k, eta, stuck, Om, Omc, impaired):
    if isinstance(faults, types.NoneType):
        return lambda faults, k, eta, stuck, Om, Omc, impaired: False
    return apply_faults


def bind(
    ctrl_step,
    traj_desired,
    wind_time,
    wind_height,
    wind_diag,
    turb_init,
    turb_prepare,
    turb_output,
    turb_advance,
    turb_diag,
    sens_init=None,
    sens_sample=None,
    est_init=None,
    est_update=None,
    est_diag=None,
    delayed=False,
):
    """``fly`` with the models of one combination bound: the flight loop's function.

    The sensing loop's models are ``None`` when the controller sees the exact state (the
    default): the sensing code is then pruned at compile time (closure constants), and the
    loop is the exact-state loop, instruction for instruction.  With sensors only (logged,
    ``sensors.log``) the controller still sees the truth; with an estimator it sees the
    estimate.  ``delayed``: the rotors get the command of ``sense[2]`` steps earlier.

    The models are jitted functions of their families' contracts (see
    :mod:`quadwind.models`); the returned ``fly`` calls them as closure constants, so numba
    compiles their calls directly.  It is a function of its own, not inlined into the
    generated kernel that calls it (:mod:`quadwind.dispatch`): numba inlines at the level of
    its IR by deep-copying the callee block by block, and for this ~200-block loop that copy
    was a third of a new combination's compile (paper-s1: 38.8 s -> 26.4 s, numba 0.68; see
    docs/performance-history.md "Compile time: what was tried").  It is not cached on its own
    either: it is compiled and linked into the generated kernel, whose cache holds its machine
    code.
    """

    sensing = sens_sample is not None
    estimating = est_update is not None

    @njit(nogil=True)
    def fly(
        veh,
        cveh,
        aero,
        dist,
        sim,
        lay,
        cp,
        mem0,
        tp,
        wp,
        qp,
        x0,
        Om0,
        gusts,
        faults,
        sense,
        srng,
        rng,
        nbuf,
        log,
    ):
        """Fly one run; write rows into ``log``; return ``(status, n_rows, fail_time)``.

        ``veh`` is the plant, ``cveh`` the controller's model of it; ``cp``, ``tp``, ``wp``,
        ``qp`` are the parameter bundles of the controller, path, mean wind and turbulence,
        ``mem0`` the controller's initial memory.  ``gusts`` has a row per discrete gust
        (:func:`quadwind.kernels.wind.gust_velocity`), ``faults`` a row per motor fault
        ``(rotor, first step, kind, effectiveness)``, kind 0 a loss of effectiveness (thrust and
        drag torque scaled), 1 a rotor stuck at its speed; either may have no rows or be ``None``
        (none: that signature compiles without the event code, see :func:`has_rows`).  ``sense`` is
        ``None`` (the exact-state loop) or ``(sensor bundle, estimator bundle, delay steps, raw
        column, estimate column, estimator column)``; ``srng`` the sensors' own generator.
        ``rng`` (a
        ``numpy.random.Generator``) draws the turbulence model's standard normals, one row of
        ``nbuf``'s width per step: the initial state's first, then step ``k``'s before its
        transition, the order in which ``rng.standard_normal((n_steps + 1, dim))`` would fill an
        array, so the numbers are those of :func:`quadwind.sim.turbulence_noise`.  ``log`` must have
        at least ``n_steps // log_every + 1`` rows of ``lay.ncol``.  On divergence the rows up
        to the last finite state are kept and ``fail_time`` is the time at which a guard fired.
        """
        dt = sim.dt
        n = sim.n_steps
        # the loop indexes without bounds checks: refuse buffers that are too small
        if log.shape[0] < n // sim.log_every + 1 or log.shape[1] < lay.ncol:
            raise ValueError("run_flight: log buffer too small for n_steps // log_every + 1 rows")
        # the rotor count from the vehicle's tuples: a compile-time constant, so every loop over the
        # rotors unrolls (the arrays' runtime length left them as loops)
        nrot = len(veh.spin)
        if Om0.shape[0] != nrot:
            raise ValueError("run_flight: Om0 must have one speed per rotor of veh")
        # the work arrays are used through borrowed views (no reference counts, see
        # kernels.borrow); their owners are released after the loop
        x_own = x0.copy()
        xn_own = np.empty(NX)
        kbuf = np.empty((5, NX))  # RK4 stages k1..k4 and the stage state
        obuf = np.empty((3, nrot))  # squared rotor speeds at the step's start, middle, end
        Om_own = Om0.copy()
        Omc_own = Om0.copy()
        eta_own = np.ones(nrot)  # each rotor's effectiveness (1 = healthy)
        stuck_own = np.full(nrot, -1.0)  # the speed a stuck rotor holds (-1: not stuck)
        x, xn = borrow(x_own), borrow(xn_own)
        kb, ob = borrow(kbuf), borrow(obuf)
        k1, k2, k3, k4, xs = kb[0], kb[1], kb[2], kb[3], kb[4]
        O1, Oh, O2 = ob[0], ob[1], ob[2]
        Om, Omc = borrow(Om_own), borrow(Omc_own)
        eta, stuck = borrow(eta_own), borrow(stuck_own)
        rows = borrow(log)  # the caller holds log and nbuf for the call
        nbuf = borrow(nbuf)
        turb_on = qp.on
        ndim = nbuf.shape[1]
        if turb_on:
            for j in range(ndim):
                nbuf[0, j] = rng.standard_normal()
        ts = turb_init(qp, nbuf)
        ideal = veh.tau_motor <= 0.0
        maxw = veh.max_rotor_speed
        # else the stage winds need not be exact
        aero_on = aero.scale != 0.0 or bool(aero.rotor_drag) or bool(aero.lift)
        h2 = 0.5 * dt
        has_gusts = has_rows(gusts)  # both constants when there are none (None)
        has_faults = has_rows(faults)
        impaired = False

        # what the sensors report at t = 0: the accelerations of the initial state
        tw0 = wind_time(wp, 0.0)
        vw = wind_height(wp, tw0, x[2])
        tc = turb_prepare(qp, 0.0, x, vw)
        g0 = (0.0, 0.0, 0.0)
        turbB = turb_output(qp, ts, tc) if turb_on else (0.0, 0.0, 0.0)
        motor_sq_into(Om, Om, 0.0, 0.0, O1, nrot)
        rhs_at(x, 0.0, O1, veh, aero, vw, turbB, dist, k1)  # called: the loop's copy is inlined
        acc = ((k1[3], k1[4], k1[5]), (k1[10], k1[11], k1[12]))

        rd, psi = traj_desired(tp, 0.0)
        xc, Omi, acci = x, Om, acc  # what the controller reads: the truth, or the estimate
        if sensing:
            # the loop owns the sensors' and the estimator's arrays (measurement layout)
            meas = np.zeros(NM)
            stamp = np.zeros(NCH)
            new = np.zeros(NCH)
            om_meas = Om0.copy()
            ss = sens_init(sense[0], nrot, srng)
            sens_sample(sense[0], ss, 0, 0.0, x, specific_force(x, acc, veh.g), Om, srng,
                        meas, stamp, new, om_meas)  # fmt: skip
            if estimating:
                xhat = x0.copy()
                acch = np.zeros(6)
                omh = Om0.copy()
                es = est_init(sense[1], x0, Om0)
                ecode = est_update(sense[1], es, 0, 0.0, meas, stamp, new, om_meas, xhat, acch, omh)
                xc, Omi = xhat, omh
                acci = ((acch[0], acch[1], acch[2]), (acch[3], acch[4], acch[5]))
        if delayed:  # the commands on their way to the rotors, by the step they were made
            nd = sense[2]
            cbuf = np.empty((nd + 1, nrot))
            # the controller writes its newest command here; the rotors keep the hover speed
            # of Omc until the first command arrives
            dst = Om0.copy()
        else:
            dst = Omc
        # a law called by address gets this flight's buffers (kernels.address); any other
        # controller its bundle and memory as they are
        lbuf = law_buffers(cp)
        cpw, mem = prepare_law(cp, mem0, borrow(lbuf))
        U1, u2, qd, mem, cdiag = ctrl_step(cpw, cveh, 0.0, xc, Omi, acci, rd, psi, mem, dst)
        if len(cdiag) != lay.n_ctrl:
            raise ValueError("run_flight: the controller's diagnostics differ from its columns")

        nrow = 0
        status = STATUS_OK
        fail_time = math.nan
        pe_max2 = sim.max_pos_error * sim.max_pos_error
        rate_max2 = sim.max_rate * sim.max_rate
        for k in range(n + 1):
            t = k * dt
            if k > 0:
                rd, psi = traj_desired(tp, t)
                xc, Omi, acci = x, Om, acc
                if sensing:
                    sf = specific_force(x, acc, veh.g)
                    sens_sample(sense[0], ss, k, t, x, sf, Om, srng, meas, stamp, new, om_meas)
                    if estimating:
                        ecode = est_update(
                            sense[1], es, k, t, meas, stamp, new, om_meas, xhat, acch, omh
                        )
                        xc, Omi = xhat, omh
                        acci = ((acch[0], acch[1], acch[2]), (acch[3], acch[4], acch[5]))
                if k % sim.hold == 0:
                    U1, u2, qd, mem, cdiag = ctrl_step(
                        cpw, cveh, t, xc, Omi, acci, rd, psi, mem, dst
                    )
            failed = law_failed(cpw)  # a law by address that raised (else a constant 0)
            if failed != 0:
                status = STATUS_LAW if failed == 1 else STATUS_LAW_NONFINITE
                fail_time = t
                break
            if delayed:
                slot = k % (nd + 1)
                for i in range(nrot):
                    cbuf[slot, i] = dst[i]
                if k >= nd:
                    old = (k - nd) % (nd + 1)
                    for i in range(nrot):
                        Omc[i] = cbuf[old, i]
            for i in range(nrot):  # the motors cannot exceed their limit, whatever is asked
                if Omc[i] > maxw:
                    Omc[i] = maxw
            if has_faults:
                impaired = apply_faults(faults, k, eta, stuck, Om, Omc, impaired)
            if ideal:
                for i in range(nrot):
                    Om[i] = Omc[i]
            # mean wind at x_k: shared by turbulence, log row and RK4 stage 1
            tw0 = wind_time(wp, t)
            vm = wind_height(wp, tw0, x[2])
            if turb_on:
                tc = turb_prepare(qp, t, x, vm)
                turbB = turb_output(qp, ts, tc)
            if has_gusts:  # the gusts add to the mean wind the vehicle meets, not to its turbulence
                g0 = gust_wind(gusts, t)
                vw = (vm[0] + g0[0], vm[1] + g0[1], vm[2] + g0[2])
            else:
                vw = vm
            # RK4 stage 1 (Eqs. 16-21) is at x_k: evaluated before the log row, which takes the
            # rotation, relative wind and aerodynamic wrench from it (wasted only on the step a
            # guard fires, and on the last)
            tau = veh.tau_motor
            motor_sq_into(Om, Omc, 0.0, tau, O1, nrot)
            if has_faults and impaired:  # a rotor that lost effectiveness: that share of thrust
                for i in range(nrot):
                    O1[i] *= eta[i]
            aw = rhs_into(x, t, O1, veh, aero, vw, turbB, dist, k1)
            if k % sim.log_every == 0:
                row = rows[nrow]
                write_core(
                    row,
                    t,
                    x,
                    Om,
                    Omc,
                    qd,
                    U1,
                    u2,
                    rd,
                    psi[0],
                    veh,
                    aero,
                    turbB,
                    dist,
                    vw,
                    aw,
                    sim.angles,
                )
                write_block(row, lay.ctrl, cdiag)
                write_block(row, lay.wind, wind_diag(wp, t, vm))
                write_block(row, lay.turb, turb_diag(qp, ts, tc))
                if has_gusts:
                    for i in range(3):
                        row[lay.gust + i] = g0[i]
                if has_faults:
                    for i in range(nrot):
                        row[lay.fault + i] = eta[i]
                if sensing:
                    if estimating:
                        er, ev, ea = estimate_errors(x, xhat)
                        row[sense[4]] = er
                        row[sense[4] + 1] = ev
                        row[sense[4] + 2] = ea
                        write_block(row, sense[5], est_diag(sense[1], es))
                    if sense[3] >= 0:  # sensors.log: the newest reading of each channel
                        for i in range(NM):
                            row[sense[3] + i] = meas[i]
                        for i in range(nrot):
                            row[sense[3] + NM + i] = om_meas[i]
                row[0] = t  # last: a row with its time is whole (see write_core)
                nrow += 1
            # guards on the state at t_k (after logging it, so the data up to it is kept)
            if estimating and ecode != 0:
                status = STATUS_ESTIMATOR
                fail_time = t
                break
            d0 = x[0] - rd[0][0]
            d1 = x[1] - rd[0][1]
            d2 = x[2] - rd[0][2]
            if d0 * d0 + d1 * d1 + d2 * d2 > pe_max2:
                status = STATUS_POSITION
                fail_time = t
                break
            if x[10] * x[10] + x[11] * x[11] + x[12] * x[12] > rate_max2:
                status = STATUS_RATE
                fail_time = t
                break
            if k == n:
                break
            # the rest of RK4; the two mid-step stages share the wind's time part.  Written
            # out here, not in a helper: passing the work arrays through one cost 15 % (measured)
            motor_sq_into(Om, Omc, h2, tau, Oh, nrot)
            motor_sq_into(Om, Omc, dt, tau, O2, nrot)
            if has_faults and impaired:  # and of torque
                for i in range(nrot):
                    Oh[i] *= eta[i]
                    O2[i] *= eta[i]
            stage_into(x, h2, k1, xs)
            twh = wind_time(wp, t + h2) if aero_on else tw0
            if has_gusts:
                gh = gust_wind(gusts, t + h2)
                g1 = gust_wind(gusts, t + dt)
            else:
                gh = g1 = (0.0, 0.0, 0.0)
            # stages 2-4 in one loop: one copy of the right-hand side's code in the kernel, not
            # three (3 s of every combination's compile), the same operations in the same order
            tws, gs, hs, Os = twh, gh, h2, Oh
            for s in range(1, 4):
                if s == 3:  # the step's end
                    tws = wind_time(wp, t + dt) if aero_on else tw0
                    gs, hs, Os = g1, dt, O2
                vs = wind_height(wp, tws, xs[2])
                if has_gusts:
                    vs = (vs[0] + gs[0], vs[1] + gs[1], vs[2] + gs[2])
                rhs_into(xs, t + hs, Os, veh, aero, vs, turbB, dist, kb[s])
                if s < 3:
                    stage_into(x, dt if s == 2 else h2, kb[s], xs)
            if not rk4_finish(x, dt, k1, k2, k3, k4, xn):
                status = STATUS_NONFINITE
                fail_time = t + dt
                break
            # the sensors at t_{k+1}: the accelerations of RK4's last stage
            acc = ((k4[3], k4[4], k4[5]), (k4[10], k4[11], k4[12]))
            if not ideal:
                motor_advance(Om, Omc, dt, tau, nrot)
            x, xn = xn, x
            if turb_on:
                for j in range(ndim):
                    nbuf[0, j] = rng.standard_normal()
                ts = turb_advance(qp, ts, tc, dt, nbuf, 0)
        # the owners' last use: numba releases them only after this, when no view is used
        release(x_own)
        release(xn_own)
        release(kbuf)
        release(obuf)
        release(Om_own)
        release(Omc_own)
        release(eta_own)
        release(stuck_own)
        release(lbuf)
        return status, nrow, fail_time

    return fly
