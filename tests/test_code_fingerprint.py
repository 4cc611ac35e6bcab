"""What recompiles: an edit of what code does, and only what depends on it.

A comment, a docstring or a reformatting is no change of code (``fingerprint.code_digest``);
an edit of one file changes the dependency digest of the files that import it, at any depth,
and of no other; a plug-in edited only in its comments loads the machine code compiled
before, in a new process, and an edit of one line of its arithmetic compiles again: a
controller's law alone (it is called by address), not the flight loop.
"""

import os
import textwrap

import numpy as np
from test_plugins import PROBE_WIND, WIND_V1, _probe

from quadwind import fingerprint
from quadwind.fingerprint import code_digest, dependency_digest, package_imports

SOURCE = textwrap.dedent(
    '''
    """A module."""
    from numba import njit

    K = 2.0


    @njit(cache=True)
    def f(x):
        """Twice x."""
        return K * x  # the gain
    '''
)


def test_comments_docstrings_and_layout_are_not_code():
    base = code_digest(SOURCE)
    same = (
        SOURCE.replace("# the gain", "# a comment that says more")
        .replace('"""Twice x."""', '"""Twice x, documented at length."""')
        .replace('"""A module."""', "")
        .replace("return K * x", "return (K *\n            x)")
        + "\n\n# the end\n"
    )
    assert code_digest(same) == base
    for edit in (("K * x", "K + x"), ("K = 2.0", "K = 3.0"), ("def f(x)", "def f(y)")):
        changed = SOURCE.replace(*edit)
        if edit[0] == "def f(x)":
            changed = changed.replace("K * x", "K * y")
        assert code_digest(changed) != base, edit


def test_a_string_that_is_not_a_docstring_is_code():
    text = "def f():\n    x = 1\n    'not a docstring'\n    return x\n"
    assert code_digest(text) != code_digest(text.replace("'not a docstring'", "'other'"))


def _package(root, files):
    for rel, text in files.items():
        p = root / "quadwind" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    fingerprint._graph.cache_clear()
    return root / "quadwind"


def test_an_edit_changes_the_digest_of_what_imports_it_and_nothing_else(tmp_path):
    files = {
        "__init__.py": "",
        "kernels/__init__.py": "",
        "kernels/quat.py": "from numba import njit\n@njit\ndef q(x):\n    return x\n",
        "kernels/rotors.py": "from numba import njit\nfrom .quat import q\n@njit\ndef r(x):\n"
        "    return q(x)\n",
        "models/__init__.py": "",
        "models/a.py": "from numba import njit\nfrom ..kernels.rotors import r\n@njit\ndef a(x):\n"
        "    return r(x)\n",
        "models/b.py": "from numba import njit\n@njit\ndef b(x):\n    return x\n",
    }
    root = _package(tmp_path, files)
    assert package_imports(files["models/a.py"], "quadwind.models.a", root) == {"kernels/rotors.py"}
    before = {f: dependency_digest([f], root) for f in ("models/a.py", "models/b.py")}
    # a comment in the file two imports away: nothing changes
    (root / "kernels/quat.py").write_text(files["kernels/quat.py"] + "# a note\n")
    fingerprint._graph.cache_clear()
    assert {f: dependency_digest([f], root) for f in before} == before
    # its code: a.py (which imports rotors, which imports quat) changes, b.py does not
    (root / "kernels/quat.py").write_text(files["kernels/quat.py"].replace("x\n", "2 * x\n"))
    fingerprint._graph.cache_clear()
    after = {f: dependency_digest([f], root) for f in before}
    assert after["models/a.py"] != before["models/a.py"]
    assert after["models/b.py"] == before["models/b.py"]
    fingerprint._graph.cache_clear()


