"""Atomic file writes: write to a temporary file in the same directory, then rename.

The one atomic writer of iacli: :class:`AtomicFile` for files fed over time (the detector's
block sinks), :func:`atomic_open` for a ``with`` block.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from iacli.errors import UsageError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class AtomicFile:
    """A binary (``"b"`` in ``mode``) or text (UTF-8) file that appears under ``path`` only
    after :meth:`commit`; :meth:`abort` removes the temporary file."""

    def __init__(self, path: str | Path, mode: str = "w") -> None:
        p = Path(path)
        if not p.parent.exists():
            raise UsageError(f"{p}: output directory {p.parent} does not exist")
        self.path = p
        fd, self.tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        os.chmod(self.tmp, 0o666 & ~_umask())  # mkstemp creates 0600; a report is ordinary
        self.fh: IO[Any] = (os.fdopen(fd, mode) if "b" in mode
                            else os.fdopen(fd, mode, encoding="utf-8", newline=""))

    def commit(self) -> None:
        self.fh.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.fh.close()
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)


@contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[str]]:
    """Open ``path`` for writing text; the file appears only if the block succeeds."""
    f = AtomicFile(path, mode)
    try:
        yield f.fh
        f.commit()
    except BaseException:
        f.abort()
        raise
