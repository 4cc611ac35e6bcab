"""Turbulence numerics shared by the turbulence models (Eqs. 45-50).

Intensities from the mean wind speed and height, scale lengths from the height (the
paper's reading or the ESDU one, in the MIL-HDBK-1797 or the MIL-F-8785C form), the
airspeed of the frozen-turbulence hypothesis, :func:`conditions` (all of these at the
vehicle, as every model's ``prepare`` needs them), and the regularised incomplete gamma
tail that the exact step-noise covariances of the Dryden filters need.  The readings are
documented in ``docs/turbulence.md``.
"""

from __future__ import annotations

import math

from numba import njit

LAW_NOTES = 0  # sigma/W = c1 (1/z)^0.01 - c2 (docs/interpretations.md reading of Eqs. 45-47)
LAW_LOG = 1  # sigma_u/W = 1/ln(z/0.01), sigma_v = 0.8 sigma_u, sigma_w = 0.5 sigma_u

AIRSPEED_RELATIVE = 0  # |mean wind - v|, floored
AIRSPEED_MEAN_WIND = 1  # W(z), floored
AIRSPEED_FIXED = 2  # a given constant

ESDU_MAX_LW_HEIGHT = 400.0  # m: xLw = 0.35 z below it, the isotropic 140 m above
# the default reading ('paper', 'hdbk-1797'): None, so that numba compiles the printed law
# alone for it (its branch on ``is None`` is resolved at compile time); every other reading
# is a tuple (1/z_ref, z_cap, zw_cap, k_vw).  GENERAL_PAPER is the default as such a tuple.
PAPER_LENGTHS = None
GENERAL_PAPER = (1.0, math.inf, math.inf, 1.0)


@njit(cache=True)
def intensities(W, z, law, min_height):
    """Turbulence intensities ``sigma_u, sigma_v, sigma_w`` (m/s) at height ``z``.

    ``LAW_NOTES`` (default, the reading of Eqs. 45-47 in docs/interpretations.md):
    ``sigma/W = c1 (1/z)^0.01 - c2`` with (3.51, 3.23), (2.13, 1.95), (1.17, 1.06).
    ``LAW_LOG``: ``sigma_u/W = 1/ln(z/0.01)``, ``sigma_v = 0.8 sigma_u``,
    ``sigma_w = 0.5 sigma_u``.  ``W`` is the local mean speed ``W(z)``; negative values
    (only above ~4 km for the notes law) are clipped to 0.
    """
    zc = z if z > min_height else min_height
    if law == LAW_LOG:
        zl = zc if zc > 0.02 else 0.02
        su = W / math.log(zl / 0.01)
        return su, 0.8 * su, 0.5 * su
    f = (1.0 / zc) ** 0.01
    su = W * (3.51 * f - 3.23)  # Eq. (45)
    sv = W * (2.13 * f - 1.95)  # Eq. (46)
    sw = W * (1.17 * f - 1.06)  # Eq. (47)
    return max(su, 0.0), max(sv, 0.0), max(sw, 0.0)


@njit(cache=True)
def scale_lengths(z, z0, min_height):
    """Eqs. (48)-(50): ``L_u = 280 (z/z0)^0.35``, ``L_v = 140 (z/z0)^0.48``, ``L_w = 0.35 z``."""
    zc = z if z > min_height else min_height
    Lu = 280.0 * (zc / z0) ** 0.35  # Eq. (48)
    Lv = 140.0 * (zc / z0) ** 0.48  # Eq. (49)
    Lw = 0.35 * zc  # Eq. (50)
    return Lu, Lv, Lw


def length_reading(reading: str, roughness: float, form: str) -> tuple:
    """The ``lengths`` tuple of :func:`scale_lengths_read` for the ``[turbulence]`` options.

    Parameters
    ----------
    reading : {"paper", "esdu"}
        ``turbulence.scale_lengths``.  ``paper``: Eqs. 48-50 as printed, the height ratio
        ``z / 1 m``.  ``esdu``: the ESDU (1975) laws that Eqs. 48-50 abbreviate (Burton et
        al., *Wind Energy Handbook*, Sec. 2.6.5): the ratio is ``z / z_i`` with the
        boundary-layer height ``z_i = 1000 z0^0.18`` (``z0`` the surface roughness), capped
        at 1 above ``z_i`` (isotropic: 280 m, 140 m), and ``L_w = 0.35 z`` up to 400 m.
    roughness : float
        ``turbulence.roughness``, the surface roughness ``z0`` of ``esdu`` (m).
    form : {"hdbk-1797", "f-8785c"}
        ``turbulence.length_form``: the form the ``L_v``, ``L_w`` of Eqs. 49-50 are written
        in.  The filters are written in the MIL-HDBK-1797 form, whose ``L`` is the integral
        scale of each component; ``f-8785c`` reads the printed values as MIL-F-8785C's
        ``L' = 2 L``, so the filters use half of them (``L_u`` is the same in both forms).

    Returns
    -------
    tuple or None
        ``(1 / z_ref, z_cap, zw_cap, k_vw)``; ``None`` (:data:`PAPER_LENGTHS`) for the
        default ``paper`` + ``hdbk-1797``, which :func:`scale_lengths_read` compiles to the
        printed law itself: the default costs what it always did.
    """
    if reading not in ("paper", "esdu"):
        raise ValueError(f"scale-length reading {reading!r}: expected 'paper' or 'esdu'")
    if form not in ("hdbk-1797", "f-8785c"):
        raise ValueError(f"length form {form!r}: expected 'hdbk-1797' or 'f-8785c'")
    k_vw = 0.5 if form == "f-8785c" else 1.0
    if reading == "paper":
        return PAPER_LENGTHS if k_vw == 1.0 else (1.0, math.inf, math.inf, k_vw)
    z_i = 1000.0 * roughness**0.18
    return (1.0 / z_i, z_i, ESDU_MAX_LW_HEIGHT, k_vw)


