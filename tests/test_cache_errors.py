"""A full disk while numba writes its cache (a first compile) names the cache, in one line."""

import os
import subprocess
import sys

CHILD = r"""
import resource, sys
from quadwind.cli import main
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
sys.exit(main(sys.argv[2:]))
"""


def _limited(argv, env, limit=16 * 1024):
    """``quadwind argv`` in a child whose files may not grow past ``limit`` bytes: exit
    status and the last line it printed on stderr."""
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(limit), *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert p.stderr.strip(), p
    return p.returncode, p.stderr.strip().splitlines()[-1]


def test_a_file_size_limit_while_numba_writes_its_cache_names_the_cache(tmp_path):
    cache = tmp_path / "cache"
    env = dict(os.environ, QUADWIND_CACHE_DIR=str(cache), QUADWIND_SERVER="off")
    # the wind sampler of a fresh cache compiles in seconds; its machine code is larger than
    # 16 kB, so numba's write of it fails (CPython ignores SIGXFSZ: the write gets EFBIG)
    argv = ["wind", "paper-s1", "--duration", "1", "--no-figure", "--out", str(tmp_path / "w")]
    code, err = _limited(argv, env)
    assert code == 1, err
    assert err.startswith("quadwind: error: numba's cache ") and "__pycache__" in err, err
    assert str(cache) in err and "too large" in err.lower(), err
    assert not (tmp_path / "w").exists()


def test_a_file_size_limit_names_the_numba_cache_dir_numba_writes_into(tmp_path):
    # with NUMBA_CACHE_DIR set (by the user, or by quadwind for a read-only install) the
    # machine code goes there, not beside the generated module the message named
    cache, numba_dir = tmp_path / "cache", tmp_path / "numba"
    env = dict(
        os.environ,
        QUADWIND_CACHE_DIR=str(tmp_path / "warm"),
        NUMBA_CACHE_DIR=str(numba_dir),
        QUADWIND_SERVER="off",
    )
    argv = ["wind", "paper-s1", "--duration", "1", "--no-figure", "--out", str(tmp_path / "w")]
    # the package's own functions cached there first: then the generated module's, in the
    # folder of another QUADWIND_CACHE_DIR, is the one that meets the limit
    first = subprocess.run(
        [sys.executable, "-m", "quadwind", *argv], capture_output=True, env=env, timeout=600
    )
    assert first.returncode == 0, first.stderr
    env["QUADWIND_CACHE_DIR"] = str(cache)
    argv[-1] = str(tmp_path / "w2")
    code, err = _limited(argv, env)
    assert code == 1, err
    assert err.startswith(f"quadwind: error: numba's cache {numba_dir}/combinations_"), err
    assert "too large" in err.lower(), err
