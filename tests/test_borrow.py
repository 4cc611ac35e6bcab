"""kernels.borrow: views without reference counts, and what they are for."""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array

from quadwind import fingerprint
from quadwind.kernels.borrow import borrow, release


@njit
def _write_through(a):
    b = borrow(a)
    b[1] = 7.0
    v = borrow(a.reshape(2, 3))[1]  # a view of a view: still the owner's memory
    v[2] = -1.0
    return b.shape[0], b.strides[0], b.ctypes.data == a.ctypes.data


def test_a_borrowed_view_is_the_owners_memory_shape_and_strides():
    a = np.zeros(6)
    n, stride, same = _write_through(a)
    assert (n, stride, same) == (6, 8, True)
    assert a[1] == 7.0 and a[5] == -1.0


@intrinsic
def _meminfo(typingctx, arr):
    """The address of ``arr``'s meminfo (0: no reference count)."""

    def codegen(context, builder, sig, args):
        a = make_array(sig.args[0])(context, builder, args[0])
        return builder.ptrtoint(a.meminfo, context.get_value_type(types.intp))

    return types.intp(arr), codegen


@njit
def _meminfos(n):
    own = np.ones((3, n))
    b = borrow(own)
    row = b[1]  # what the flight loop does with its stage buffer
    out = (_meminfo(own), _meminfo(own[1]), _meminfo(b), _meminfo(row), row[0] + b[2, 1])
    release(own)
    return out


def test_a_borrowed_view_and_its_views_carry_no_reference_count():
    # a null meminfo is what makes numba's count operations on the view no-ops (LLVM
    # removes them after inlining NRT_incref's null test): the flight loop's speed-up
    own, own_row, view, view_row, value = _meminfos(4)
    assert own != 0 and own_row == own  # a plain view shares (and counts) its owner
    assert view == 0 and view_row == 0
    assert value == 2.0


def test_the_cache_fingerprint_covers_numba_extensions():
    files = {p.relative_to(fingerprint.PACKAGE).as_posix() for p in fingerprint.jitted_files()}
    # borrow.py has no njit, only intrinsics whose code ends up in every flight kernel
    assert {"kernels/borrow.py", "kernels/loop.py", "kernels/dynamics.py"} <= files
    assert "cli/commands.py" not in files
