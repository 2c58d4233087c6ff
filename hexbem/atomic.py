"""Atomic file writes: a temporary file beside the target, renamed over it only when complete.

A reader (another process, a sweep worker, a user's notebook) then sees either the old file or the new
one, never a half-written file; an interrupted or failed write leaves the target as it was and no
temporary file behind.

>>> import tempfile, pathlib
>>> target = pathlib.Path(tempfile.mkdtemp()) / "sub" / "note.txt"
>>> with atomic_path(target) as tmp:
...     _ = tmp.write_text("done")
>>> target.read_text(), sorted(p.name for p in target.parent.iterdir())
('done', ['note.txt'])
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "write_text"]


def _shareable(path) -> None:
    """Give a file made by mkstemp (mode 0600) the usual mode of a new file (0666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path`` (parent directories are created); on a normal exit it
    replaces ``path``, on an exception (Ctrl-C included) it is removed. ``suffix`` (default the target's)
    lets writers that choose their format by the file name (matplotlib, Pillow) see the right one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                               suffix=path.suffix if suffix is None else suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        _shareable(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and return the path."""
    with atomic_path(path, ".tmp") as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
