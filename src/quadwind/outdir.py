"""Where quadwind may write: target checks, ownership, claiming a directory, stale temps.

Rules (docs/config.md, "Output directories"):

- A target is refused before any work when it is dangerous (``.``, ``..``, ``/``, the home
  directory, the working directory or one of its ancestors), when it cannot be created
  (under a file, a dangling symlink, a name too long, a parent that is not writable), or
  when it is a file.
- A directory is *ours* only if it carries our marker :data:`MARKER`, and a file in it is
  ours only if the marker records it with the size and SHA-256 it had when quadwind wrote
  it.  A marker is read as a claim, not trusted: an entry must be a plain relative path
  (no ``..``, not absolute), it is looked up by walking the directory without following
  a symlink, and a file that no longer matches its record is not ours.  Everything else
  is *foreign*: a file the marker does not list (whatever its name), a changed file, an
  entry of a marker that records no hashes (an older quadwind's), every symlink, and a
  marked folder the marker does not list as its own (a run copied into another run).
  A foreign entry is named, never deleted, replaced or written through.
- A non-empty directory that is not ours is refused, even with ``--force``: ``--force``
  replaces our own output, never files we did not write.
- A command filling a directory in place (:func:`open_dir`) journals each file it writes
  (:func:`record`, called by :func:`quadwind.output.write_atomic` before its rename) into
  :data:`JOURNAL`: a killed command's files are still provably ours when it resumes, and a
  file is never adopted for its name.
- A final rename never replaces a directory that appeared (or was replaced) after the
  start check: :func:`remember` notes what the check saw, :func:`unchanged` compares.
- A temporary file is created new for each write (:func:`fresh_temp`: a random name,
  ``O_CREAT | O_EXCL | O_NOFOLLOW``), never opened through an entry that was there, and
  the final rename never replaces a symlink at the final name.
- A name proves nothing: :func:`clean_stale` removes a dead writer's temporary *folder*
  only if everything in it is provably ours, and never a file, whatever its name (a
  killed writer's hidden ``.tmp-PID-TOKEN-NAME`` is left; it is harmless).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import secrets
import shutil
import stat
import threading
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .schema import ConfigError

#: The ownership marker: a JSON file ``{"tool": "quadwind", "kind": ..., "id": ...,
#: "files": [...], "hashes": {path: [size, sha256]}, "dirs": {path: id}}``.
MARKER = ".quadwind.json"
#: The files written so far by a command filling a directory in place, one JSON line each
#: (folded into :data:`MARKER` when the command finishes).
JOURNAL = ".quadwind.journal"
_OWN = frozenset({MARKER, JOURNAL})
# the longest suffix quadwind appends to a name for its temporary siblings
_TMP_EXTRA = len(".tmp-4194304-xxxxxxxx.") + 1
# the temporary folders of atomic_dir and its replacement: .NAME.tmp-PID-*, .NAME.old-PID-*
_STALE = re.compile(r"^\..+\.(tmp|old)-(\d+)(-.*)?$")
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


def marker_data(path: Path) -> dict | None:
    """The marker of directory ``path``, or None if it has none (or not a valid one)."""
    m = Path(path) / MARKER
    try:
        if m.is_symlink():  # a link is not a marker we wrote
            return None
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("tool") == "quadwind" else None


def safe_rel(rel) -> bool:
    """Whether ``rel`` is a plain relative path inside its folder (no ``..``, not absolute)."""
    if not isinstance(rel, str) or not rel or "\\" in rel or "\x00" in rel:
        return False
    if rel.startswith("/") or os.path.isabs(rel):
        return False
    return all(part not in ("", ".", "..") for part in rel.split("/"))


def digest(path) -> list | None:
    """``[size, sha256]`` of the regular file ``path`` (a symlink is not followed), or None."""
    try:
        fd = os.open(path, os.O_RDONLY | _NOFOLLOW)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return None
        h = hashlib.sha256()
        while chunk := os.read(fd, 1 << 20):
            h.update(chunk)
        return [st.st_size, h.hexdigest()]
    except OSError:
        return None
    finally:
        os.close(fd)


def _valid_hash(h) -> bool:
    return (
        isinstance(h, list)
        and len(h) == 2
        and isinstance(h[0], int)
        and isinstance(h[1], str)
        and len(h[1]) == 64
    )


def _journal(root: Path) -> tuple[dict, dict]:
    """What :data:`JOURNAL` of ``root`` says was written: ``{rel: [hash, ...]}, {rel: {id}}``."""
    files: dict[str, list] = {}
    dirs: dict[str, set] = {}
    j = Path(root) / JOURNAL
    try:
        text = "" if journal_foreign(j) else j.read_text(encoding="utf-8")
    except (OSError, ValueError):
        return files, dirs
    for line in text.splitlines():
        try:
            e = json.loads(line)
        except ValueError:  # the last line of a killed writer
            continue
        if not isinstance(e, dict):
            continue
        if safe_rel(e.get("f")) and _valid_hash(e.get("h")):
            files.setdefault(e["f"], []).append(e["h"])
        elif safe_rel(e.get("d")) and isinstance(e.get("id"), str):
            dirs.setdefault(e["d"], set()).add(e["id"])
    return files, dirs


def journal_foreign(j: Path) -> bool:
    """Whether the journal ``j`` exists but cannot be one quadwind made: a symlink, not a
    regular file, or a file with another name too (a hard link: appending would write there)."""
    try:
        st = os.lstat(j)
    except OSError:
        return False
    return not stat.S_ISREG(st.st_mode) or st.st_nlink > 1


def _refuse_journal(j: Path) -> None:
    raise ConfigError(
        f"{j}: is a hard link, a symlink or not a regular file, so not a journal quadwind "
        "wrote; nothing was written through it: move it, and run the command again"
    )


def _claims(root: Path, data: dict) -> tuple[dict, dict]:
    """What the marker ``data`` of ``root`` and its journal claim quadwind wrote.

    ``{rel: [[size, sha256], ...]}`` (every content quadwind wrote under that name) and
    ``{rel: {id, ...}}`` (marked subfolders quadwind wrote).  Unsafe entries are dropped.
    """
    files: dict[str, list] = {}
    dirs: dict[str, set] = {}
    hashes = data.get("hashes")
    for rel, h in (hashes if isinstance(hashes, dict) else {}).items():
        if safe_rel(rel) and _valid_hash(h):
            files[rel] = [h]
    sub = data.get("dirs")
    for rel, i in (sub if isinstance(sub, dict) else {}).items():
        if safe_rel(rel) and isinstance(i, str):
            dirs[rel] = {i}
    jf, jd = _journal(root)
    for rel, hs in jf.items():
        files.setdefault(rel, []).extend(hs)
    for rel, ids in jd.items():
        dirs.setdefault(rel, set()).update(ids)
    return files, dirs


def _matching(path, accepted) -> list | None:
    """The ``[size, sha256]`` of ``path`` if it is one of ``accepted``, else None."""
    try:
        size = os.lstat(path).st_size
    except OSError:
        return None
    if not any(h[0] == size for h in accepted):
        return None  # a changed size: no need to read it
    h = digest(path)
    return h if h in accepted else None


@dataclass
class Survey:
    """What a directory holds, entry by entry, as :func:`survey` found it."""

    #: every entry (file, symlink, marked subfolder) -> whether it is ours
    entries: dict = field(default_factory=dict)
    #: our files: ``rel -> [size, sha256]``
    files: dict = field(default_factory=dict)
    #: our marked subfolders: ``rel -> id``
    dirs: dict = field(default_factory=dict)
    #: the symlinks (all foreign; never followed nor written through)
    links: list = field(default_factory=list)

    @property
    def foreign(self) -> list[str]:
        """The entries that are not ours, sorted (a folder's name ends in ``/``)."""
        return sorted(rel for rel, ours in self.entries.items() if not ours)


def wholly_ours(s: Survey) -> bool:
    """Whether every entry :func:`survey` found is ours (a folder of only our output)."""
    return all(s.entries.values())


def survey(root: Path, adopt=None) -> Survey:
    """Walk directory ``root`` (never following a symlink) and tell each entry's owner.

    A subfolder with a marker of its own answers for its files, if ``root``'s marker
    lists it as its own (``dirs``: plot's ``RUN/figures``, reproduce's ``runs/ID``); with
    ``adopt`` (``root`` has no marker yet), a predicate of the subfolder's relative path,
    a marked subfolder where the command writes one does (reproduce's ``runs/ID`` of its
    own run ids), never any other: a user's copy of a run stays the user's.
    """
    root = Path(root)
    data = marker_data(root) or {}
    files, dirs = _claims(root, data)
    s = Survey()

    def walk(d: Path, prefix: str) -> None:
        try:
            entries = sorted(os.scandir(d), key=lambda e: e.name)
        except OSError:
            return
        for e in entries:
            rel = prefix + e.name
            if not prefix and e.name in _OWN:
                continue
            if e.is_symlink():
                s.entries[rel] = False
                s.links.append(rel)
            elif e.is_dir(follow_symlinks=False):
                sub = marker_data(e.path)
                if sub is None:
                    walk(Path(e.path), rel + "/")
                    continue
                sid = sub.get("id")
                if not isinstance(sid, str) or not (
                    (adopt is not None and adopt(rel)) or sid in dirs.get(rel, ())
                ):
                    s.entries[rel + "/"] = False  # another folder of ours, not this one's
                    continue
                inner = survey(Path(e.path))
                s.dirs[rel] = sid
                s.entries[rel + "/"] = True
                for r, ours in inner.entries.items():
                    if not ours:
                        s.entries[f"{rel}/{r}"] = False
                s.links += [f"{rel}/{r}" for r in inner.links]
            elif e.is_file(follow_symlinks=False):
                h = _matching(e.path, files.get(rel, ()))
                s.entries[rel] = h is not None
                if h is not None:
                    s.files[rel] = h
            else:  # a fifo, a socket, a device
                s.entries[rel] = False

    walk(root, "")
    return s


def label(s: Survey, rel: str) -> str:
    """``rel`` as a message names it: a symlink and a folder of its own say so."""
    if rel in s.links:
        return f"{rel} (a symlink)"
    if rel.endswith("/"):
        return f"{rel} (a folder of its own)"
    return rel


def _all_files(path: Path) -> dict:
    """``[size, sha256]`` of every file below ``path`` (a fresh folder: all of it ours)."""
    out = {}
    for dirpath, _, filenames in os.walk(path):
        d = Path(dirpath)
        for n in filenames:
            rel = str((d / n).relative_to(path))
            if rel in _OWN:
                continue
            h = digest(d / n)
            if h is not None:
                out[rel] = h
    return out


def write_marker(path: Path, kind: str, files=None, dirs=None, **extra) -> None:
    """Write our marker into directory ``path``.

    ``files`` maps each file quadwind wrote there to its ``[size, sha256]``; None records
    every file in ``path`` as it is now (a fresh temporary folder, all of it ours).
    ``dirs`` maps the marked subfolders quadwind wrote to their markers' ids.
    """
    path = Path(path)
    files = _all_files(path) if files is None else dict(files)
    extra.setdefault("id", uuid.uuid4().hex)
    doc = {
        "tool": "quadwind",
        "kind": kind,
        "files": sorted(files),
        "hashes": dict(sorted(files.items())),
        "dirs": dict(sorted((dirs or {}).items())),
        **extra,
    }
    target = path / MARKER
    tmp = fresh_temp(target)
    try:
        tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        refuse_link(target)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def fresh_temp(path: Path) -> Path:
    """Create a new empty file beside ``path`` to write it under: return its path.

    The name is ``.tmp-PID-TOKEN-NAME`` with a random token, and the file is created
    exclusively without following a symlink (``O_CREAT | O_EXCL | O_NOFOLLOW``, another
    token if the name is taken): an entry planted under a temporary name, a symlink above
    all, is never opened, written through nor removed.  A writer that needs a path
    (matplotlib, pyarrow) then opens this fresh regular file of ours.
    """
    path = Path(path)
    for _ in range(64):
        tmp = path.with_name(f".tmp-{os.getpid()}-{secrets.token_hex(4)}-{path.name}")
        try:
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY | _NOFOLLOW, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise OSError(errno.EEXIST, "no free temporary name beside it", os.fspath(path))


def refuse_link(path: Path) -> None:
    """Refuse to rename a file onto ``path`` if ``path`` is a symlink (the user's)."""
    if os.path.islink(path):
        raise ConfigError(
            f"{path}: is a symlink; quadwind never replaces one, so it was not written: "
            "move it, and run the command again"
        )


def _extras(data: dict) -> dict:
    managed = ("tool", "kind", "files", "hashes", "dirs")
    return {k: v for k, v in data.items() if k not in managed}


def is_ours(path: Path) -> bool:
    """Whether directory ``path`` carries our marker (its files are checked one by one).

    A folder that merely looks like a run of an older quadwind (a ``meta.json``) is not:
    a user's copy of such files would be replaced.
    """
    return marker_data(path) is not None


def foreign_files(path: Path) -> list[str]:
    """The entries of our directory ``path`` that are not provably ours (see :func:`survey`)."""
    return survey(path).foreign if marker_data(path) is not None else []


def add_files(path: Path, names) -> None:
    """Record ``names`` (files just written into our directory ``path``) in its marker.

    A directory without our marker is left as it is: the files are then the user's folder's.
    """
    path = Path(path)
    data = marker_data(path)
    if data is None:
        return
    files, _ = _claims(path, {"hashes": data.get("hashes")})
    hashes = {rel: hs[0] for rel, hs in files.items()}
    for n in names:
        h = digest(path / n) if safe_rel(n) and not (path / n).is_symlink() else None
        if h is not None:
            hashes[n] = h
    dirs = data.get("dirs") if isinstance(data.get("dirs"), dict) else {}
    write_marker(path, data.get("kind", "run"), files=hashes, dirs=dirs, **_extras(data))


def add_dir(parent: Path, name: str) -> None:
    """Record our marked folder ``parent/name`` in the marker of ``parent``, if it has one.

    ``quadwind plot RUN`` writes ``RUN/figures``: the run's ``--force`` may then replace it,
    while a folder copied into the run, marked or not, stays foreign.
    """
    parent = Path(parent)
    sub = marker_data(parent / name) or {}
    if not isinstance(sub.get("id"), str):
        return
    if _root_of(parent / name) is not None:  # a folder being filled journals it
        record_dir(parent / name)
        return
    data = marker_data(parent)
    if data is None:
        return
    dirs = dict(data.get("dirs")) if isinstance(data.get("dirs"), dict) else {}
    dirs[name] = sub["id"]
    hashes = data.get("hashes") if isinstance(data.get("hashes"), dict) else {}
    write_marker(parent, data.get("kind", "run"), files=hashes, dirs=dirs, **_extras(data))


# directories being filled in place (open_dir, amend): writes into them are journaled
_open: set[str] = set()
_open_lock = threading.Lock()


def _root_of(path: Path) -> tuple[Path, str] | None:
    """The innermost directory being filled that holds ``path``, and ``path`` inside it."""
    a = os.path.abspath(path)
    with _open_lock:
        roots = [r for r in _open if a.startswith(r + os.sep)]
    if not roots:
        return None
    r = max(roots, key=len)
    return Path(r), a[len(r) + 1 :].replace(os.sep, "/")


def _register(root: Path) -> None:
    with _open_lock:
        _open.add(os.path.abspath(root))


def _unregister(root: Path) -> None:
    with _open_lock:
        _open.discard(os.path.abspath(root))


def _append(root: Path, entry: dict) -> None:
    line = (json.dumps(entry) + "\n").encode()
    j = Path(root) / JOURNAL
    try:
        fd = os.open(j, os.O_WRONLY | os.O_CREAT | os.O_APPEND | _NOFOLLOW, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # a symlink
            _refuse_journal(j)
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
            _refuse_journal(j)
        os.write(fd, line)  # one write per line with O_APPEND: threads do not interleave
    finally:
        os.close(fd)


def _on_the_way(root: Path, rel: str) -> str | None:
    """The first symlink (or non-folder) among the folders from ``root`` to ``rel``."""
    p = Path(root)
    for part in rel.split("/")[:-1]:
        p = p / part
        try:
            mode = os.lstat(p).st_mode
        except FileNotFoundError:
            return None  # made by the writer (mkdir), below here nothing exists yet
        except OSError:
            return str(p)
        if not stat.S_ISDIR(mode):
            return str(p)
    return None


def check_write(path: Path) -> None:
    """Refuse to write ``path`` in a directory being filled if that would follow a symlink
    or replace a file quadwind did not write there."""
    found = _root_of(path)
    if found is None:
        return
    root, rel = found
    link = _on_the_way(root, rel) if safe_rel(rel) else str(path)
    if link is not None:
        raise ConfigError(
            f"{link}: is a symlink (or not a folder); quadwind never writes through one, "
            f"so {path} was not written"
        )
    p = Path(path)
    if p.is_symlink() or (p.exists() and not owned(root, rel)):
        raise ConfigError(
            f"{path}: exists and was not written by quadwind (or was changed since); it "
            "was not replaced: move it, and run the command again"
        )


def owned(root: Path, rel: str, files: dict | None = None) -> bool:
    """Whether ``root/rel`` is a file quadwind wrote, as its marker or journal record it
    (``files``: what :func:`_claims` said of ``root``, when asked for many files)."""
    root = Path(root)
    if not safe_rel(rel) or _on_the_way(root, rel) is not None:
        return False
    if files is None:
        files, _ = _claims(root, marker_data(root) or {})
    return _matching(root / rel, files.get(rel, ())) is not None


def record(path: Path, written: Path | None = None) -> None:
    """Journal ``path`` (its content is the file ``written``, default ``path``) if it lies
    in a directory being filled: call it before the rename that puts it in place."""
    found = _root_of(path)
    if found is None:
        return
    root, rel = found
    h = digest(written if written is not None else path)
    if h is not None and safe_rel(rel):
        _append(root, {"f": rel, "h": h})


def record_dir(path: Path) -> None:
    """Journal our marked folder ``path`` if it lies in a directory being filled."""
    found = _root_of(path)
    sid = (marker_data(path) or {}).get("id")
    if found is not None and isinstance(sid, str) and safe_rel(found[1]):
        _append(found[0], {"d": found[1], "id": sid})


def remove_ours(root: Path, rels) -> None:
    """Delete those of ``rels`` that are provably ours (each checked now); keep the rest."""
    files, _ = _claims(Path(root), marker_data(root) or {})  # once: a sweep has many chunks
    for rel in rels:
        if owned(root, rel, files):
            (Path(root) / rel).unlink(missing_ok=True)


@contextmanager
def amend(path: Path):
    """Journal what the block writes into our directory ``path``, then record it in the
    marker (``plot`` of a reproduction, ``animate`` into a run).  A directory without our
    marker is left as it is: the files are then the user's folder's."""
    path = Path(path)
    if marker_data(path) is None or _root_of(path / "x") is not None:
        yield
        return
    if journal_foreign(path / JOURNAL):  # before the block writes: it would be written into
        _refuse_journal(path / JOURNAL)
    _register(path)
    try:
        yield
    finally:
        _unregister(path)
        data = marker_data(path) or {}
        files, _ = _claims(path, data)
        hashes = {}
        for rel, accepted in files.items():
            h = _matching(path / rel, accepted) if _on_the_way(path, rel) is None else None
            if h is not None:
                hashes[rel] = h
        _, dirs = _claims(path, data)
        write_marker(
            path, data.get("kind", "run"), files=hashes, dirs=_current(path, dirs), **_extras(data)
        )
        (path / JOURNAL).unlink(missing_ok=True)


def _current(root: Path, claimed: dict) -> dict:
    """Of the claimed marked subfolders ``{rel: {id}}``, those still there: ``{rel: id}``."""
    out = {}
    for rel, ids in claimed.items():
        sid = (
            (marker_data(Path(root) / rel) or {}).get("id")
            if _on_the_way(root, rel + "/x") is None
            else None
        )
        if sid in ids and not (Path(root) / rel).is_symlink():
            out[rel] = sid
    return out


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


def check_owned(out: Path, force: bool, what: str = "--out", kind: str = "run") -> None:
    """Refuse a non-empty directory ``out`` unless ``force`` and it is ours, all of it, and
    output of ``kind`` (a run's ``--force`` never replaces a reproduction or a sweep)."""
    if not out.is_dir() or not any(out.iterdir()):
        return
    flag = "--force" if what.startswith("--") else "force=True"  # no command line in Python
    data = marker_data(out)
    if data is None:
        raise ConfigError(
            f"{what} {out}: directory exists, is not empty and was not written by quadwind; "
            f"choose another directory ({flag} never deletes files quadwind did not write)"
        )
    if data.get("kind") != kind:
        raise ConfigError(
            f"{what} {out}: holds quadwind {data.get('kind')} output, not a {kind}; "
            "choose another directory"
        )
    if not force:
        raise ConfigError(f"{what} {out}: directory exists and is not empty; use {flag} to replace")
    check_wholly_ours(out, flag, what, data)


def check_wholly_ours(out: Path, flag: str, what: str, data: dict | None = None) -> None:
    """Refuse our directory ``out`` if anything in it is not provably ours, naming it."""
    s = survey(out)
    if wholly_ours(s):
        return
    data = marker_data(out) if data is None else data
    old = ""
    if data is not None and not isinstance(data.get("hashes"), dict):
        old = (
            " (its marker, of an older quadwind, records no content hashes: nothing in it is "
            "provably quadwind's)"
        )
    which = names(label(s, r) for r in s.foreign)
    raise ConfigError(
        f"{what} {out}: holds files quadwind did not write ({which}){old}; {flag} replaces "
        "only quadwind's own output: move them first"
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
    """Remove the temporary folders (``.NAME.tmp-PID-*``, ``.NAME.old-PID-*``) a dead writer
    left in ``parent``; return what was removed.

    A folder is removed only if it carries our marker and every entry in it is provably
    ours (:func:`survey`): a user's folder named like one, or one the user put a file
    into, is kept.  A file is never removed, whatever its name: a name like quadwind's
    proves nothing (a user's ``.thesis.old-2023``), and a killed writer's hidden
    ``.tmp-PID-TOKEN-NAME`` is harmless where it is.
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
        if _alive(int(m.group(2))) or p.is_symlink() or not p.is_dir():
            continue
        if marker_data(p) is None or not wholly_ours(survey(p)):
            continue
        try:
            shutil.rmtree(p)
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


def open_dir(
    out, kind: str, force: bool | None, what: str = "--out", ours=None, subdirs=(), adopt=None
) -> tuple[Path, set[str], dict]:
    """Check and claim a directory that a command fills in place (reproduce, sweep).

    Refuses a dangerous or unwritable target, a non-empty directory quadwind did not write
    (unless ``force``: then only files quadwind wrote are touched), a directory of another
    kind of output, a foreign file where the command writes one of its own (``ours(rel)``),
    and a symlink where it writes (in one of ``subdirs``, or named like its own files).
    Creates ``out``, marks it ``state = "running"`` and journals what is written into it
    until :func:`finish_dir`.

    ``force=None`` is a command without ``--force`` (plot, compare): the refusal does not
    offer it.  ``adopt(rel)`` says where, in a folder without a marker, a marked
    subfolder is one this command writes (see :func:`survey`).

    Returns the resolved path, the entries that are not ours (never to be deleted or
    replaced; see :func:`survey`), and the previous marker (``{}`` if none).
    """
    out = check_target(out, what)
    old = (marker_data(out) if out.is_dir() else None) or {}
    nonempty = out.is_dir() and any(out.iterdir())
    if old and old.get("kind") != kind:
        raise ConfigError(
            f"{what} {out}: holds quadwind {old.get('kind')} output, not a {kind}; "
            "choose another directory"
        )
    s = survey(out, adopt=None if old else adopt) if nonempty else Survey()
    # without a top marker, a folder of only our marked folders (the runs of a command
    # killed before it marked the top) is ours; anything else needs --force
    if nonempty and not old and not wholly_ours(s):
        if not force:
            raise ConfigError(
                f"{what} {out}: directory exists, is not empty and was not written by "
                "quadwind; "
                + (
                    "give a new folder (files quadwind did not write are never overwritten)"
                    if force is None
                    else "choose another directory, or --force to write into it (files "
                    "quadwind did not write are never deleted)"
                )
            )
        s = survey(out)  # with --force into a user's folder, its marked folders are the user's
    for rel in s.links:
        if rel.split("/")[0] in subdirs or (ours is not None and ours(rel)):
            try:
                to = os.readlink(out / rel)
            except OSError:
                to = "?"
            folder = rel in subdirs or os.path.isdir(out / rel)  # a file's place: a file
            instead = "a folder of its own" if folder else "a file of its own"
            raise ConfigError(
                f"{what} {out}: {rel} is a symlink (to {to}); quadwind never writes through "
                f"one: replace it with {instead}, or give another directory"
            )
    for d in subdirs:
        if (out / d).exists() and not (out / d).is_dir():
            raise ConfigError(
                f"{what} {out}: holds a file {d}, where quadwind writes a folder; move it first"
            )
    foreign = set(s.foreign)
    # --force writes beside a user's files, never over them
    clash = sorted(rel for rel in foreign if ours is not None and ours(rel))
    if clash:
        them = "it" if len(clash) == 1 else "them"
        if old and not isinstance(old.get("hashes"), dict):
            raise ConfigError(
                f"{what} {out}: holds {names(clash)}, which quadwind would overwrite, and its "
                "marker, of an older quadwind, records no content hashes to tell quadwind's "
                f"files from a user's; move {them} first"
            )
        raise ConfigError(
            f"{what} {out}: holds {names(clash)}, which quadwind did not write (or which was "
            f"changed since) and would overwrite; move {them} first"
        )
    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out)  # a killed command's temporary folders, if all of each is ours
    keep = {k: v for k, v in _extras(old).items() if k not in ("state", "foreign")}
    write_marker(
        out, kind, files=s.files, dirs=s.dirs, state="running", foreign=sorted(foreign), **keep
    )
    # the journal restarts from what was checked now: an old line proves nothing more
    (out / JOURNAL).unlink(missing_ok=True)
    _register(out)
    return out, foreign, old


@contextmanager
def claim(out, kind: str, ours, what: str = "--out"):
    """Check, claim and hold the folder of ``plot``, ``compare`` or ``Result.plot(out)``.

    Yields ``(path, foreign)`` as :func:`open_dir`.  These have no ``--force``: a folder
    that holds files quadwind did not write is refused, and a file of the user's is never
    overwritten.  The folder is locked while the command writes (``flock`` on the folder
    itself), so a second command into the same folder is refused instead of mixing its
    figures with the first one's.  Written into a folder of ours (``RUN/figures``), the
    folder joins the parent's marker.
    """
    given = Path(out)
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
        try:
            yield p, foreign
        finally:
            _unregister(p)
        finish_dir(p, kind, foreign)
        if not given.is_symlink():  # a linked --out is followed: its parent is not ours
            add_dir(p.parent, p.name)
    finally:
        os.close(fd)


def finish_dir(out: Path, kind: str, foreign=(), **extra) -> None:
    """Mark ``out`` finished (the last write): what quadwind provably wrote is recorded."""
    out = Path(out)
    data = marker_data(out) or {}
    s = survey(out)
    _unregister(out)
    write_marker(
        out,
        kind,
        files=s.files,
        dirs=s.dirs,
        state="finished",
        foreign=s.foreign,
        **{"id": data["id"]} if isinstance(data.get("id"), str) else {},
        **extra,
    )
    (out / JOURNAL).unlink(missing_ok=True)


def named(exc: OSError, path) -> OSError:
    """``exc`` naming ``path`` (a full disk raises from a write, which names no file)."""
    err = OSError(exc.errno, exc.strerror or str(exc), os.fspath(path))
    err.__cause__ = exc
    return err


def write_atomic(path: Path, write) -> Path:
    """Call ``write(tmp)`` on a fresh hidden sibling of ``path``, then rename it into place.

    A reader never sees a half-written file: it sees the old one or the new one (a full
    disk leaves nothing under the final name, and the error names it).  The hidden name (a
    dot-file) is also skipped by Parquet dataset readers.  In a directory a command fills in
    place, the file is journaled before the rename (:func:`record`), and neither a symlink
    on the way nor a file quadwind did not write is followed or replaced (:func:`check_write`).
    """
    path = Path(path)
    check_write(path)
    try:
        tmp = fresh_temp(path)
    except OSError as exc:
        raise named(exc, path) from exc
    try:
        try:
            write(tmp)
        except OSError as exc:
            raise named(exc, path) from exc
        refuse_link(path)
        record(path, tmp)
        try:
            os.replace(tmp, path)
        except OSError as exc:  # it names the temporary file, which the user never sees
            raise named(exc, path) from exc
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text_atomic(path: Path, text: str) -> Path:
    """:func:`write_atomic` for a text file."""
    return write_atomic(path, lambda p: p.write_text(text))
