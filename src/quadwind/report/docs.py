"""The project's docs pages, bundled beside a report so that its links resolve there.

A report folder can be anywhere (``out/reproduce``, a colleague's disk): links into the
repository's ``docs/`` would break.  :func:`bundle` copies the pages a report links to into
``<report>/docs/`` as Markdown and as HTML, and the report links ``docs/<page>.md``.
"""

from __future__ import annotations

from pathlib import Path

from .markdown import to_html


def source_dir() -> Path | None:
    """The checkout's ``docs/`` folder, or None (an installed wheel has no docs)."""
    d = Path(__file__).resolve().parents[3] / "docs"
    return d if d.is_dir() else None


def bundle(out: Path, pages: tuple[str, ...]) -> list[str]:
    """Copy ``pages`` (file names in ``docs/``) into ``out/docs``; return those copied."""
    from ..outdir import write_text_atomic

    src = source_dir()
    done = []
    if src is None:
        return done
    (out / "docs").mkdir(parents=True, exist_ok=True)
    for name in pages:
        p = src / name
        if not p.is_file():
            continue
        text = p.read_text()
        write_text_atomic(out / "docs" / name, text)
        html = to_html(text, src, f"quadwind: {Path(name).stem}")
        write_text_atomic((out / "docs" / name).with_suffix(".html"), html)
        done.append(name)
    return done
