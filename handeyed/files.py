"""Writing files so that a crash never leaves a torn one: temp file, fsync, rename, fsync dir.

A reader (the daemon's hot reload, ``handeyed fit`` on a session) sees either the old file or
the new one, never half of it; a failed write leaves the old file and no temporary behind.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Make a directory's entries (a rename, a new file) durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike[str], data: bytes, *, mode: int | None = None) -> None:
    """Replace ``path`` with ``data`` atomically and durably (``OSError`` on failure).

    The new file keeps the old one's permission bits, or gets ``mode`` (default 0o644:
    world-readable like any config file, since the daemon may run as another user).
    """
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{target.name}.", suffix=".tmp")
    try:
        try:
            bits = stat.S_IMODE(os.stat(target).st_mode)
        except FileNotFoundError:
            bits = 0o644 if mode is None else mode
        os.fchmod(fd, bits)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(directory)
