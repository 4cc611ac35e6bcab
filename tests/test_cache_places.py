"""Where numba's machine code of the package goes, and that what goes stale there is dropped.

numba caches a jitted function beside its source (``__pycache__``), else in the folder
``NUMBA_CACHE_DIR`` names, else in the user's cache; a read-only install with an unwritable
home has none of these unless quadwind points numba at ``QUADWIND_CACHE_DIR``.
"""

import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

import quadwind

SRC = Path(quadwind.__file__).resolve().parent.parent


def _shared_folder(root: Path, source_dir: Path) -> Path:
    """numba's folder for ``source_dir`` under a shared cache ``root`` (its locators' name)."""
    source = os.path.abspath(source_dir)
    return root / f"{os.path.basename(source)}_{hashlib.sha1(source.encode()).hexdigest()}"


def _unshare_permitted() -> bool:
    if shutil.which("unshare") is None:
        return False
    p = subprocess.run(["unshare", "-m", "true"], capture_output=True, timeout=60)
    return p.returncode == 0


def test_a_read_only_install_and_home_cache_numba_under_quadwind_cache_dir(tmp_path):
    # the package's folder read-only (a root-owned site-packages, a container) and HOME
    # unwritable: every jitted function failed with "cannot cache function 'qmul': no
    # locator available", an internal error, though QUADWIND_CACHE_DIR was writable
    if not _unshare_permitted():
        pytest.skip("unshare -m is not permitted here (needs root or user namespaces)")
    cache, out = tmp_path / "cache", tmp_path / "w"
    line = (
        f"mount --bind {SRC} {SRC} && mount -o remount,bind,ro {SRC} && "
        f"exec {sys.executable} -m quadwind wind paper-s1 --duration 1 --no-figure --out {out}"
    )
    env = dict(
        os.environ,
        HOME="/proc",
        QUADWIND_CACHE_DIR=str(cache),
        QUADWIND_SERVER="off",
        PYTHONPATH=str(SRC),
    )
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("XDG_CACHE_HOME", None)
    p = subprocess.run(
        ["unshare", "-m", "sh", "-c", line],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert (out / "wind.parquet").is_file()
    machine = _shared_folder(cache / "numba", SRC / "quadwind" / "kernels")
    assert list(machine.glob("*.nbi")), sorted(cache.rglob("*"))


def test_stale_machine_code_in_numba_cache_dir_is_dropped(tmp_path):
    # with NUMBA_CACHE_DIR set (by the user, or for a read-only install) numba's machine
    # code of the package is there, and the refresh on import looked only beside the
    # sources: machine code compiled from an older callee would have been loaded
    root = tmp_path / "numba"
    kernels = _shared_folder(root, Path(quadwind.__file__).parent / "kernels")
    kernels.mkdir(parents=True)
    stale = kernels / "quat.qmul-1.py311.nbi"
    stale.write_text("machine code of an older quat.py")
    (kernels / "quadwind-code.stamp").write_text('{"numba": "0", "files": {}}')
    env = dict(os.environ, NUMBA_CACHE_DIR=str(root), QUADWIND_SERVER="off")
    code = (
        "import quadwind, os, sys\n"
        "from quadwind import numba_private\n"
        "from quadwind.kernels import quat\n"
        "print(os.path.dirname(numba_private.index_path(quat.qmul)))\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert p.returncode == 0, p.stderr
    assert not stale.exists()
    assert '"kernels/quat.py"' in (kernels / "quadwind-code.stamp").read_text()
    # the folder is the one numba itself uses
    assert p.stdout.strip() == str(kernels)


def test_pruned_kernels_lose_their_machine_code_in_numba_cache_dir(tmp_path, monkeypatch):
    from quadwind import dispatch

    root = tmp_path / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(root))
    d = tmp_path / "combinations"
    d.mkdir()
    (d / "flight_old.py").write_text("# an obsolete generated kernel\n")
    used = d / ".flight_old.used"
    used.touch()
    long_ago = time.time() - (dispatch.PRUNE_AFTER_DAYS + 1) * 86400
    os.utime(used, (long_ago, long_ago))
    machine = _shared_folder(root, d)
    machine.mkdir(parents=True)
    code = machine / "flight_old.step-10.py311.nbc"
    code.write_bytes(b"\0" * 64)
    dispatch._prune(d)
    assert not (d / "flight_old.py").exists()
    assert not code.exists()
