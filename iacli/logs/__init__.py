"""Log readers and writers for ``iacli detect`` (docs/logs.md).

:func:`open_log` picks a reader from the path (suffix table :data:`READERS`, content for
``.mcap``); every reader follows :class:`LogReader`: ``report`` plus ``chunks(size)``.
:func:`iacli.logs.write.write_log` writes the same formats.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from iacli.errors import LogError
from iacli.logs.base import (
    FIELDS,
    LogChunk,
    LogReader,
    LogReport,
    LogSpec,
    Span,
    TimeSource,
)

log = logging.getLogger(__name__)

__all__ = ["FIELDS", "READERS", "LogChunk", "LogReader", "LogReport", "LogSpec", "Span",
           "TimeSource", "open_log", "write_log"]


def write_log(path: Path, chunk: LogChunk, joints: tuple[str, ...], fmt: str, *,
              unit_note: str = "", **options: Any) -> None:
    """:func:`iacli.logs.write.write_log` (imported on first use; ``options``: its
    ``groups``, ``shuffle_seed``, ``log_delay``)."""
    from iacli.logs.write import write_log as _write_log

    _write_log(path, chunk, joints, fmt, unit_note=unit_note, **options)


def _csv(path: Path, spec: LogSpec) -> LogReader:
    from iacli.logs.csvlog import CsvReader

    return CsvReader(path, spec)


def _rosbag(path: Path, spec: LogSpec) -> LogReader:
    from iacli.logs.rosbag import RosbagReader

    return RosbagReader(path, spec)


def _mcap(path: Path, spec: LogSpec) -> LogReader:
    from iacli.logs.mcapopen import open_mcap

    return open_mcap(path, spec)


#: suffix -> reader factory (directories with metadata.yaml: rosbag2).
READERS: dict[str, Callable[[Path, LogSpec], LogReader]] = {
    ".csv": _csv,
    ".bag": _rosbag,
    ".db3": _rosbag,
    ".mcap": _mcap,
}


def open_log(path: str | Path, spec: LogSpec) -> LogReader:
    """Open a log for reading; raise :class:`LogError` (one line naming the file) if it
    cannot be used: unknown suffix, missing file, no matching topic/columns, garbage.

    ``.csv``: iacli / PlotJuggler / ``rostopic echo -p`` layouts. ``.bag``: ROS 1.
    ``.db3``, directories with ``metadata.yaml``: rosbag2. ``.mcap``: rosbag2-written
    MCAP through rosbags, other MCAP (ros2msg/CDR or JSON) through the mcap library.
    """
    p = Path(path)
    if not spec.joints:
        raise LogError(f"{p}: no joints configured to read")
    twice = sorted({j for j in spec.joints if spec.joints.count(j) > 1})
    if twice:
        raise LogError(f"{p}: joint(s) {', '.join(twice)} configured more than once")
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            raise LogError(f"{p}: a directory without metadata.yaml (not a rosbag2 bag)")
        return _rosbag(p, spec)
    if not p.exists():
        raise LogError(f"{p}: log file not found")
    if not p.is_file():
        raise LogError(f"{p}: not a regular file")
    factory = READERS.get(p.suffix.lower())
    if factory is None:
        known = ", ".join(sorted(READERS))
        raise LogError(f"{p}: unknown log format {p.suffix or '(no suffix)'!r} "
                       f"(known: {known}, or a rosbag2 directory)")
    try:
        return factory(p, spec)
    except LogError:
        raise
    except PermissionError:
        raise LogError(f"{p}: permission denied") from None
    except OSError as exc:
        raise LogError(f"{p}: cannot read ({exc.strerror or exc})") from None
