"""Where quadwind may write: target checks, ownership, claiming a directory, stale temps.

Rules (docs/config.md, "Output directories"):

- A target is refused before any work when it is dangerous (``.``, ``..``, ``/``, the home
  directory, the working directory or one of its ancestors), when it cannot be created
  (under a file, a dangling symlink, a name too long, a parent that is not writable), or
  when it is a file.
- A directory is *ours* only if it carries our marker :data:`MARKER` (written into every
  directory quadwind creates, with the list of files it wrote).  A non-empty directory
  that is not ours is refused, even with ``--force``: ``--force`` replaces our own output,
  never files we did not write.  Run directories written before the marker existed are
  recognised by their files (:func:`is_legacy_run`).
- A final rename never replaces a directory that appeared (or was replaced) after the
  start check: :func:`remember` notes what the check saw, :func:`unchanged` compares.
- Temporary siblings carry the writer's PID and our marker; :func:`clean_stale` removes
  those of dead writers.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import threading
from contextlib import contextmanager
from pathlib import Path

from .schema import ConfigError

#: The ownership marker: a JSON file ``{"tool": "quadwind", "kind": ..., "files": [...]}``.
MARKER = ".quadwind.json"
#: Files of a run directory as written before :data:`MARKER` existed.
LEGACY_RUN_FILES = frozenset(
    {"timeseries.parquet", "timeseries.csv", "columns.json", "config.toml", "meta.json"}
)
# the longest suffix quadwind appends to a name for its temporary siblings
_TMP_EXTRA = len(".tmp-4194304-xxxxxxxx.") + 1
_STALE = re.compile(r"^\..+\.(tmp|old)-(\d+)(-.*)?$|^\.tmp-(\d+)-.+$")


def marker_data(path: Path) -> dict | None:
    """The marker of directory ``path``, or None if it has none (or not a valid one)."""
    try:
        data = json.loads((Path(path) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("tool") == "quadwind" else None


def _files(path: Path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*") if p.is_file() and p.name != MARKER}


def write_marker(path: Path, kind: str, files=None, **extra) -> None:
    """Write our marker into directory ``path``, listing ``files`` (default: all in it)."""
    path = Path(path)
    files = sorted(_files(path) if files is None else files)
    doc = {"tool": "quadwind", "kind": kind, "files": files, **extra}
    tmp = path / f".tmp-{os.getpid()}-{MARKER}"
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, path / MARKER)


def is_legacy_run(path: Path) -> bool:
    """A run directory of an older quadwind: only run files, and a meta.json of ours."""
    names = {p.name for p in Path(path).iterdir()}
    if not names or not names <= LEGACY_RUN_FILES or "meta.json" not in names:
        return False
    try:
        return "quadwind_version" in json.loads((Path(path) / "meta.json").read_text())
    except (OSError, ValueError):
        return False


def is_ours(path: Path) -> bool:
    """Whether directory ``path`` was written by quadwind."""
    return marker_data(path) is not None or is_legacy_run(path)


def foreign_files(path: Path) -> list[str]:
    """Files in our directory ``path`` that its marker does not list (a user's additions).

    A subdirectory with a marker of its own answers for the files in it (recursively):
    ``quadwind plot RUN`` writes ``RUN/figures``, whose figures a ``run --force`` of that
    folder called "files quadwind did not write", while a user's file in it stays foreign.
    """
    path = Path(path)
    data = marker_data(path)
    if data is None:
        return []
    ours = set(data.get("files", [])) | {MARKER}
    out = []
    for dirpath, dirnames, filenames in os.walk(path):
        d = Path(dirpath)
        if d != path and marker_data(d) is not None:
            dirnames[:] = []  # the first marked folder on the way decides, by its own list
            inner = (str(d.relative_to(path) / rel) for rel in foreign_files(d))
        else:
            inner = (str((d / n).relative_to(path)) for n in filenames)
        out += [rel for rel in inner if rel not in ours]
    return sorted(out)


def add_files(path: Path, names) -> None:
    """List ``names`` (files just written into our directory ``path``) in its marker.

    A directory without our marker is left as it is: the files are then the user's folder's.
    """
    data = marker_data(path)
    if data is None:
        return
    files = sorted(set(data.get("files", [])) | set(names))
    extra = {k: v for k, v in data.items() if k not in ("tool", "kind", "files")}
    write_marker(path, data.get("kind", "run"), files=files, **extra)


def names(items, shown: int = 3) -> str:
    """The first ``shown`` of ``items``, and how many more: for a one-line message."""
    items = list(items)
    more = len(items) - shown
    return ", ".join(items[:shown]) + (f" and {more} more" if more > 0 else "")


def _dangerous(out: Path) -> str | None:
    try:
        res = out.resolve()
        cwd = Path.cwd().resolve()
    except (OSError, RuntimeError):
        return None
    if res == Path(res.anchor):
        return "is the root directory"
    if res == Path.home().resolve():
        return "is the home directory"
    if res == cwd:
        return "is the working directory"
    if res in cwd.parents:
        return "is an ancestor of the working directory"
    return None


def _name_max(d: Path) -> int:
    try:
        return os.pathconf(d, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def check_target(out, what: str = "--out") -> Path:
    """Refuse an output path that quadwind must not or cannot write; return it resolved.

    A symlink to a directory is followed (its target is written, the link stays); a
    dangling one is refused.  Nothing is created: the nearest existing ancestor must be a
    writable directory.
    """
    if not os.fspath(out):  # Path("") is ".", the working directory: say what was given
        raise ConfigError(f"{what} '': an empty path; name a new directory")
    out = Path(out)
    why = _dangerous(out)
    if why:
        raise ConfigError(f"{what} {out}: {why}; name a new directory below it")
    if out.name in ("", ".", ".."):
        raise ConfigError(f"{what} {out}: refusing a '.' or '..' target; name a new directory")
    if out.is_symlink():
        if not out.exists():
            raise ConfigError(f"{what} {out}: is a dangling symlink (to {os.readlink(out)})")
        out = out.resolve()
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{what} {out}: exists and is not a directory")
    anc = nearest_dir(out, what)
    for part in out.absolute().relative_to(anc).parts:
        if len(part.encode()) > _name_max(anc):
            raise ConfigError(f"{what} {out}: the name {part[:20]}... is too long")
    if len(out.name.encode()) + _TMP_EXTRA > _name_max(anc):
        raise ConfigError(
            f"{what} {out}: the name is too long ({len(out.name.encode())} bytes; at most "
            f"{_name_max(anc) - _TMP_EXTRA})"
        )
    probe_write(out if out.is_dir() else anc, out, what)
    return out


def nearest_dir(out: Path, what: str = "--out") -> Path:
    """The nearest existing ancestor of ``out``, which must be a directory."""
    anc = Path(out).absolute().parent
    while not anc.exists():
        if anc.is_symlink():
            raise ConfigError(f"{what} {out}: {anc} is a dangling symlink")
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigError(f"{what} {out}: {anc} is a file, not a directory")
    return anc


def probe_write(d: Path, out, what: str = "--out") -> None:
    """Refuse ``out`` unless a file can be created in directory ``d``."""
    probe = d / f".tmp-{os.getpid()}-probe"
    try:  # the only reliable test: os.access ignores read-only mounts for root
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        os.close(fd)
        os.unlink(probe)
    except FileExistsError:
        pass
    except OSError as exc:
        raise ConfigError(
            f"{what} {out}: cannot write in {d} ({os.strerror(exc.errno or 0)})"
        ) from None


def check_owned(out: Path, force: bool, what: str = "--out") -> None:
    """Refuse a non-empty directory ``out`` unless ``force`` and it is ours, all of it."""
    if not out.is_dir() or not any(out.iterdir()):
        return
    flag = "--force" if what.startswith("--") else "force=True"  # no command line in Python
    if not is_ours(out):
        raise ConfigError(
            f"{what} {out}: directory exists, is not empty and was not written by quadwind; "
            f"choose another directory ({flag} never deletes files quadwind did not write)"
        )
    if not force:
        raise ConfigError(f"{what} {out}: directory exists and is not empty; use {flag} to replace")
    extra = foreign_files(out)
    if extra:
        raise ConfigError(
            f"{what} {out}: holds files quadwind did not write ({names(extra)}); "
            f"{flag} replaces only quadwind's own output: move them first"
        )


# what the start check saw, per target and thread (two threads may race like two
# processes): the final rename compares (see unchanged)
_seen: dict[tuple, tuple | None] = {}
_seen_lock = threading.Lock()


def _identity(out: Path):
    try:
        st = out.stat()
    except FileNotFoundError:
        return None
    nonempty = out.is_dir() and any(out.iterdir())
    return (st.st_dev, st.st_ino, nonempty)


def _key(out: Path) -> tuple:
    return (str(Path(out).absolute()), threading.get_ident())


def remember(out: Path) -> None:
    """Note what ``out`` is now (the first check of a command), unless noted already."""
    with _seen_lock:
        _seen.setdefault(_key(out), _identity(out))


def unchanged(out: Path) -> bool:
    """Whether ``out`` is what :func:`remember` saw (an empty directory may have appeared)."""
    with _seen_lock:
        before = _seen.get(_key(out), "unknown")
    if before == "unknown":
        return True
    now = _identity(out)
    if before is None:
        return now is None or not now[2]
    return now is not None and now[:2] == before[:2]


def forget(out: Path) -> None:
    """Drop what :func:`remember` noted (the write finished or failed)."""
    with _seen_lock:
        _seen.pop(_key(out), None)


def claim_empty(out: Path, what: str = "--out") -> None:
    """Create ``out`` exclusively (``mkdir``, atomic): the loser of a race gets a clear line."""
    try:
        os.mkdir(out)
    except FileExistsError:
        if any(out.iterdir()):
            raise ConfigError(
                f"{what} {out}: was created by someone else while this command ran "
                "(another quadwind into the same --out?); nothing was written"
            ) from None


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(parent: Path) -> list[Path]:
    """Remove our temporary siblings (``.NAME.tmp-PID-*``, ``.NAME.old-PID``, ``.tmp-PID-*``)
    in ``parent`` whose writer is dead; return what was removed.

    A directory is removed only if it carries our marker; a file only if it has our name
    pattern (a file quadwind was writing atomically).
    """
    removed = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _STALE.match(p.name)
        if not m:
            continue
        pid = int(m.group(2) or m.group(4))
        if _alive(pid):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                if marker_data(p) is None:
                    continue
                shutil.rmtree(p)
            elif p.is_file():
                p.unlink()
            else:
                continue
        except OSError:
            continue
        removed.append(p)
    return removed


def umask() -> int:
    """The process umask (read without changing it where the system allows)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)  # not thread-safe, hence only the fallback
    os.umask(old)
    return old


