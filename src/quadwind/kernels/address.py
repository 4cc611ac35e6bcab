"""A controller law compiled alone and called through its machine-code address.

The flight loop of a combination is compiled once for the *shape* of a short-form
controller, not for the controller itself: the law is compiled on its own, in a ``cfunc``
(:mod:`quadwind.address` generates and caches it), and the loop calls it through the address
it is given at run time.  Editing a law, or flying another one, then compiles that law alone
(seconds), and the loop's machine code is loaded from the cache.

The law's inputs and outputs cross the call as flat ``float64`` buffers:

* ``pb``: the law's parameter bundle ``p``, flattened (:func:`quadwind.address.flatten`);
* ``vb``: the controller's vehicle model ``veh``, flattened;
* ``xb``: the state ``x`` the controller reads (the truth or the estimate), ``NX`` floats;
* ``ib``: ``[t, rd (5 x 3), psi (3), mem (nmem)]``;
* ``ob``: ``[U1, u2 (3), q_d (4), mem (nmem), diag (ndiag)]``.

The call returns 0, :data:`RAISED` when the law raised (its exception is lost in the call:
the flight stops with :data:`quadwind.kernels.status.STATUS_LAW`), or, for a plug-in's law,
:data:`NONFINITE` when its thrust, torque or attitude is not finite
(:data:`~quadwind.kernels.status.STATUS_LAW_NONFINITE`: the plug-in's, not "the state became
non-finite").  The arithmetic is the law's own, in
the same order, without fast-math, so the results are the same bits as the law inlined.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic
from numba.extending import overload

from .borrow import borrow
from .rotors import allocate_into

# offsets in ``ib`` and ``ob``
IB_T = 0
IB_RD = 1
IB_PSI = 16
IB_MEM = 19
OB_U1 = 0
OB_U2 = 1
OB_QD = 4
OB_MEM = 8

_P = types.CPointer(types.float64)

RAISED = 1  # the law raised
NONFINITE = 2  # a plug-in's law returned a NaN or infinite thrust, torque or attitude


class LawByAddress(NamedTuple):
    """What the loop needs to call a law compiled alone: its address and its buffers."""

    addr: int  # the cfunc's address (changes per process; an argument, not a constant)
    pb: np.ndarray  # the law's parameters, flattened
    vb: np.ndarray  # the controller's vehicle model, flattened
    nmem: int  # floats of the law's memory
    ndiag: int  # floats of its diagnostics


@intrinsic
def data_pointer(typingctx, arr):
    """The address of a contiguous array's first element, as a ``double*``."""

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return _P(arr), codegen


@intrinsic
def call_law(typingctx, addr, pb, vb, xb, ib, ob):
    """Call the function at ``addr`` as ``int64 f(double*, double*, double*, double*, double*)``."""

    def codegen(context, builder, signature, args):
        dp = ir.PointerType(ir.DoubleType())
        fnty = ir.FunctionType(ir.IntType(64), [dp] * 5)
        return builder.call(builder.inttoptr(args[0], fnty.as_pointer()), args[1:])

    return types.int64(addr, pb, vb, xb, ib, ob), codegen


class LawWork(NamedTuple):
    """The loop's view of a law called by address, for one flight.

    Every array is a view without a reference count (:func:`quadwind.kernels.borrow.borrow`):
    counted, the arrays' atomic reference counts at each call cost a tenth of a step.  The
    parameter buffers are the caller's (alive for the call), the work buffers a slice each
    of one array the loop allocates and releases after the loop (:func:`law_buffers`).
    """

    addr: int
    pb: np.ndarray
    vb: np.ndarray
    ib: np.ndarray
    ob: np.ndarray
    failed: np.ndarray  # [0]: the code of the call that failed (0: none)
    nmem: int
    ndiag: int


def _by_address(cp) -> bool:
    return isinstance(cp, types.BaseNamedTuple) and cp.instance_class is LawByAddress


