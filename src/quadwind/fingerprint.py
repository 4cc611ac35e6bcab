"""A fingerprint of the code that produces numbers, for caches that must not go stale.

Two caches depend on more than a version string:

- numba's on-disk cache is invalidated only when the *decorated function's own file*
  changes, not when a function it calls (or inlines) from another file does.
  :func:`refresh_numba_cache` deletes the cached machine code of every package file whose
  code, or the code of a package file it imports (directly or not), changed since it was
  written, so a kernel edit can never run stale code, and an edit recompiles only what
  depends on it.
- results reused by ``quadwind reproduce`` and ``quadwind sweep`` are keyed on
  :func:`code_fingerprint`, so a code change recomputes them.

What counts as a change of *code* is :func:`code_digest`: the file's syntax tree without its
docstrings, so a comment, a docstring or a layout change (ruff format) recompiles nothing.
"""

from __future__ import annotations

import ast
import errno
import hashlib
import importlib.util
import json
import os
import secrets
from functools import lru_cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
# the package's folder as Python imported it (numba names its cache folders after this path,
# symlinks unresolved)
SOURCE = Path(os.path.dirname(os.path.abspath(__file__)))
STAMP = "quadwind-code.stamp"


def digest(paths, root: Path | None = None) -> str:
    """A hash of the files ``paths``: their names relative to ``root`` and their bytes."""
    root = PACKAGE if root is None else root
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of every Python source file of the package."""
    return digest(PACKAGE.rglob("*.py"))


# what marks a file whose code ends up in machine code: jitted functions, and the numba
# extensions (overloads, intrinsics) they call
_JIT_MARKS = ("njit", "@overload", "@intrinsic")


def code_digest(text: str) -> str:
    """Hash of the code in Python source ``text``: its syntax tree, docstrings left out.

    Comments, docstrings, blank lines and layout do not change it; any change to what the
    code does (an operator, a constant, a name, a default) does.  Text that does not parse
    is hashed as it is.
    """
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return hashlib.sha256(text.encode()).hexdigest()[:16]
    return _tree_digest(tree)


def _tree_digest(tree: ast.Module) -> str:
    """:func:`code_digest` of a parsed module (its docstrings are taken out of ``tree``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
    return hashlib.sha256(ast.dump(tree, include_attributes=False).encode()).hexdigest()[:16]


def _module_of(rel: str) -> tuple[str, bool]:
    """The dotted name of package file ``rel`` (``kernels/loop.py``) and whether it is a
    package's ``__init__``."""
    parts = rel[:-3].split("/")
    init = parts[-1] == "__init__"
    if init:
        parts = parts[:-1]
    return ".".join(["quadwind", *parts]), init


def _file_of(module: str, root: Path) -> str | None:
    """The package file (relative to ``root``) of dotted ``module``, if it is one."""
    parts = module.split(".")
    if parts[0] != "quadwind":
        return None
    base = Path(*parts[1:]) if len(parts) > 1 else Path()
    for cand in (base.with_suffix(".py") if len(parts) > 1 else None, base / "__init__.py"):
        if cand is not None and (root / cand).is_file():
            return cand.as_posix()
    return None


def package_imports(text: str, module: str | None = None, root: Path | None = None) -> set:
    """The package files (relative paths) that source ``text`` imports.

    ``module``: the dotted name of the file the text is (``quadwind.kernels.loop``), for
    its relative imports; a plug-in (None) has only absolute ones.  ``from X import y``
    counts ``X`` and, when ``y`` is a submodule of ``X``, ``X.y`` too.
    """
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return set()
    return _tree_imports(tree, module, PACKAGE if root is None else root)


def _tree_imports(tree: ast.Module, module: str | None, root: Path) -> set:
    """:func:`package_imports` of a parsed module."""
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if module is None:
                    continue
                pkg = module.split(".")[:-1]  # the package the file is in
                base = pkg[: len(pkg) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] + [f"{target}.{a.name}" for a in node.names]
        for name in names:
            f = _file_of(name, root)
            if f is not None:
                out.add(f)
    return out


def _scan(root: Path, rel: str, text: str) -> tuple:
    module, init = _module_of(rel)
    # a package's __init__ resolves its relative imports from the package itself
    own = module + ".__init__" if init else module
    jitted = any(m in text for m in _JIT_MARKS)
    try:  # parsed once for both: the code's digest and the package files it imports
        tree = ast.parse(text)
    except SyntaxError:
        return code_digest(text), jitted, []
    imports = _tree_imports(tree, own, root)
    return _tree_digest(tree), jitted, sorted(imports)


@lru_cache(maxsize=4)
def _graph(root: Path = PACKAGE) -> dict:
    """``{file: (code digest, jitted?, imported files)}`` of every source file under ``root``.

    Parsing every file costs half a second, too much for ``import quadwind``: a file's entry
    is kept in ``__pycache__/quadwind-graph.json`` beside the kernels, keyed by its size and
    modification time, and only files whose stat changed are parsed again.
    """
    # beside the kernels; in quadwind's cache for a read-only install
    tag = hashlib.sha256(str(root).encode()).hexdigest()[:12]
    places = (root / "kernels" / "__pycache__", cache_root() / "graph" / tag)
    memo = {}
    for place in places:
        try:
            memo = json.loads((place / "quadwind-graph.json").read_text())
            break
        except (OSError, ValueError):
            continue
    if not isinstance(memo, dict):
        memo = {}
    out, fresh, changed = {}, {}, False
    for p in sorted(root.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        rel = p.relative_to(root).as_posix()
        st = p.stat()
        key = [st.st_size, st.st_mtime_ns]
        entry = memo.get(rel)
        if not (isinstance(entry, list) and len(entry) == 5 and entry[:2] == key):
            entry = [*key, *_scan(root, rel, p.read_text())]
            changed = True
        fresh[rel] = entry
        out[rel] = (entry[2], entry[3], frozenset(entry[4]))
    if changed or len(fresh) != len(memo):
        for place in places:
            try:
                place.mkdir(parents=True, exist_ok=True)
                tmp = write_new(place / "quadwind-graph.json", json.dumps(fresh).encode())
                os.replace(tmp, place / "quadwind-graph.json")
                break
            except OSError:  # a read-only install: the next place
                continue
    return out


def dependency_digest(files, root: Path | None = None) -> str:
    """Hash of the code of the jitted package files that ``files`` are or import, at any
    depth: what machine code compiled from ``files`` depends on."""
    graph = _graph(PACKAGE if root is None else root)
    seen, todo = set(), [f for f in files if f in graph]
    while todo:
        f = todo.pop()
        if f not in seen:
            seen.add(f)
            todo.extend(graph[f][2] - seen)
    h = hashlib.sha256()
    for f in sorted(seen):
        if graph[f][1]:
            h.update(f"{f}\0{graph[f][0]}\0".encode())
    return h.hexdigest()[:16]


def module_file(module: str) -> str | None:
    """The package file of dotted ``module`` (``quadwind.models.controllers.se3``), or None."""
    return _file_of(module, PACKAGE)


def jitted_files() -> list[Path]:
    """The package's source files that hold jitted functions or numba extensions."""
    return [PACKAGE / rel for rel, (_c, jitted, _i) in _graph(PACKAGE).items() if jitted]


def write_new(path: Path, data: bytes) -> Path:
    """Write ``data`` into a new hidden file beside ``path``, to be renamed into place.

    The name (``.NAME.PID.TOKEN.tmp``) carries a random token, and the file is created
    exclusively without following a symlink: an entry planted under a temporary name (a
    symlink to a file elsewhere) is never written through.

    Returns
    -------
    Path
        The new file, holding ``data``.
    """
    path = Path(path)
    flags = os.O_CREAT | os.O_EXCL | os.O_WRONLY | getattr(os, "O_NOFOLLOW", 0)
    for _ in range(64):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name beside it", str(path))


def cache_root() -> Path:
    """quadwind's own cache directory: generated flight kernels and shipped plug-ins.

    ``QUADWIND_CACHE_DIR`` if set, else ``NUMBA_CACHE_DIR/quadwind`` if that is set, else
    ``$XDG_CACHE_HOME/quadwind`` (``~/.cache/quadwind``).
    """
    if os.environ.get("QUADWIND_CACHE_DIR"):
        return Path(os.environ["QUADWIND_CACHE_DIR"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "quadwind"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "quadwind"


def _writable(folder: str) -> bool:
    """Whether a file can be made in ``folder``, or in the folder that would hold it."""
    while not os.path.isdir(folder):
        parent = os.path.dirname(folder)
        if parent == folder:
            return False
        folder = parent
    return os.access(folder, os.W_OK | os.X_OK)


def numba_cache_folder(source_dir) -> Path:
    """The folder numba keeps the machine code of the jitted functions of ``source_dir`` in.

    numba's own order of places (``numba.core.caching``'s locators, not public API): the
    folder ``NUMBA_CACHE_DIR`` names, else the source folder's ``__pycache__`` if numba can
    write there, else the user's cache (``$XDG_CACHE_HOME/numba``, ``~/.cache/numba``); the
    shared two keep a folder's files under its name and the SHA-1 of its path.
    """
    source_dir = os.path.abspath(source_dir)
    hashed = hashlib.sha1(source_dir.encode()).hexdigest()  # numba's name, not a secret
    sub = f"{os.path.basename(source_dir)}_{hashed}"
    if os.environ.get("NUMBA_CACHE_DIR") and _writable(os.environ["NUMBA_CACHE_DIR"]):
        return Path(os.environ["NUMBA_CACHE_DIR"], sub)
    in_tree = os.path.join(source_dir, "__pycache__")
    if _writable(in_tree):
        return Path(in_tree)
    return Path(os.getenv("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "numba", sub)


def point_numba_cache() -> None:
    """Cache numba's machine code of the package under ``QUADWIND_CACHE_DIR`` when the
    package's own folders are read-only (a root-owned ``site-packages``, a container).

    numba caches beside the source, else in the user's cache; with neither writable (a
    read-only install and an unwritable home) every jitted function of the package failed
    with "cannot cache function ...: no locator available", though quadwind's own cache
    folder was writable.  Sets ``NUMBA_CACHE_DIR`` to ``QUADWIND_CACHE_DIR/numba``, before
    numba is imported; a ``NUMBA_CACHE_DIR`` of the user's is left as it is.  Without
    ``QUADWIND_CACHE_DIR`` nothing is set: numba then goes to the user's cache by itself
    (``~/.cache/numba``, beside :func:`cache_root`'s ``~/.cache/quadwind``), and a
    ``NUMBA_CACHE_DIR`` set here would move :func:`cache_root`, which follows it.
    """
    if os.environ.get("NUMBA_CACHE_DIR") or not os.environ.get("QUADWIND_CACHE_DIR"):
        return
    if _writable(str(SOURCE / "kernels" / "__pycache__")):
        return
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(os.environ["QUADWIND_CACHE_DIR"], "numba")


def _numba_version() -> str:
    """numba's version, read from its files: ``import quadwind`` imports neither numba (0.2 s)
    nor ``importlib.metadata`` (0.05 s), so that the script can hand a command to a server
    (quadwind.cli.serve) at once."""
    spec = importlib.util.find_spec("numba")
    where = (spec.submodule_search_locations or [None])[0] if spec else None
    if where is not None:
        text = Path(where, "_version.py").read_text()  # versioneer's: the version and revision
        for line in text.splitlines():
            if line.strip().startswith('"version":'):
                return line.split(":", 1)[1].strip().strip('",')
    import numba  # an install without versioneer's file

    return numba.__version__


def refresh_numba_cache() -> None:
    """Drop the cached machine code of the package files whose code changed since written.

    A file's cache is stale when its own code or that of a jitted package file it imports
    (at any depth: numba inlines across files) changed (:func:`dependency_digest`); the
    stamp beside the kernels' machine code records each file's digest, and only stale
    files' caches go, wherever numba keeps them (:func:`numba_cache_folder`: beside the
    sources, in ``NUMBA_CACHE_DIR`` or in the user's cache).  A new numba drops them all.
    Best effort: a cache folder nobody may write is left alone.
    """
    try:
        graph = _graph(PACKAGE)
        now = {rel: dependency_digest([rel]) for rel, (_c, jitted, _i) in graph.items() if jitted}
        # where numba caches this package's code: its __pycache__, or elsewhere for a
        # read-only install or a NUMBA_CACHE_DIR (what it compiled there goes stale too)
        stamp = numba_cache_folder(SOURCE / "kernels") / STAMP
        try:
            before = json.loads(stamp.read_text())
        except (OSError, ValueError):
            before = {}
        if not isinstance(before, dict) or before.get("numba") != _numba_version():
            before = {}
        files = before.get("files", {}) if isinstance(before.get("files"), dict) else {}
        if files == now and before:
            return
        for rel, key in now.items():
            if files.get(rel) != key:
                src = SOURCE / rel
                for pat in ("*.nbi", "*.nbc"):
                    for f in numba_cache_folder(src.parent).glob(f"{src.stem}.{pat}"):
                        f.unlink(missing_ok=True)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        doc = {"numba": _numba_version(), "files": now}
        os.replace(write_new(stamp, json.dumps(doc, sort_keys=True).encode()), stamp)
    except OSError:
        pass