def dir_mode() -> int:
    """The mode a plain ``mkdir`` would give: 0777 minus the umask."""
    return 0o777 & ~umask()


def _in_marked_subdir(root: Path, rel: str) -> bool:
    """Whether file ``rel`` lies in a subdirectory of ``root`` that carries our marker."""
    parts = Path(rel).parts[:-1]
    return any((root.joinpath(*parts[: i + 1]) / MARKER).is_file() for i in range(len(parts)))


def open_dir(
    out, kind: str, force: bool | None, what: str = "--out", ours=None
) -> tuple[Path, set[str], dict]:
    """Check and claim a directory that a command fills in place (reproduce, sweep).

    Refuses a dangerous or unwritable target, a non-empty directory quadwind did not write
    (unless ``force``: then only files quadwind writes are touched), and a directory of
    another kind of output.  Creates ``out`` and marks it ``state = "running"``.

    ``force=None`` is a command without ``--force`` (plot, compare): the refusal does not
    offer it.

    Returns the resolved path, the files that are not ours (never to be deleted: those the
    marker recorded as foreign when quadwind first wrote here, and any file since that is
    neither listed, nor in a marked subdirectory, nor, after an interrupted command, named
    as ours by ``ours(rel_path)``), and the previous marker (``{}`` if none).
    """
    out = check_target(out, what)
    old = (marker_data(out) if out.is_dir() else None) or {}
    nonempty = out.is_dir() and any(out.iterdir())
    if old and old.get("kind") != kind:
        raise ConfigError(
            f"{what} {out}: holds quadwind {old.get('kind')} output, not a {kind}; "
            "choose another directory"
        )
    # every file inside directories that carry our marker (the runs of an interrupted
    # command): all of it is ours, though the top has no marker yet
    all_ours = nonempty and all(_in_marked_subdir(out, rel) for rel in _files(out))
    if nonempty and not old and not force and not all_ours:
        raise ConfigError(
            f"{what} {out}: directory exists, is not empty and was not written by quadwind; "
            + (
                "give a new folder (files quadwind did not write are never overwritten)"
                if force is None
                else "choose another directory, or --force to write into it (files quadwind "
                "did not write are never deleted)"
            )
        )
    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out)  # the half-written files of a killed run (write_atomic's .tmp-PID-*)
    listed = set(old.get("files", []))
    foreign = set(old.get("foreign", [])) & _files(out)
    # a finished command listed every file it wrote, so an unlisted file is the user's even
    # where quadwind would put one of its own (a figure's name); an interrupted one may have
    # written files it had not listed yet
    interrupted = old.get("state") == "running"
    for rel in _files(out) - listed - foreign:
        if _in_marked_subdir(out, rel):
            continue  # a run directory of ours
        if not (interrupted and ours is not None and ours(rel)):
            foreign.add(rel)
    # --force writes beside a user's files, never over them
    clash = sorted(rel for rel in foreign if ours is not None and ours(rel))
    if clash:
        raise ConfigError(
            f"{what} {out}: holds {names(clash)}, which quadwind did not write and "
            f"would overwrite; move {'it' if len(clash) == 1 else 'them'} first"
        )
    keep = {k: v for k, v in old.items() if k not in ("tool", "kind", "files", "state", "foreign")}
    write_marker(out, kind, files=listed, state="running", foreign=sorted(foreign), **keep)
    return out, foreign, old


