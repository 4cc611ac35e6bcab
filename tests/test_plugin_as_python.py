"""A plug-in run as plain Python (``NUMBA_DISABLE_JIT=1``) fails as its compiled run does."""

import os
import subprocess
import sys
import textwrap

# a path whose height divides by a NumPy zero from t = 0.05 s: as Python, NumPy's division
# gives inf (and the flight "diverged"); compiled, numba raises ZeroDivisionError
NUMPY_DIVIDES = textwrap.dedent(
    """
    from typing import NamedTuple
    import numpy as np
    from numba import njit
    from quadwind.models import Trajectory, register

    class P(NamedTuple):
        z: float

    def build(ctx, section):
        return P(5.0)

    @njit(cache=True)
    def desired(p, t):
        z3 = (0.0, 0.0, 0.0)
        d = np.ones(1)[0]
        if t >= 0.05:
            d = np.zeros(1)[0]
        return ((0.0, 0.0, p.z + 0.5 * t / d), z3, z3, z3, z3), (0.0, 0.0, 0.0)

    register(Trajectory(name="numpy-divides", desired=desired, build=build))
    """
)


def test_a_numpy_division_by_zero_as_python_is_the_compiled_runs_zero_division(tmp_path):
    plugin = tmp_path / "numpy_divides.py"
    plugin.write_text(NUMPY_DIVIDES)
    line = next(n for n, t in enumerate(NUMPY_DIVIDES.splitlines(), 1) if "/ d" in t)
    argv = ["run", "hover", "--plugin", str(plugin), "--set", "trajectory.kind=numpy-divides"]
    argv += ["--set", "controller.kind=pd", "--set", "simulation.duration=0.1", "--quiet"]
    p = subprocess.run(
        [sys.executable, "-m", "quadwind", *argv, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
    )
    err = p.stderr.strip()
    assert p.returncode == 3 and err.count("\n") == 0, err
    assert "raised ZeroDivisionError in the flight: division by zero" in err, err
    assert err.endswith(f"(at {plugin} line {line})"), err
    assert "diverged" not in err
