"""The numba internals of ``quadwind.numba_private`` answer as they did for the numba tested.

An upgrade of numba that moves one of them fails here, by name, before a flight misreports
"compiling" or locks for nothing.
"""

import numba
import numpy as np
from numba import njit, types

from quadwind import numba_private
from quadwind.kernels.rotors import hover_speed


def test_numba_is_a_version_the_internals_were_checked_against():
    minor = ".".join(numba.__version__.split(".")[:2])
    assert minor in numba_private.TESTED, (
        f"numba {numba.__version__}: review src/quadwind/numba_private.py against it, then add "
        f"{minor!r} to its TESTED"
    )


def test_a_cached_kernel_reports_machine_code_for_its_signature_only():
    hover_speed(135.0, 9.81, 4.7e-3, 4)  # compiled or loaded: cache=True, a package file
    args = (135.0, 9.81, 4.7e-3, 4)
    sig = numba_private.argument_types(hover_speed, args)
    assert sig == (types.float64, types.float64, types.float64, types.int64)
    assert numba_private.has_machine_code(hover_speed, sig)
    assert not numba_private.has_machine_code(hover_speed, (types.float32,) * 4)
    assert numba_private.has_any_machine_code(hover_speed)
    assert numba_private.index_path(hover_speed).endswith(".nbi")


def test_an_uncached_function_has_no_index_and_plain_python_is_not_jitted():
    @njit
    def twice(x):
        return 2 * x

    assert numba_private.index_path(twice) is None
    assert not numba_private.has_any_machine_code(twice)
    twice(1.0)
    assert numba_private.has_machine_code(twice, (types.float64,))
    assert not numba_private.is_jitted(twice.py_func) and numba_private.is_jitted(twice)


def test_type_fingerprints_tell_types_apart_and_not_values():
    fp = numba_private.type_fingerprints
    assert fp((1.0, np.zeros(3))) == fp((2.0, np.ones(3)))
    assert fp((1.0, np.zeros(3))) != fp((1.0, np.zeros((3, 1))))
    assert fp(((1.0, 2.0),)) != fp(((1.0, 2.0, 3.0),))


def test_compile_types_compiles_for_a_signature_ahead_of_a_call_and_says_it_compiled():
    @njit
    def thrice(x):
        return 3 * x

    assert numba_private.compile_types(thrice, (types.float64,))
    assert numba_private.has_machine_code(thrice, (types.float64,))
    assert not numba_private.has_machine_code(thrice, (types.int64,))
    assert thrice(2.0) == 6.0 and len(thrice.overloads) == 1  # the call compiled nothing more
