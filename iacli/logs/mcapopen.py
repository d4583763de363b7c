"""Which reader a ``.mcap`` file gets (above both readers, so neither imports the other).

:func:`open_mcap`: a file whose header profile is ``ros2`` and whose channels all carry
rosbag2's ``offered_qos_profiles`` metadata was written by rosbag2 (or rosbags) and is read
through rosbags like a rosbag2 storage file (:class:`iacli.logs.rosbag.RosbagsSource`);
every other MCAP -- and any MCAP rosbags cannot open -- through the mcap library
(:class:`iacli.logs.mcaplog.McapSource`).
"""

from __future__ import annotations

import logging
from pathlib import Path

from iacli.errors import LogError
from iacli.logs.bagio import BagReader, SourceError
from iacli.logs.base import LogReport, LogSpec
from iacli.logs.mcaplog import MCAP_MAGIC, McapSource

log = logging.getLogger(__name__)


def _rosbag2_written(path: Path) -> bool | None:
    """True: rosbag2-written (ros2 profile, rosbag2 QoS metadata on every channel); None:
    no readable summary."""
    from mcap.reader import SeekingReader

    with path.open("rb") as fh:
        try:
            reader = SeekingReader(fh)
            header = reader.get_header()
            summary = reader.get_summary()
        except Exception:
            return None
    if summary is None:
        return None
    chans = list(summary.channels.values())
    return (header.profile == "ros2" and bool(chans)
            and all("offered_qos_profiles" in ch.metadata and ch.message_encoding == "cdr"
                    for ch in chans))


def open_mcap(path: Path, spec: LogSpec) -> BagReader:
    """Open a ``.mcap`` file (see the module docstring for which reader is used)."""
    with path.open("rb") as fh:
        magic = fh.read(len(MCAP_MAGIC))
    if magic != MCAP_MAGIC:
        raise LogError(f"{path}: not an MCAP file (bad magic bytes)")
    kind = _rosbag2_written(path)
    if kind:
        from iacli.logs.rosbag import RosbagsSource

        try:
            return BagReader(path, spec, "rosbag2 (mcap)",
                             lambda: RosbagsSource([path], ros1=False))
        except SourceError as exc:  # read it with the mcap library instead
            log.info("%s: rosbags cannot open it (%s)", path, exc)
    if kind is None:
        report = LogReport(str(path), "mcap")
        report.warnings.append("no readable MCAP summary (cut file?): read sequentially")
        reader = BagReader(path, spec, "mcap (salvaged)", lambda: McapSource(path, True),
                           report)
        return reader
    return BagReader(path, spec, "mcap", lambda: McapSource(path))