def test_a_plugin_edited_in_its_comments_loads_its_compiled_kernel_and_its_code_compiles(
    tmp_path,
):
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(tmp_path / "cache"))
    script = tmp_path / "probe.py"
    script.write_text(PROBE_WIND)
    plugin = tmp_path / "probe_model.py"
    plugin.write_text(WIND_V1)
    first = _probe(script, plugin, env)
    assert first["misses"] == 1 and first["value"] == 5.25
    # a comment, a docstring and a reformatting: a new process loads the machine code
    cosmetic = WIND_V1.replace("SPEED = 5.0", "# the speed at t = 0\nSPEED = 5.0  # m/s")
    cosmetic = cosmetic.replace(
        "def at_time(p, t):\n", 'def at_time(p, t):\n    """The speed at t."""\n'
    )
    cosmetic = cosmetic.replace(
        "return (p.w + 0.5 * t,)", "return (\n        p.w + 0.5 * t,\n    )"
    )
    assert cosmetic != WIND_V1
    plugin.write_text(cosmetic)
    second = _probe(script, plugin, env)
    assert second["misses"] == 0 and second["hits"] == 1, second
    assert second["value"] == 5.25
    # one line of arithmetic: compiled again, and the new code flies
    plugin.write_text(cosmetic.replace("p.w + 0.5 * t", "p.w + 0.9 * t"))
    third = _probe(script, plugin, env)
    assert third["misses"] == 1 and third["value"] == 5.0 + 0.9 * 0.5


def test_a_copy_of_a_plugin_elsewhere_names_its_own_file(tmp_path):
    # two files of the same code share their compiled kernel, not their origin: the second
    # path's models were told they came from the first (a rerun's config named that file)
    from test_plugins import PATH_V1

    from quadwind import plugins
    from quadwind.models import get

    text = PATH_V1.replace("probe-path", "copied-path")
    first, second = tmp_path / "a" / "copied.py", tmp_path / "b" / "copied.py"
    for f in (first, second):
        f.parent.mkdir()
        f.write_text(text)
    plugins.load_file(first)
    assert get("trajectory", "copied-path").source["file"] == str(first.resolve())
    plugins.load_file(second)
    assert get("trajectory", "copied-path").source["file"] == str(second.resolve())


LAW_V1 = textwrap.dedent(
    """
    from dataclasses import dataclass
    from typing import NamedTuple

    from numba import njit

    from quadwind.models import Controller, register
    from quadwind.schema import param

    TOKEN = {token}


    @dataclass(frozen=True)
    class Gains:
        k: float = param(2.0, doc="height gain, 1/s^2")


    class P(NamedTuple):
        k: float
        token: float


    def build(ctx, section):
        return P(section.k, TOKEN)


    @njit(cache=True)
    def law(p, veh, t, x, rd, psi, mem):
        U1 = veh.m * (veh.g + p.k * (rd[0][2] - x[2]) - 2.0 * x[5])
        return U1, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), mem, (p.token,)


    register(
        Controller(
            name="probe-law",
            law=law,
            build=build,
            section=Gains,
            columns=(("probe_token", "-", "the plug-in's token"),),
        )
    )
    """
)

PROBE_LAW = """
import json, sys
import numpy as np
import quadwind
from quadwind import plugins, sim
plugins.load_files([sys.argv[1]])
cfg = quadwind.load("hover", ["controller.kind=probe-law", "simulation.duration=0.05"])
args = sim.kernel_args(cfg)
law = {}
fn, fargs = sim.flight(cfg, args, timing=law)
log = np.empty((sim.n_log_rows(cfg), args.lay.ncol))
call = (*fargs, sim.sensor_rng(cfg), *sim.turbulence_rng(cfg), log)
loop = sim._compile(fn, call, list(sim.flight_specs(cfg).values()), announce=False)
code, n, _ = fn(*call)
u1 = [c[0] for c in sim.columns(cfg)].index("U1")
print(json.dumps({"law": law["law"], "loop": loop["compile"], "U1": float(log[n - 1, u1])}))
"""