@contextmanager
def claim(out, kind: str, ours, what: str = "--out"):
    """Check, claim and hold the folder of ``plot``, ``compare`` or ``Result.plot(out)``.

    Yields ``(path, foreign)`` as :func:`open_dir`.  These have no ``--force``: a folder
    that holds files quadwind did not write is refused, and a file of the user's is never
    overwritten.  The folder is locked while the command writes (``flock`` on the folder
    itself), so a second command into the same folder is refused instead of mixing its
    figures with the first one's.
    """
    p = check_target(out, what)
    p.mkdir(parents=True, exist_ok=True, mode=dir_mode())
    fd = os.open(p, os.O_RDONLY)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not on POSIX
            pass
        except BlockingIOError:
            raise ConfigError(
                f"{what} {p}: another quadwind command is writing into it; wait for it to "
                "finish, or give another folder"
            ) from None
        p, foreign, _ = open_dir(p, kind, None, what, ours=ours)
        yield p, foreign
        finish_dir(p, kind, foreign)
    finally:
        os.close(fd)


def finish_dir(out: Path, kind: str, foreign: set[str], **extra) -> None:
    """Mark ``out`` finished (the last write): every file but the ``foreign`` ones is ours."""
    files = _files(out) - set(foreign)
    write_marker(out, kind, files=files, state="finished", foreign=sorted(foreign), **extra)
