"""The wind alone at a fixed point: the sampler behind ``quadwind wind``.

Mirrors the flight loop (:func:`quadwind.kernels.loop.bind`): row ``k`` is time ``k dt``; the
turbulence of row ``k`` is the model's output at ``t_k``; the state then advances over
``dt`` with the parameters of ``t_k`` and the next row of normals (the first draws the initial
state).  The point is at height ``z``, at rest, body axes aligned with E (``q = 1``), so body
components are E components.  Like the flight loop it is generic over the models and is
cached per model combination through :mod:`quadwind.dispatch`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..state import IQ, IR, NX
from .borrow import borrow, release
from .log import write_block
from .wind import gust_velocity


def bind(
    wind_time,
    wind_height,
    wind_diag,
    turb_init,
    turb_prepare,
    turb_output,
    turb_advance,
    turb_diag,
):
    """``sample`` with the wind and turbulence models of one combination bound.

    Bound and not inlined into the generated kernel, like the flight loop
    (:func:`quadwind.kernels.loop.bind`).
    """

    @njit(nogil=True)
    def sample(
        wp,
        qp,
        gusts,
        z,
        dt,
        n_steps,
        rng,
        nbuf,
        out,
    ):
        """Fill ``out`` (``n_steps + 1`` rows) with the wind at height ``z``.

        Columns: ``t``, the mean-wind model's diagnostics, the total wind ``u, v, w`` (E: mean,
        gusts and turbulence), the turbulence ``turb_u, turb_v, turb_w``, the turbulence model's
        diagnostics, and with gusts ``gust_x, gust_y, gust_z``.
        """
        x_own = np.zeros(NX)
        x_own[IR + 2] = z
        x_own[IQ] = 1.0
        # no reference counts on the arrays the loop passes around (kernels.borrow)
        x = borrow(x_own)
        rows = borrow(out)
        nbuf = borrow(nbuf)
        ndim = nbuf.shape[1]
        if qp.on:
            for j in range(ndim):
                nbuf[0, j] = rng.standard_normal()
        ts = turb_init(qp, nbuf)
        tw = wind_time(wp, 0.0)
        vw = wind_height(wp, tw, z)
        tc = turb_prepare(qp, 0.0, x, vw)
        nw = len(wind_diag(wp, 0.0, vw))
        nt = len(turb_diag(qp, ts, tc))
        has_gusts = gusts.shape[0] > 0
        g = (0.0, 0.0, 0.0)
        for k in range(n_steps + 1):
            t = k * dt
            row = rows[k]
            row[0] = t
            vw = wind_height(wp, wind_time(wp, t), z)
            write_block(row, 1, wind_diag(wp, t, vw))
            turb = (0.0, 0.0, 0.0)
            if qp.on:
                tc = turb_prepare(qp, t, x, vw)
                turb = turb_output(qp, ts, tc)
            if has_gusts:
                g = gust_velocity(gusts, t)
                vw = (vw[0] + g[0], vw[1] + g[1], vw[2] + g[2])
            for i in range(3):
                row[1 + nw + i] = vw[i] + turb[i]  # q = 1: body axes are E axes
                row[4 + nw + i] = turb[i]
            write_block(row, 7 + nw, turb_diag(qp, ts, tc))
            if has_gusts:
                for i in range(3):
                    row[7 + nw + nt + i] = g[i]
            if qp.on and k < n_steps:
                for j in range(ndim):
                    nbuf[0, j] = rng.standard_normal()
                ts = turb_advance(qp, ts, tc, dt, nbuf, 0)
        release(x_own)  # after the last use of its view

    return sample