def test_a_controller_law_edit_compiles_the_law_alone_and_a_comment_compiles_nothing(tmp_path):
    # the suite's own cache: the loop of every short-form law may be there already, or not;
    # the law's token makes it new to any cache
    import secrets

    script = tmp_path / "probe.py"
    script.write_text(PROBE_LAW)
    plugin = tmp_path / "probe_law.py"
    token = float(secrets.randbits(40))
    plugin.write_text(LAW_V1.replace("{token}", repr(token)))
    first = _probe(script, plugin, dict(os.environ))
    assert first["law"] == "compiled"
    # a comment, a docstring: the law's machine code loads, and so does the loop
    cosmetic = LAW_V1.replace("TOKEN = {token}", "# a token\nTOKEN = {token}  # new to a cache")
    cosmetic = cosmetic.replace(
        "def law(p, veh, t, x, rd, psi, mem):\n",
        'def law(p, veh, t, x, rd, psi, mem):\n    """Height only."""\n',
    )
    plugin.write_text(cosmetic.replace("{token}", repr(token)))
    second = _probe(script, plugin, dict(os.environ))
    assert (second["law"], second["loop"]) == ("loaded", "loaded"), second
    assert second["U1"] == first["U1"]
    # one line of arithmetic: the law compiles, alone; the loop is the one in the cache
    edited = cosmetic.replace("(veh.g + p.k", "(1.01 * veh.g + p.k")
    plugin.write_text(edited.replace("{token}", repr(token)))
    third = _probe(script, plugin, dict(os.environ))
    assert (third["law"], third["loop"]) == ("compiled", "loaded"), third
    assert third["U1"] != first["U1"]  # and the new code flies


def test_a_law_that_raises_by_address_stops_its_flight_keeps_its_rows_and_names_itself(
    tmp_path,
):
    import math

    import quadwind
    from quadwind import plugins

    # from t = 0.025 s the law divides by zero: numba raises ZeroDivisionError in the cfunc
    text = (
        LAW_V1.replace("{token}", "1.5")
        .replace(
            "    return U1,",
            "    U1 = U1 / (0.03 - t) if t < 0.025 else U1 / (t - t)\n    return U1,",
        )
        .replace('name="probe-law"', 'name="raising-law"')
    )
    plugin = tmp_path / "raising_law.py"
    plugin.write_text(text)
    plugins.load_files([plugin])
    cfg = quadwind.load("hover", ["controller.kind=raising-law", "simulation.duration=0.1"])
    res = quadwind.simulate(cfg)
    assert res.status.state == "error" and not res.status.ok
    assert str(plugin) in res.status.reason and "'raising-law'" in res.status.reason
    assert "its law raised an exception" in res.status.reason
    # it stops at the step whose law raised, 0.025 s; the rows before it are kept
    assert math.isclose(res.status.time, 0.025, abs_tol=1e-12)
    assert len(res) == 25 and math.isclose(res.t[-1], 0.024, abs_tol=1e-12)
    assert np.isfinite(res.data).all()


def test_a_plugin_law_that_returns_nan_is_named_not_taken_for_the_states_divergence(tmp_path):
    import math

    import quadwind
    from quadwind import plugins

    # from t = 0.03 s a sqrt of a negative number: NaN in compiled code, not an exception
    text = (
        LAW_V1.replace("{token}", "2.5")
        .replace("from numba import njit", "import math\n\nfrom numba import njit")
        .replace("    return U1,", "    U1 = U1 * math.sqrt(0.03 - t)\n    return U1,")
        .replace('name="probe-law"', 'name="nan-law"')
    )
    plugin = tmp_path / "nan_law.py"
    plugin.write_text(text)
    plugins.load_files([plugin])
    res = quadwind.simulate(quadwind.load("hover", ["controller.kind=nan-law"]))
    assert res.status.state == "error" and math.isclose(res.status.time, 0.031, abs_tol=1e-12)
    assert str(plugin) in res.status.reason and "non-finite thrust" in res.status.reason
    assert len(res) == 31 and np.isfinite(res.data).all()  # the rows before it, all finite