@njit(cache=True)
def scale_lengths_read(z, lengths, min_height):
    """Eqs. (48)-(50) in a chosen reading: ``(L_u, L_v, L_w)`` (m) at height ``z``.

    ``lengths = (1/z_ref, z_cap, zw_cap, k_vw)`` from :func:`length_reading`:
    ``L_u = 280 (min(z, z_cap)/z_ref)^0.35``, ``L_v = k_vw 140 (min(z, z_cap)/z_ref)^0.48``,
    ``L_w = k_vw 0.35 min(z, zw_cap)``, with ``z`` clamped below at ``min_height``.
    ``lengths = None`` (the default reading) is :func:`scale_lengths` with ``z0 = 1``
    itself: numba prunes the other branch when it compiles for ``None``, so the default
    keeps the printed law's numbers and cost (the general path with
    :data:`GENERAL_PAPER` gives the same bits, every extra operation being exact, but
    measured 10-15 ns more per step: a longer dependency chain before the powers).
    """
    if lengths is None:  # 'paper', 'hdbk-1797'
        return scale_lengths(z, 1.0, min_height)
    zc = z if z > min_height else min_height
    zr = zc if zc < lengths[1] else lengths[1]  # ESDU: isotropic above z_i
    ratio = zr * lengths[0]
    k = lengths[3]  # 1, or 1/2 when the printed L_v, L_w are MIL-F-8785C's L' = 2 L
    Lu = 280.0 * ratio**0.35  # Eq. (48)
    Lv = k * 140.0 * ratio**0.48  # Eq. (49)
    zw = zc if zc < lengths[2] else lengths[2]
    Lw = k * 0.35 * zw  # Eq. (50)
    return Lu, Lv, Lw


@njit(cache=True, inline="always")
def conditions(p, x, vw):
    """``(sigma_u, sigma_v, sigma_w, L_u, L_v, L_w, V)`` at the vehicle (Eqs. 41, 45-50).

    Shared by the turbulence models' ``prepare``.  ``p`` is a model bundle with the fields
    ``law``, ``v_mode``, ``v_fixed``, ``v_floor``, ``scale``, ``min_height`` and
    ``lengths`` (see :func:`length_reading`), ``x`` the state, ``vw`` the mean wind (E).
    The intensities use the local mean speed ``|vw|`` in the horizontal plane and are
    multiplied by ``p.scale``.  Inlined, so that a model's ``prepare`` costs what the same
    code written in it would.
    """
    W_local = math.sqrt(vw[0] * vw[0] + vw[1] * vw[1])
    su, sv, sw = intensities(W_local, x[2], p.law, p.min_height)
    Lu, Lv, Lw = scale_lengths_read(x[2], p.lengths, p.min_height)
    V = airspeed(p.v_mode, p.v_fixed, p.v_floor, vw, (x[3], x[4], x[5]), W_local)
    k = p.scale
    return su * k, sv * k, sw * k, Lu, Lv, Lw, V


@njit(cache=True, inline="always")
def gamma_tail(x, ex, k0):
    """``1 - exp(-x) sum_{k<k0} x^k/k!`` without cancellation (regularised P(k0, x)).

    ``ex`` is ``exp(-x)``, passed in because the caller has it.
    """
    if x > 1.0:
        s = 0.0
        term = 1.0
        for k in range(k0):
            if k > 0:
                term *= x / k
            s += term
        return 1.0 - ex * s
    # series: exp(-x) sum_{k>=k0} x^k / k!
    term = 1.0
    for k in range(1, k0 + 1):
        term *= x / k
    s = term
    k = k0
    while term > 1e-18 * s:
        k += 1
        term *= x / k
        s += term
    return ex * s


@njit(cache=True)
def airspeed(v_mode, v_fixed, v_floor, vmean_E, v_E, W_local):
    """Airspeed ``V`` of the frozen-turbulence hypothesis, floored at ``v_floor``."""
    if v_mode == AIRSPEED_FIXED:
        V = v_fixed
    elif v_mode == AIRSPEED_MEAN_WIND:
        V = W_local
    else:
        dx = vmean_E[0] - v_E[0]
        dy = vmean_E[1] - v_E[1]
        dz = vmean_E[2] - v_E[2]
        V = math.sqrt(dx * dx + dy * dy + dz * dz)
    if V < v_floor:
        V = v_floor
    return V
