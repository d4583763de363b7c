"""``detect``: replay one log through a :class:`~iacli.detection.detector.Detector`, as a
:class:`LogDetection` (rendered by :mod:`iacli.reports.detect_report`).

Reports of a long log are written while it streams (block sinks, bounded memory): the
caller passes a factory of sinks, called once the log has been opened (so an unusable log
is refused before any output file is created).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from iacli.detection.detector import Detector
    from iacli.detection.results import BlockSink, DetectionResult

SinkFactory = Callable[[], Sequence["BlockSink"]]


@dataclass(frozen=True)
class LogDetection:
    """The detector's result on one log and the files a report names (``inputs``: config,
    URDF, log)."""

    result: DetectionResult
    inputs: dict[str, Path]


def detect_log(det: Detector, log_path: Path, config_path: Path,
               sinks: SinkFactory | None = None,
               progress: Callable[[int, float | None], None] | None = None) -> LogDetection:
    """Open ``log_path`` for ``det``'s config (:class:`~iacli.errors.LogError` if it cannot
    be used), then create the ``sinks`` and run the detector to the end of the log, feeding
    them every processed block; ``progress(samples, fraction)`` after each block, with the
    share of the input read where the reader knows it (CSV, rosbag2 with metadata.yaml),
    else ``None``."""
    from iacli.detection.detector import log_spec
    from iacli.errors import ConfigError
    from iacli.logs import open_log

    cfg = det.cfg
    reader = open_log(log_path, log_spec(cfg))
    blocks = tuple(sinks()) if sinks is not None else ()
    fraction = getattr(reader, "fraction", None)

    def step(samples: int) -> None:
        if progress is not None:
            progress(samples, fraction() if fraction is not None else None)

    try:
        result = det.run(reader, blocks, step if progress is not None else None)
    except ConfigError as exc:     # a config that does not fit this log: name the log
        if str(exc).startswith(str(log_path)):
            raise
        raise ConfigError(f"{log_path}: {exc}") from None
    return LogDetection(result, {"config": config_path, "urdf": cfg.robot.urdf,
                                 "log": log_path})
