"""The compile bookkeeping of the generated kernels (``quadwind.dispatch``)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

KERNEL = "from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n"

PROBE = textwrap.dedent(
    """
    import io, json, sys
    sys.path.insert(0, sys.argv[1])
    from tiny_kernel import twice
    from quadwind.dispatch import announce_if_compiling, is_compiled

    out = {"int": is_compiled(twice, (1,)), "float": is_compiled(twice, (1.0,))}
    if sys.argv[2] == "fly":
        twice(1)
        out["int_after"] = is_compiled(twice, (1,))
        out["float_after"] = is_compiled(twice, (1.0,))
        out["any_after"] = is_compiled(twice)
        said = io.StringIO()
        out["announced"] = [announce_if_compiling(twice, said, (1.0,)) for _ in range(2)]
        out["said"] = said.getvalue()
    print(json.dumps(out))
    """
)


def _probe(tmp_path, mode):
    p = subprocess.run(
        [sys.executable, "-c", PROBE, str(tmp_path), mode], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_is_compiled_asks_for_the_types_of_the_call(tmp_path):
    # a kernel compiles once per signature: the cache holding one must not pass for another,
    # or a second process compiles it beside the first, and without the notice
    (tmp_path / "tiny_kernel.py").write_text(KERNEL)
    first = _probe(tmp_path, "fly")
    assert first["int"] is False and first["float"] is False
    assert first["int_after"] is True and first["any_after"] is True
    assert first["float_after"] is False
    assert first["announced"] == [True, False] and first["said"].count("compiling") == 1
    # a new process: nothing in memory, the int signature in numba's cache index
    second = _probe(tmp_path, "look")
    assert second == {"int": True, "float": False}