def law_buffers(cp):
    """This flight's work buffers of a law called by address (none for any other controller):
    the loop owns them and releases them after its last step."""
    return np.zeros(0)


@overload(law_buffers, inline="always")
def _law_buffers(cp):
    if not _by_address(cp):
        return lambda cp: np.zeros(0)
    return lambda cp: np.zeros(IB_MEM + cp.nmem + OB_MEM + cp.nmem + cp.ndiag + 1)


def prepare_law(cp, mem0, buf):
    """``(cpw, mem)``: the bundle the loop passes to its controller step, and its first memory.

    For a law called by address: its :class:`LawWork` over ``buf`` (:func:`law_buffers`,
    borrowed), with ``mem0`` copied in (``mem`` is then a placeholder the step ignores).  Any
    other controller: ``cp`` and ``mem0`` unchanged (the step inlined into the loop).
    """
    return cp, mem0


@overload(prepare_law, inline="always")
def _prepare_law(cp, mem0, buf):
    if not _by_address(cp):
        return lambda cp, mem0, buf: (cp, mem0)

    def impl(cp, mem0, buf):
        ni = IB_MEM + cp.nmem
        no = OB_MEM + cp.nmem + cp.ndiag
        for i in range(cp.nmem):
            buf[IB_MEM + i] = mem0[i]
        work = LawWork(
            cp.addr,
            borrow(cp.pb),
            borrow(cp.vb),
            buf[:ni],
            buf[ni : ni + no],
            buf[ni + no :],
            cp.nmem,
            cp.ndiag,
        )
        return work, 0.0

    return impl


def law_failed(cpw):
    """The code of the law's failed call: 0 none, :data:`RAISED`, :data:`NONFINITE` (a
    plug-in's command); 0 at compile time when the controller is inlined."""
    return 0


@overload(law_failed, inline="always")
def _law_failed(cpw):
    if isinstance(cpw, types.BaseNamedTuple) and cpw.instance_class is LawWork:
        return lambda cpw: int(cpw.failed[0])
    return lambda cpw: 0


# inlined: called, it took the vehicle model's ~40 floats and the path's 15 as arguments at
# every step (11 % of a step, bench/compare.py)
@njit(cache=True, inline="always")
def address_step(cpw, veh, t, x, Om, acc, rd, psi, mem, Omc):
    """The full-form ``step`` of a law called by address (see the module docstring).

    ``Om`` and ``acc`` are not read (a short-form law does not see them); ``mem`` is a
    placeholder: the law's memory stays in ``cpw.ib`` between calls.  The rotor speeds of
    the law's thrust and torque go into ``Omc`` by the vehicle's allocation (Eq. 53).
    """
    ib = cpw.ib
    ob = cpw.ob
    ib[IB_T] = t
    for j in range(5):
        for i in range(3):
            ib[IB_RD + 3 * j + i] = rd[j][i]
    for i in range(3):
        ib[IB_PSI + i] = psi[i]
    code = call_law(
        cpw.addr,
        data_pointer(cpw.pb),
        data_pointer(cpw.vb),
        data_pointer(x),
        data_pointer(ib),
        data_pointer(ob),
    )
    if code != 0:
        cpw.failed[0] = code
    nm = cpw.nmem
    for i in range(nm):  # the law's new memory is its next call's
        ib[IB_MEM + i] = ob[OB_MEM + i]
    U1 = ob[OB_U1]
    u2 = (ob[OB_U2], ob[OB_U2 + 1], ob[OB_U2 + 2])
    qd = (ob[OB_QD], ob[OB_QD + 1], ob[OB_QD + 2], ob[OB_QD + 3])
    allocate_into(U1, u2, veh.Ainv, veh.max_rotor_speed, Omc)  # Eq. (53)
    return U1, u2, qd, 0.0, ob[OB_MEM + nm : OB_MEM + nm + cpw.ndiag]
